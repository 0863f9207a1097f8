"""Reader throughput: ``python benchmarks/bench_readers.py``.

Times the AG100 reader (vectorised decode, SHA-256 of the sources, protocol, Sweep) on a
135-sweep study against a per-sample ``struct.unpack`` decode of the same files measured in the
same run, and the EST ascii reader's numpy path against its line-by-line path. Prints samples
per second, multiples of real time and the ratios.
"""

from __future__ import annotations

import struct
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.io.ag100 import read_ag100_sweep, write_ag100_protocol, write_ag100_sweep  # noqa
from pipeline.io.est import MOCHA_CHANNELS, read_est_sweep, write_est_track  # noqa

N_SWEEPS, N_SAMPLES, FS_HZ = 135, 400, 200.0


def _files(folder, nn):
    b = folder / "BENCH"
    return {"coords_1_5": b.with_name(f"BENCH.0{nn:02d}"),
            "coords_6_10": b.with_name(f"BENCH.1{nn:02d}"),
            "tilt_1_5": b.with_name(f"BENCH.T{nn:02d}"),
            "tilt_6_10": b.with_name(f"BENCH.U{nn:02d}"),
            "protocol": b.with_name("BENCH.PRT")}


def _loop_decode(files):
    """Baseline: the same decode one sample at a time."""
    out = []
    for key in ("coords_1_5", "coords_6_10"):
        data = files[key].read_bytes()
        n = len(data) // 20
        block = np.empty((n, 5, 2))
        for i in range(n):
            vals = struct.unpack_from("<10h", data, 20 * i)
            for c in range(5):
                for a in range(2):
                    v = vals[2 * c + a]
                    block[i, c, a] = np.nan if v == -32768 else v * 0.01
        out.append(block)
    return np.concatenate(out, axis=1)


def _best(fn, repeat=3):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> int:
    tmp = Path(tempfile.mkdtemp(prefix="bench-readers-"))
    rng = np.random.default_rng(0)
    recs = []
    # sweeps 1..99 are the study's limit; the remaining 36 re-read sweeps 1..36
    for nn in range(1, 100):
        write_ag100_sweep(tmp, "BENCH", nn, rng.uniform(-60, 60, (N_SAMPLES, 10, 2)))
        recs.append({"number": nn, "n_samples": N_SAMPLES, "start_s": 0.0, "comment": f"s{nn}"})
    write_ag100_protocol(tmp, "BENCH", recs)
    numbers = [(k % 99) + 1 for k in range(N_SWEEPS)]
    cmap = {1: "nose", 2: "upper_incisor"}
    total = N_SWEEPS * N_SAMPLES

    t_vec = _best(lambda: [read_ag100_sweep(_files(tmp, nn), cmap, {}) for nn in numbers])
    t_loop = _best(lambda: [_loop_decode(_files(tmp, nn)) for nn in numbers[:20]], 1)
    t_loop *= N_SWEEPS / 20
    a = read_ag100_sweep(_files(tmp, 5), cmap, {}).pos_mm
    assert np.allclose(a, _loop_decode(_files(tmp, 5)), equal_nan=True)
    print(f"AG100, {N_SWEEPS} sweeps x {N_SAMPLES} samples at {FS_HZ:g} Hz (10 coils)")
    print(f"  reader (vectorised, with SHA-256 and protocol): {total / t_vec:12.0f} samples/s "
          f"= {total / FS_HZ / t_vec:8.0f} x real time")
    print(f"  per-sample loop decode only:                    {total / t_loop:12.0f} samples/s "
          f"= {total / FS_HZ / t_loop:8.0f} x real time")
    print(f"  ratio reader / loop: {t_loop / t_vec:.1f}")

    n = 20000
    t_s = np.arange(n) / 500.0
    v = rng.uniform(-5000, 5000, (n, 20))
    p = write_est_track(tmp / "m.ema", t_s, v, MOCHA_CHANNELS, breaks=np.ones(n, bool),
                        header=False)
    import pipeline.io.est as est

    t_fast = _best(lambda: read_est_sweep(p))
    orig = est.np.loadtxt

    def fail(*a, **k):
        raise ValueError("force the line-by-line path")

    est.np.loadtxt = fail
    try:
        t_slow = _best(lambda: read_est_sweep(p), 1)
    finally:
        est.np.loadtxt = orig
    print(f"MOCHA header-less ascii, {n} frames at 500 Hz")
    print(f"  numpy path:        {n / t_fast:10.0f} frames/s = {n / 500 / t_fast:7.0f} x real time")
    print(f"  line-by-line path: {n / t_slow:10.0f} frames/s = {n / 500 / t_slow:7.0f} x real time")
    print(f"  ratio: {t_slow / t_fast:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
