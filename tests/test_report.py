"""The HTML report and the demo check on fixture files; Chromium check."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pipeline.inventory import CONSONANT_IDS, PARAMETERS, VOWEL_IDS
from test_qa import make_corpus, qa_args

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    from pipeline.cli import main

    root = tmp_path_factory.mktemp("report")
    rows, truth = make_corpus(root)
    for pat in sorted({r["pattern"] for r in rows}):
        out = root / "reports" / "qa" / "demo" / f"{pat}.png"
        assert main(qa_args(root, "demo", rows, pat) + ["--out", str(out)]) == 0
    gt = write_truth(root, rows, truth)
    check = root / "derived" / "demo" / "demo_check.json"
    d = root / "derived" / "demo"
    assert main(["demo-check", "--db", str(d / "pattern_db.h5"),
                 "--model", str(d / "models" / "dominance.h5"), "--truth", str(gt),
                 "--headcorrect", *[str(d / "headcorrect" / f"{r['sweep']}.h5") for r in rows],
                 "--lipwidth", *[str(d / "lipwidth" / f"{r['sweep']}.h5") for r in rows],
                 "--out", str(check)]) == 0
    index = root / "reports" / "index.html"
    assert main(["report", "--derived", str(root / "derived"), "--reports",
                 str(root / "reports"), "--speakers", "demo", "--demo-check-files", str(check),
                 "--out", str(index)]) == 0
    return root, rows, index, check


def write_truth(root: Path, rows, truth, head_offset_mm=0.0, lip_offset_px=0.0):
    """A ground_truth.h5 in the simulator's layout from the fixture's own true values."""
    import h5py

    from pipeline.sweep import read_stage_h5, read_sweep
    from test_qa import _targets_of

    I, D = truth
    gt = root / "raw" / "demo" / "ground_truth.h5"
    gt.parent.mkdir(parents=True, exist_ok=True)
    d = root / "derived" / "demo"
    with h5py.File(gt, "w") as f:
        f.attrs["format"] = "massy-demo-truth"
        f.attrs["coils"] = json.dumps(["nose", "upper_incisor", "upper_lip", "lower_lip", "jaw",
                                       "tongue_tip", "tongue_blade", "tongue_dorsum"])
        for p in PARAMETERS:
            cv = np.full((9, 15), np.nan)
            vc = np.full((9, 15), np.nan)
            for ci, c in enumerate(CONSONANT_IDS):
                for vi, v in enumerate(VOWEL_IDS):
                    tv = _targets_of(f"{c}-{v}", I, D)[p]
                    cv[ci, vi], vc[ci, vi] = tv[4], tv[5]
            f[f"targets/{p}/P_CV"] = cv
            f[f"targets/{p}/P_VC"] = vc
            f[f"dominance/{p}/I"] = I[p]
            f[f"dominance/{p}/D"] = D[p]
        for r in rows:
            sw, _ = read_sweep(d / "headcorrect" / f"{r['sweep']}.h5") \
                if (d / "headcorrect" / f"{r['sweep']}.h5").is_file() else (None, None)
            if sw is not None:
                f[f"sweeps/{r['sweep']}/headfixed_pos_mm"] = sw.pos_mm + head_offset_mm
            lw, _ = read_stage_h5(d / "lipwidth" / f"{r['sweep']}.h5")
            if lw is not None:
                f[f"sweeps/{r['sweep']}/lipw_px"] = lw["width_px"] + lip_offset_px
    return gt


def test_report_is_self_contained(built):
    root, rows, index, _ = built
    page = index.read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>")
    assert "<script" not in page.lower()
    # no external resource of any kind: every src is a data URI, every href local
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page, re.I)
    srcs = re.findall(r'src="([^"]*)"', page)
    assert srcs and all(s.startswith(("data:image/png;base64,", "data:image/jpeg;base64,"))
                        for s in srcs)
    hrefs = re.findall(r'href="([^"]*)"', page)
    assert all(h.startswith("#") or (root / "reports" / h).is_file() for h in hrefs), hrefs
    assert "@import" not in page and "url(" not in page


def test_report_sections(built):
    root, rows, index, _ = built
    page = index.read_text(encoding="utf-8")
    for title in ("Corpus coverage", "Normalisation ranges", "Pattern database",
                  "ideal I and dominance D", "Measured vs predicted", "Evaluation",
                  "principal components", "lip protrusion", "ground truth", "QA plots"):
        assert title in page, title
    assert page.count('<table class="grid">') == 1
    # figures: heat maps, I/D, scatter, evaluation png, PCA, lip; JPEG QA thumbnails
    assert page.count("data:image/png;base64,") >= 6
    assert page.count("data:image/jpeg;base64,") >= 3


def test_coverage_lists_each_rejected_sweep_once_with_first_stage(built):
    from pipeline.reporting.report import coverage, sweep_patterns, sweep_statuses

    root, rows, _, _ = built
    st = sweep_statuses(root / "derived", "demo")
    assert len(st) == 4 and all(len(v) == 6 for v in st.values())
    pats = sweep_patterns(root / "derived", "demo", st)
    assert pats == {r["sweep"]: r["pattern"] for r in rows}
    cov = coverage(st, pats)
    assert [(r["pattern"], r["stage"]) for r in cov["rejections"]] == [("f-u", "segments")]
    assert [w["pattern"] for w in cov["warnings"]] == ["k-o"]
    g = cov["grid"]
    assert g["p-a"] == g["t-i"] == g["k-o"] == "present" and g["f-u"] == "rejected"
    assert cov["n_present"] == 3 and cov["n_absent"] == 131


def test_report_rejection_table_in_page(built):
    root, rows, index, _ = built
    page = index.read_text(encoding="utf-8")
    bad = next(r["sweep"] for r in rows if r["pattern"] == "f-u")
    assert page.count(f"<td>{bad}</td>") == 1
    assert "fixture rejection" in page
    assert "without lip width" in page


def test_demo_check_passes_on_exact_truth(built):
    root, rows, _, check = built
    doc = json.loads(check.read_text())
    for p in PARAMETERS:
        assert doc["db"][p]["rmse"] <= 0.02 and doc["db"][p]["pass"], (p, doc["db"][p])
        assert doc["dominance"][p]["I_rmse"] == pytest.approx(0.0, abs=1e-9)
    assert doc["head"]["rms_mm"] == pytest.approx(0.0, abs=1e-9) and doc["head"]["pass"]
    assert doc["head"]["n_sweeps"] == 4
    assert doc["lipwidth"]["median_abs_px"] == pytest.approx(0.0, abs=1e-9)
    assert doc["lipwidth"]["n_sweeps"] == 3  # k-o has no video; f-u has one (rejected later)
    assert doc["pass"] is True


def test_demo_check_fails_beyond_tolerance(built, tmp_path):
    from pipeline.reporting.demo_check import demo_check

    root, rows, _, _ = built
    import test_qa

    truth = test_qa._true_model()
    gt = write_truth(root, rows, truth, head_offset_mm=0.3, lip_offset_px=1.5)
    d = root / "derived" / "demo"
    res = demo_check(d / "pattern_db.h5", d / "models" / "dominance.h5", gt,
                     [d / "headcorrect" / f"{r['sweep']}.h5" for r in rows],
                     [d / "lipwidth" / f"{r['sweep']}.h5" for r in rows])
    assert res["head"]["rms_mm"] == pytest.approx(0.3 * np.sqrt(2), rel=1e-6)
    assert res["head"]["pass"] is False
    assert res["head"]["median_aligned_rms_mm"] == pytest.approx(0.0, abs=1e-6)  # a pure shift
    assert res["lipwidth"]["median_abs_px"] == pytest.approx(1.5) and res["lipwidth"]["pass"] is False
    assert res["pass"] is False
    write_truth(root, rows, truth)  # leave the fixture as the other tests expect


def test_pca_finds_the_dimensions():
    from pipeline.pca import component_parameter_correlation, components_for, pca

    rng = np.random.default_rng(0)
    z = rng.normal(size=(500, 2)) * [3.0, 1.0]
    A = rng.normal(size=(2, 6))
    X = z @ A + rng.normal(0, 0.01, (500, 6))
    X[5] = np.nan
    res = pca(X)
    assert res["n_used"] == 499 and components_for(res["explained_ratio"], 0.99) == 2
    assert np.isnan(res["scores"][5]).all()
    r, names = component_parameter_correlation(res["scores"], {"a": z[:, 0], "b": z[:, 1]})
    assert names == ["a", "b"]
    assert np.sqrt(r[0, 0] ** 2 + r[1, 0] ** 2) == pytest.approx(1.0, abs=1e-3)


def test_width_protrusion_sign():
    from pipeline.pca import width_protrusion_correlation

    rng = np.random.default_rng(1)
    protr = rng.normal(size=200)
    width = 60 - 5 * protr + rng.normal(0, 0.5, 200)
    c = width_protrusion_correlation(width, protr, protr + rng.normal(0, 0.1, 200))
    assert c["upper_lip_x"]["r"] < -0.9 and c["mean_lip_x"]["n"] == 200


def test_report_with_nothing_there(tmp_path):
    from pipeline.cli import main

    out = tmp_path / "reports" / "index.html"
    assert main(["report", "--derived", str(tmp_path / "derived"), "--reports",
                 str(tmp_path / "reports"), "--speakers", "nobody", "--demo-check-files",
                 "--out", str(out)]) == 0
    page = out.read_text()
    assert "pattern_db.h5 missing" in page and "0 of 135 patterns present" in page


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


@pytest.mark.slow
def test_report_in_headless_chromium(built, tmp_path):
    """The page loads in Chromium with no console errors and renders the figures."""
    if _chromium() is None:
        pytest.skip("chromium not installed (apt-get install chromium)")
    root, _, index, _ = built
    shot = tmp_path / "shot.png"
    proc = subprocess.run(["bash", str(ROOT / "scripts" / "check_report_chromium.sh"),
                           str(index), str(shot)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert shot.is_file() and shot.stat().st_size > 20_000
    import cv2

    img = cv2.imread(str(shot))
    assert img is not None and img.shape[1] == 1400
    # figures drawn: far from a blank white page
    assert (img < 200).mean() > 0.02


def test_model_loading_both_forms(built, tmp_path):
    from pipeline.reporting.report import load_model_doc
    import test_qa

    root, _, _, _ = built
    I, D = test_qa._true_model()
    m = load_model_doc(root / "derived" / "demo" / "models" / "dominance.h5")
    assert set(m) == set(PARAMETERS)
    assert np.allclose(m["LipH"]["I"], I["LipH"]) and np.allclose(m["LipH"]["D"], D["LipH"])
    assert m["LipH"]["identifiable"].dtype == bool and m["LipH"]["rmse"] == pytest.approx(0.02)
    # the JSON twin alone (no HDF5 beside it), read by the same reader
    from pipeline.fit import load_model, save_model

    save_model(tmp_path / "full.h5", load_model(root / "derived" / "demo" / "models" /
                                                "dominance.h5"), json_path=tmp_path / "m.json")
    m2 = load_model_doc(tmp_path / "m.h5")
    assert set(m2) == set(PARAMETERS) and np.allclose(m2["LipH"]["I"], I["LipH"])
    assert load_model_doc(tmp_path / "absent.h5") is None


def test_pattern_of_a_rejected_sweep_from_records_and_session(tmp_path):
    """A sweep rejected at ingest has no data: its pattern comes from the record's info or
    from the session file named in its input hashes (relative to the workflow folder)."""
    import yaml

    from pipeline.config import load_config
    from pipeline.reporting.report import coverage, sweep_patterns, sweep_statuses
    from pipeline.demo.simulate import demo_sessions
    from pipeline.sweep import write_rejected

    cfg = load_config(ROOT / "config" / "config.yaml")
    (rel, doc), = demo_sessions(dict(cfg["demo"], patterns=["l-er", "p-a"])).values()
    for s in doc["sweeps"]:
        s["id"] = {"l-er": "trial07", "p-a": "trial08"}.get(s["id"], s["id"])
    sess = tmp_path / "raw" / "session.yaml"
    sess.parent.mkdir()
    sess.write_text(yaml.safe_dump(doc))
    der = tmp_path / "derived"
    stages = ("ingest", "headcorrect", "lipwidth", "segments", "parameters", "targets")
    for st in stages:
        write_rejected(der / "demo" / st / "trial07.h5", st, "ingest: truncated file",
                       name="trial07", speaker="demo",
                       info={"inputs": {"raw/session.yaml": "0" * 64}})
        write_rejected(der / "demo" / st / "trial08.h5", st, "ingest: bad channel",
                       name="trial08", speaker="demo", info={"pattern": "p-a"})
    st = sweep_statuses(der, "demo")
    pats = sweep_patterns(der, "demo", st)
    assert pats == {"trial07": "l-er", "trial08": "p-a"}
    cov = coverage(st, pats)
    assert cov["grid"]["l-er"] == "rejected" and cov["grid"]["p-a"] == "rejected"
    assert [r["stage"] for r in cov["rejections"]] == ["ingest", "ingest"]


def test_predictions_agree_with_the_fit_module(built):
    """The report's equation-2 predictions are the fit's own (same chains, same positions)."""
    from pipeline.fit import predict, problem_from_db
    from pipeline.patterndb import load_pattern_db
    from pipeline.reporting.report import load_model_doc, predict_db

    root, _, _, _ = built
    d = root / "derived" / "demo"
    db = load_pattern_db(d / "pattern_db.h5")
    m = load_model_doc(d / "models" / "dominance_seed.h5")
    for p in PARAMETERS:
        y, t, _ = predict_db(db, m[p]["I"], m[p]["D"], p)
        prob = problem_from_db(db, p)
        assert np.allclose(y, prob.y)
        assert np.allclose(t, predict(prob, m[p]["I"], m[p]["D"]), atol=1e-12)


def test_report_with_a_figure_process_is_the_same_page(built):
    """--threads 2 draws the figures and thumbnails in a second process: the same bytes."""
    from pipeline.cli import main

    root, rows, index, check = built
    two = root / "reports" / "index2.html"
    assert main(["report", "--derived", str(root / "derived"), "--reports",
                 str(root / "reports"), "--speakers", "demo", "--demo-check-files", str(check),
                 "--out", str(two), "--threads", "2"]) == 0
    assert two.read_bytes() == index.read_bytes()


def test_gallery_uses_the_qa_steps_thumbnail(tmp_path):
    import base64

    from pipeline.reporting.report import qa_thumbnails

    png, jpg = tmp_path / "p-a.png", tmp_path / "p-a.thumb.jpg"
    png.write_bytes(b"not read")
    jpg.write_bytes(b"\xff\xd8 a jpeg")
    assert qa_thumbnails([png]) == ["data:image/jpeg;base64," +
                                    base64.b64encode(jpg.read_bytes()).decode()]


def test_a_section_is_a_template_and_a_context_function(built, monkeypatch):
    """SPEAKER_SECTIONS is the report's hook: a Section added to it is rendered in its place
    with its own context; a context of None leaves the section out."""
    from pipeline.reporting import report as R

    root, _, _, _ = built
    seen = []

    def context(data):
        seen.append(data.speaker)
        return {"db": {"n_present": 7, "syllable": 3, "n_holes": 0}, "uri": None}

    monkeypatch.setattr(R, "SPEAKER_SECTIONS", [
        R.Section("database.html.j2", "An added section", context, anchor="added"),
        R.Section("database.html.j2", "A section left out", lambda data: None),
        *R.SPEAKER_SECTIONS])
    html, _ = R.speaker_section(root / "derived", root / "reports", "demo", qa_thumbs=False)
    assert seen == ["demo"]
    assert '<h3 id="added-demo">An added section</h3>' in html
    assert "7 of 135 patterns present" in html and "A section left out" not in html
    assert html.index("An added section") < html.index("Corpus coverage")
