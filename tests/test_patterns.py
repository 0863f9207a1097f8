"""The pattern database: holes, duplicates, rejected sweeps, HDF5 + CSV; end to end on the
virtual speaker (small fixture; the full corpus is tests/helpers/check_targets_demo.py)."""

from pathlib import Path

import numpy as np
import pytest

from pipeline import normalise as nm
from pipeline.inventory import CONSONANT_IDS, PARAMETERS, VOWEL_IDS
from pipeline.patterndb import load_pattern_db, save_pattern_db
from pipeline.patterns import build_pattern_db, tidy_rows, write_csv

ROOT = Path(__file__).resolve().parents[1]


def _table(c_raw, v_raw, flags=("", "")):
    t = {"role": ["C", "V"], "viseme": ["p", "a"], "phone": ["m", "a"], "flags": list(flags)}
    for p in PARAMETERS:
        t[f"value_{p}"] = np.array([c_raw, v_raw], float)
        t[f"time_{p}"] = np.array([0.5, 0.6])
    return t


def _norm():
    doc = {"format": nm.FORMAT, "parameters": {}}
    for p in PARAMETERS:
        doc["parameters"][p] = nm.anchors(p, [0.0, 10.0], ["a", "b"], neutral=5.0)
    return doc


def test_holes_duplicates_and_rejections(tmp_path):
    recs = [
        {"sweep": "p-a", "status": "ok", "pattern": "p-a", "table": _table(2.0, 8.0),
         "attrs": {"source": "labels"}},
        {"sweep": "p-a_2", "status": "ok", "pattern": "p-a", "table": _table(3.0, 9.0),
         "attrs": {}},
        {"sweep": "t-i", "status": "rejected", "pattern": "t-i", "table": None,
         "reason": "segments: unknown phone 'qq'", "attrs": {}},
        {"sweep": "k-u", "status": "ok", "pattern": "k-u", "table": _table(1.0, np.nan,
                                                                          ("", "no_valid:LipW")),
         "attrs": {"source": "auto"}},
        {"sweep": "rest1", "status": "ok", "pattern": "", "table": {"role": []}, "attrs": {}},
    ]
    db = build_pattern_db("spk", recs, _norm(), attrs={"normalisation_sha256": "abc"})
    ci, vi = CONSONANT_IDS.index("p"), VOWEL_IDS.index("a")
    assert db.present.sum() == 2 and db.present[ci, vi]
    assert db.sweep[ci, vi] == "p-a" and "duplicate:p-a_2" in db.flags[ci, vi]
    assert db.raw_CV["LJawH"][ci, vi] == 2.0
    assert db.P_CV["TongueTipH"][ci, vi] == pytest.approx(0.2)
    assert db.P_VC["LJawH"][ci, vi] == pytest.approx(0.2)  # reversed: 0 at the max raw
    assert db.time_VC["LipH"][ci, vi] == 0.6
    assert "unknown phone 'qq'" in db.holes["t-i"] and db.holes["l-a"] == "not recorded"
    assert len(db.holes) == 135 - 2
    k = (CONSONANT_IDS.index("k"), VOWEL_IDS.index("u"))
    assert "auto_segments" in db.flags[k] and "V:no_valid:LipW" in db.flags[k]
    assert np.isnan(db.P_VC["LipH"][k])
    save_pattern_db(tmp_path / "db.h5", db)
    back = load_pattern_db(tmp_path / "db.h5")
    assert back.attrs["normalisation_sha256"] == "abc" and back.holes == db.holes
    np.testing.assert_array_equal(back.P_CV["LipH"], db.P_CV["LipH"])
    rows = tidy_rows(db)
    assert len(rows) == 135 * 2 * len(PARAMETERS)
    write_csv(tmp_path / "db.csv", db)
    import pandas as pd

    df = pd.read_csv(tmp_path / "db.csv", keep_default_na=False, na_values=["NaN", "nan", ""])
    assert list(df.columns) == ["speaker", "consonant", "vowel", "pattern", "role", "param",
                                "value", "raw", "time_s", "sweep", "flags"]
    hole = df[(df.pattern == "t-i")]
    assert hole.value.isna().all() and hole["flags"].str.startswith("hole:").all()
    got = df[(df.pattern == "p-a") & (df.role == "C") & (df.param == "TongueTipH")]
    assert got.value.iloc[0] == pytest.approx(0.2) and got.raw.iloc[0] == 2.0


def _check_module():
    from helpers import check_targets_demo

    return check_targets_demo


FIXTURE = ["p-a", "t-i", "f-u", "f-a", "k-oe", "l-eh", "sh-y", "ch-i", "x-o", "s-oh"]


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    pytest.importorskip("pipeline.demo.simulate")
    mod = _check_module()

    def plant_fault(raw):
        # an unknown label in one sweep's TextGrid: that sweep is rejected, the rest go on
        tg = raw / "labels" / "s-oh.TextGrid"
        text = tg.read_text()
        tg.write_text(text.replace('text = "O"', 'text = "qq"', 1))

    work = tmp_path_factory.mktemp("demo")
    # LipW from the simulator's true per-frame widths: the tracker is the lipwidth tests' own
    res = mod.run_demo(work, FIXTURE, labels=True, video=False, threads=2,
                       after_simulate=plant_fault, lipw_truth=True)
    return mod, res


def test_end_to_end_on_the_virtual_speaker(demo_run):
    mod, res = demo_run
    ev = mod.evaluate(res, renormalise_truth=True)
    assert ev["present"] == len(FIXTURE) - 1
    assert "qq" in ev["holes"]["s-oh"] and "segments" in ev["holes"]["s-oh"]
    for p in ("LJawH", "LipH", "TongueTipH", "TongueBackH", "LLipR", "LipW"):
        assert ev["rmse"][p] <= 0.02, (p, ev["rmse"])
    assert ev["llipr_positive_visemes"] == ["f"]
    db = load_pattern_db(res["derived"] / "pattern_db.h5")
    from pipeline.atomic import sha256_file

    assert db.attrs["normalisation_sha256"] == sha256_file(res["derived"] / "normalisation.json")
    norm = nm.load_normalisation(res["derived"] / "normalisation.json")
    assert norm["neutral_source"] == "rest trials"
    assert norm["parameters"]["LipH"]["neutral_sweeps"] == ["rest1", "rest2"]
    est = norm["estimates"]["corpus"]
    assert est["tip_jaw"]["n_sweeps"] >= len(FIXTURE) - 1


def test_end_to_end_without_labels(tmp_path):
    pytest.importorskip("pipeline.demo.simulate")
    mod = _check_module()
    res = mod.run_demo(tmp_path, FIXTURE, labels=False, video=False, threads=2)
    ev = mod.evaluate(res, renormalise_truth=True)
    assert ev["auto_sweeps"] == len(FIXTURE) and ev["auto_hit_rate"] >= 0.9
    for p in ("LJawH", "LipH", "TongueTipH", "TongueBackH", "LLipR"):
        assert ev["rmse"][p] <= 0.03, (p, ev["rmse"])
