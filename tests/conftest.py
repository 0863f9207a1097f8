"""Shared fixtures: where the real recordings are, and a temporary project folder."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "real"


@pytest.fixture
def real_dir():
    """../shared/data/real, or skip when this clone has no such folder."""
    if not REAL.is_dir():
        pytest.skip(f"real recordings not found at {REAL} (only present in the lab workspace)")
    return REAL


@pytest.fixture(scope="session")
def real_run(tmp_path_factory):
    """The project after one ``snakemake all`` over every real recording
    (tests/helpers/real_run.py), shared by the real-data tests; skips without ../shared."""
    from helpers.real_run import run_all
    from test_hardening import copy_project, snakemake

    if not REAL.is_dir():
        pytest.skip(f"real recordings not found at {REAL}")
    proj = copy_project(tmp_path_factory.mktemp("real_proj"))
    return run_all(proj, REAL, pytest.skip, snakemake)
