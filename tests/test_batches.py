"""Batches of sweeps per job (config ``sweeps_per_job``, rules/batches.smk): the DAG, and a
batched run against one job per sweep."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _snapshot(dst: Path) -> Path:
    try:
        files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.splitlines()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("needs a git checkout of the project to snapshot it")
    for rel in files:
        if (ROOT / rel).is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, dst / rel)
    shutil.copy2(ROOT / ".test" / "config_tiny" / "config.yaml", dst / "fixture.yaml")
    return dst


def _dry_run(work: Path, *config) -> str:
    p = subprocess.run([sys.executable, "-m", "snakemake", "-n", "-p", "--configfile",
                        "fixture.yaml", "--config", *config, "--", "all"], cwd=work,
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return p.stdout + p.stderr


def test_batches_replace_the_per_sweep_jobs(tmp_path):
    work = _snapshot(tmp_path / "w")
    one = _dry_run(work, "sweeps_per_job=1")
    four = _dry_run(work, "sweeps_per_job=4")
    jobs1 = set(re.findall(r"^rule (process_sweeps?(?:_\d+)?):", one, flags=re.M))
    jobs4 = re.findall(r"^rule (process_sweeps?(?:_\d+)?):", four, flags=re.M)
    assert jobs1 == {"process_sweep"}
    # the fixture's 9 sweeps (2 rest trials, 3 patterns, 4 sentences) in batches of 4, 4, 1
    assert sorted(jobs4) == ["process_sweeps_1", "process_sweeps_2", "process_sweeps_3"]
    # each batch runs process_sweep's own command for each of its sweeps
    sweeps = re.findall(r"process-sweep .*?--sweep (\S+) .*?--ingest derived/demo/ingest/\1\.h5",
                        one)
    assert len(sweeps) == 9
    for sw in sweeps:
        assert len(re.findall(rf"process-sweep .*?--sweep {re.escape(sw)} .*?--ingest "
                              rf"derived/demo/ingest/{re.escape(sw)}\.h5", four)) == 1, sw
        assert f"derived/demo/targets/{sw}.h5" in four


@pytest.mark.slow
def test_batched_run_gives_the_same_outputs_and_report(tmp_path):
    """The tiny fixture run end to end in batches of 4 sweeps: every output equal in content to
    the run with one job per sweep, each sweep's log written, and Snakemake's report listing
    every sweep's lip-width QA plot."""
    import os

    from helpers import compare_outputs as cmp
    from test_reproducible import run_fixture, snapshot_project

    one = snapshot_project(tmp_path / "one")
    four = tmp_path / "four"
    shutil.copytree(one, four)
    run_fixture(one, targets=["all"])
    run_fixture(four, targets=["all"], extra=["--config", "sweeps_per_job=4", "--"])
    res = cmp.compare_trees(one / "derived", four / "derived")
    bad = {k: v["differences"] for k, v in res["files"].items() if not v["content_equal"]}
    assert res["equal"], (bad, res["only_a"], res["only_b"])
    sweeps = sorted(p.stem for p in (one / "derived" / "demo" / "targets").glob("*.h5"))
    assert len(sweeps) == 9
    assert sorted(p.stem for p in (four / "logs" / "demo" / "sweeps").glob("*.log")) == sweeps
    p = subprocess.run([sys.executable, "-m", "snakemake", "--configfile", "fixture.yaml",
                        "--config", "sweeps_per_job=4", "--report", "report.html", "--", "all"],
                       cwd=four, capture_output=True, text=True,
                       env=dict(os.environ, PYTHONHASHSEED="0"))
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    added = re.findall(r"Adding (\S+\.png)", p.stdout + p.stderr)
    assert sorted(set(added) & {f"{s}.png" for s in sweeps}) == [f"{s}.png" for s in sweeps]
    assert "WARNING" not in p.stdout + p.stderr
