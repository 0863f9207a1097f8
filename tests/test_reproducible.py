"""Reproducibility: two runs from the same raw data give the same pattern
database and model files, and every output records code version, config hash and input hashes.

The comparison rules (content, not bytes, for HDF5; wall-clock ``time_s`` left out) are in
tests/helpers/compare_outputs.py and docs/REPRODUCIBILITY.md.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SPEAKER = "demo"
STAGES = ("ingest", "headcorrect", "lipwidth", "segments", "parameters", "targets")


def _per_sweep(files) -> list:
    return [k for k in files if k.endswith(".h5") and k.split("/")[1] in STAGES]


from helpers import compare_outputs as cmp  # noqa: E402


# ---------------------------------------------------------------------------------------------
# the comparison itself

def _write(path, values, t_s=1.0, extra_attr=None):
    with h5py.File(path, "w") as f:
        f.attrs["info_json"] = json.dumps({"code_version": "x", "config_hash": "h",
                                           "inputs": {"a": "1"}})
        g = f.create_group("LJawH")
        g.create_dataset("I", data=np.asarray(values, float), track_times=True)
        g.attrs["time_s"] = t_s
        if extra_attr:
            g.attrs[extra_attr] = 1


def test_hdf5_compared_by_content_not_bytes(tmp_path):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    _write(a, [0.1, np.nan, 2.0], t_s=0.5)
    time.sleep(1.1)  # a different creation timestamp in the file
    _write(b, [0.1, np.nan, 2.0], t_s=9.0)
    r = cmp.compare_file(a, b)
    assert not r["bytes_equal"]
    assert r["content_equal"], r["differences"]


def test_hdf5_difference_found(tmp_path):
    a, b, c = tmp_path / "a.h5", tmp_path / "b.h5", tmp_path / "c.h5"
    _write(a, [0.1, 1.0])
    _write(b, [0.1, 1.0 + 1e-15])
    _write(c, [0.1, 1.0], extra_attr="new")
    assert cmp.compare_file(a, b)["differences"] == ["/LJawH/I"]
    assert cmp.compare_file(a, b, digits=12)["content_equal"]
    assert cmp.compare_file(a, c)["differences"] == ["/LJawH@new"]


def test_json_volatile_keys_and_rounding(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"rows": [{"rmse": 0.1234567891234, "time_s": 1.0}], "n": 3}))
    b.write_text(json.dumps({"rows": [{"rmse": 0.1234567891299, "time_s": 7.0}], "n": 3}))
    assert cmp.compare_file(a, b)["differences"] == ["/rows[0]/rmse"]
    assert cmp.compare_file(a, b, digits=10)["content_equal"]


def test_input_hash_of_a_file_that_differs_only_in_wall_time_is_no_difference(tmp_path):
    import hashlib

    for run, t in (("a", 1.0), ("b", 2.0)):
        d = tmp_path / run / "spk"
        d.mkdir(parents=True)
        model = json.dumps({"I": [0.1], "time_s": t})
        (d / "model.json").write_text(model)
        sha = hashlib.sha256(model.encode()).hexdigest()
        (d / "eval.json").write_text(json.dumps(
            {"rmse": 0.2, "provenance": {"inputs": {"derived/spk/model.json": sha}}}))
    res = cmp.compare_trees(tmp_path / "a", tmp_path / "b")
    assert res["equal"], res["files"]


def test_trees_report_missing_files(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (tmp_path / "a" / "x.csv").write_text("1\n")
    (tmp_path / "b" / "x.csv").write_text("1\n")
    (tmp_path / "a" / "y.json").write_text("{}")
    res = cmp.compare_trees(tmp_path / "a", tmp_path / "b")
    assert res["only_a"] == ["y.json"] and not res["equal"]


# ---------------------------------------------------------------------------------------------
# two runs of the workflow on the tiny fixture

TARGETS = [f"derived/{SPEAKER}/{p}" for p in (
    "pattern_db.h5", "pattern_db.csv", "normalisation.json", "models/dominance.h5",
    "models/dominance.json", "models/dominance_seed.h5", "models/dominance_seed.json",
    "evaluation.csv")]


def snapshot_project(dst: Path) -> Path:
    """The tracked (and new, not ignored) project files, the fixture config and the face model
    (or the fetch step's 'unavailable' marker: the fixture has no video)."""
    try:
        files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.splitlines()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("needs a git checkout of the project to snapshot it")
    for rel in files:
        src = ROOT / rel
        if src.is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / rel)
    model = ROOT / "resources" / "face_landmark.tflite"
    (dst / "resources").mkdir(exist_ok=True)
    if model.is_file():
        shutil.copy2(model, dst / "resources" / model.name)
    else:
        (dst / "resources" / model.name).write_text(
            json.dumps({"unavailable": "test fixture without video"}))
    shutil.copy2(ROOT / ".test" / "config_tiny" / "config.yaml", dst / "fixture.yaml")
    return dst


def run_fixture(work: Path, targets=TARGETS, extra=()) -> float:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "snakemake", "--configfile", "fixture.yaml",
                        "--cores", "2", *extra, *targets], cwd=work, capture_output=True,
                       text=True, env=dict(os.environ, PYTHONHASHSEED="0"))
    if p.returncode != 0:
        raise AssertionError(f"workflow failed in {work}:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    return time.perf_counter() - t0


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("repro")
    a = snapshot_project(base / "a")
    b = base / "b"
    shutil.copytree(a, b)  # the same code for both runs, whatever colleagues commit meanwhile
    ta = run_fixture(a)
    tb = run_fixture(b)
    print(f"fixture runs: {ta:.1f} s and {tb:.1f} s")
    return a, b


@pytest.mark.slow
def test_raw_data_identical(two_runs):
    a, b = two_runs
    files = sorted(p.relative_to(a) for p in (a / "raw").rglob("*") if p.is_file())
    assert files
    for rel in files:
        assert cmp.sha256(a / rel) == cmp.sha256(b / rel), rel


@pytest.mark.slow
def test_pattern_db_bit_for_bit(two_runs):
    a, b = two_runs
    for rel in (f"derived/{SPEAKER}/pattern_db.h5", f"derived/{SPEAKER}/pattern_db.csv",
                f"derived/{SPEAKER}/normalisation.json"):
        assert cmp.sha256(a / rel) == cmp.sha256(b / rel), rel


@pytest.mark.slow
def test_models_identical_but_wall_time(two_runs):
    a, b = two_runs
    for rel in ("models/dominance.h5", "models/dominance_seed.h5", "models/dominance.json",
                "models/dominance_seed.json"):
        r = cmp.compare_file(a / "derived" / SPEAKER / rel, b / "derived" / SPEAKER / rel)
        assert r["content_equal"], (rel, r["differences"])
    with h5py.File(a / "derived" / SPEAKER / "models" / "dominance.h5") as fa, \
            h5py.File(b / "derived" / SPEAKER / "models" / "dominance.h5") as fb:
        for p in fa:
            if isinstance(fa[p], h5py.Group):
                np.testing.assert_array_equal(fa[p]["I"][()], fb[p]["I"][()])
                np.testing.assert_array_equal(fa[p]["D"][()], fb[p]["D"][()])


@pytest.mark.slow
def test_every_output_identical_in_content(two_runs):
    a, b = two_runs
    res = cmp.compare_trees(a / "derived", b / "derived")
    bad = {k: v["differences"] for k, v in res["files"].items() if not v["content_equal"]}
    assert res["equal"], (bad, res["only_a"], res["only_b"])
    # only the wall-clock times differ, so all the per-sweep HDF5 files are bit for bit equal
    per_sweep = _per_sweep(res["files"])
    assert per_sweep and all(res["files"][k]["bytes_equal"] for k in per_sweep)


@pytest.mark.slow
def test_per_sweep_outputs_record_provenance(two_runs):
    a, _ = two_runs
    rep = cmp.provenance_report(a / "derived")
    per_sweep = {k: rep[k] for k in _per_sweep(rep)}
    assert per_sweep
    assert not {k: v for k, v in per_sweep.items() if v}
    with h5py.File(a / "derived" / SPEAKER / "targets" / "p-a.h5") as f:
        info = json.loads(f.attrs["info_json"])
    assert info["code_version"] and len(info["config_hash"]) == 64
    assert set(info["inputs"]) == {f"derived/{SPEAKER}/parameters/p-a.h5",
                                   f"derived/{SPEAKER}/segments/p-a.h5"}
    assert info["inputs"][f"derived/{SPEAKER}/segments/p-a.h5"] == cmp.sha256(
        a / "derived" / SPEAKER / "segments" / "p-a.h5")


@pytest.mark.slow
def test_aggregates_record_provenance(two_runs):
    a, _ = two_runs
    rep = cmp.provenance_report(a / "derived")
    wanted = [f"{SPEAKER}/{p}" for p in ("reference.json", "normalisation.json",
                                         "pattern_db.h5", "models/dominance.h5",
                                         "models/dominance_seed.h5", "evaluation.json")]
    lacking = {k: rep[k] for k in wanted if rep.get(k)}
    assert not lacking, lacking
