"""Binary readers under fuzzing: a valid sweep or the project's own error,
never another exception, a hang or unbounded memory.

The bounded run (``tests/helpers/fuzz_readers.py``: worker process under RLIMIT_AS, per-input
time limit) runs here with a small count; the property tests add round trips of random
valid data. tests/test_io_fuzz.py mutates every reader's files in-process; this file adds
the process isolation, random (not only mutated) inputs and the properties.
"""

import random
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.errors import PipelineError

from helpers import fuzz_readers as FZ

SETTINGS = settings(max_examples=80, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.function_scoped_fixture])


@pytest.mark.parametrize("reader", FZ.READERS)
def test_bounded_fuzz_run_finds_no_crash(reader, tmp_path):
    res = FZ.fuzz([reader], n=150, seed=7, save=tmp_path / "failing", time_limit=10.0)[reader]
    c = res["counts"]
    assert c["crash"] == c["memory"] == c["hang"] == 0, res["failures"][:3]
    assert c["ok"] + c["error"] == 150 and c["error"] > 0


def test_harness_catches_hangs_and_memory_blow_ups(tmp_path):
    r = FZ.Runner(tmp_path, memory_limit=2 << 30, time_limit=1.0)
    try:
        assert r.run("selftest-hang", "x", b"", {})[0] == "hang"
        assert r.run("selftest-memory", "x", b"", {})[0] == "memory"
    finally:
        r.close()


# ---------------------------------------------------------------------------------------------
# properties, in-process


TMP = Path(tempfile.mkdtemp(prefix="massy-prop-"))
SEEDS = FZ.make_seeds(TMP, random.Random(3))


def _read(reader, name, data):
    for n, b in SEEDS[reader].items():
        (TMP / n).write_bytes(b)
    (TMP / name).write_bytes(data)
    try:
        sw = FZ.read_input(reader, TMP, name)
    except PipelineError:
        return None
    assert sw.pos_mm.ndim == 3 and sw.pos_mm.shape[2] == 2
    assert len(sw.roles) == sw.pos_mm.shape[1] and sw.fs_hz > 0
    return sw


@pytest.mark.parametrize("reader", FZ.READERS)
def test_random_bytes_give_a_sweep_or_our_error(reader):
    names = sorted(SEEDS[reader])

    @SETTINGS
    @given(st.sampled_from(names), st.binary(max_size=3000), st.booleans())
    def check(name, data, keep_header):
        head = SEEDS[reader][name][:64] if keep_header else b""
        _read(reader, name, head + data)

    check()


@SETTINGS
@given(st.integers(1, 300), st.sampled_from([2, 4]), st.sampled_from(["little", "big"]),
       st.sampled_from(["sample_major", "channel_major"]), st.integers(0, 2**31 - 1))
def test_ag100_round_trip_of_random_valid_sweeps(n, nbytes, order, interleave, seed):
    from pipeline.io.ag100 import read_ag100_sweep, write_ag100_sweep

    rng = np.random.default_rng(seed)
    pos = np.round(rng.uniform(-150, 150, (n, 10, 2)), 2)
    pos[rng.random((n, 10)) < 0.05] = np.nan
    opts = {"int_bytes": nbytes, "byte_order": order, "interleave": interleave}
    d = Path(tempfile.mkdtemp(dir=TMP))
    write_ag100_sweep(d, "R", 3, pos, options=opts)
    files = {"coords_1_5": d / "R.003", "coords_6_10": d / "R.103", "tilt_1_5": d / "R.T03",
             "tilt_6_10": d / "R.U03", "protocol": d / "R.PRT"}
    sw = read_ag100_sweep(files, {"1": "nose"}, opts)
    got = sw.pos_mm
    assert got.shape == (n, 10, 2)
    miss = np.isnan(pos).any(axis=2)
    np.testing.assert_array_equal(np.isnan(got).any(axis=2), miss)
    np.testing.assert_allclose(got[~miss], pos[~miss], atol=0.006)


@SETTINGS
@given(st.integers(2, 200), st.integers(1, 6), st.sampled_from(["ascii", "binary"]),
       st.integers(0, 2**31 - 1))
def test_est_round_trip_of_random_valid_tracks(n, ncoils, kind, seed):
    from pipeline.io.est import read_est_sweep, write_est_track

    rng = np.random.default_rng(seed)
    names = [f"c{i}_{a}" for i in range(ncoils) for a in "xy"]
    vals = np.round(rng.uniform(-80, 80, (n, 2 * ncoils)), 3)
    p = Path(tempfile.mkdtemp(dir=TMP)) / "t.ema"
    write_est_track(p, np.arange(n) / 200.0, vals, names, data_type=kind)
    sw = read_est_sweep(p)
    assert sw.pos_mm.shape == (n, ncoils, 2)
    # default unit 0.01 mm and MOCHA's backward x (x_sign -1)
    want = vals * 0.01 * np.tile([-1.0, 1.0], ncoils)
    np.testing.assert_allclose(sw.pos_mm.reshape(n, -1), want, atol=1e-5)


@SETTINGS
@given(st.integers(1, 200), st.sampled_from([100.0, 200.0, 250.0, 500.0]),
       st.integers(0, 2**31 - 1))
def test_ssff_round_trip_of_random_valid_tracks(n, fs, seed):
    from pipeline.io.ssff import read_ssff_sweep, write_ssff

    rng = np.random.default_rng(seed)
    d = Path(tempfile.mkdtemp(dir=TMP))
    cols = {f"tt_pos{a}": np.round(rng.uniform(-50, 50, n), 3) for a in "xyz"}
    write_ssff(d / "s.tt", cols, fs)
    sw = read_ssff_sweep(d / "s")
    assert sw.n_samples == n and sw.fs_hz == pytest.approx(fs)
    assert sw.pos_mm.shape == (n, 1, 2)
