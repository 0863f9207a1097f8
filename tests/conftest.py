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
