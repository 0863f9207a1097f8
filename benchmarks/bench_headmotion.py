"""Ingest + head correction throughput: ``python benchmarks/bench_headmotion.py``.

Generates the 135-pattern demo corpus (plus rest trials, no video) into a temporary folder,
then on one core: reads every sweep with the session reader (AG100 decode, SHA-256, protocol)
and removes head motion (gap filling, rigidity QC, filters, rigid transform). Prints samples
per second and the multiple of real time (goal >= 1000x per core; CPU time of this process, so
other load on the machine does not count), with and without the step's HDF5 output, and compares the vectorised transform against the same transform written as a
per-sample Python loop, measured in the same run.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline import headmotion as H  # noqa: E402
from pipeline.config import validate  # noqa: E402
from pipeline.io import read_session_sweep  # noqa: E402
from pipeline.session import load_session  # noqa: E402
from pipeline.demo.simulate import simulate_speaker  # noqa: E402
from pipeline.sweep import write_sweep  # noqa: E402


def loop_transform(pos_mm, nose_mm, incisor_mm, reference_angle_rad):
    """Baseline: the head-fixed transform one sample (and coil) at a time."""
    n, c, _ = pos_mm.shape
    out = np.empty_like(pos_mm)
    for i in range(n):
        vx = incisor_mm[i, 0] - nose_mm[i, 0]
        vy = incisor_mm[i, 1] - nose_mm[i, 1]
        phi = reference_angle_rad - math.atan2(vy, vx)
        cs, sn = math.cos(phi), math.sin(phi)
        for j in range(c):
            dx = pos_mm[i, j, 0] - incisor_mm[i, 0]
            dy = pos_mm[i, j, 1] - incisor_mm[i, 1]
            out[i, j, 0] = cs * dx - sn * dy
            out[i, j, 1] = sn * dx + cs * dy
    return out


def best_of(fn, repeat=3):
    """Least CPU time (s) of ``repeat`` runs: CPU time is what one core spends, and unlike
    wall time it does not count the waits when other jobs share the machine."""
    times = []
    for _ in range(repeat):
        t = time.process_time()
        fn()
        times.append(time.process_time() - t)
    return min(times)


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        demo = validate({"demo": {"video": False}}, "config")["demo"]
        t = time.perf_counter()
        simulate_speaker(tmp / "demo", "demo", demo, threads=1)
        t_sim = time.perf_counter() - t
        session = load_session(tmp / "demo" / "session.yaml")
        entries = session.doc["sweeps"]
        sweeps = [read_session_sweep(session, e) for e in entries]  # warm-up (imports, cache)
        rest = [s for s, e in zip(sweeps, entries) if e["kind"] == "rest"]
        ref = H.reference_from_sweeps(rest)
        H.correct_sweep(sweeps[-1], ref)
        n_samples = sum(s.n_samples for s in sweeps)
        real_s = sum(s.duration_s for s in sweeps)

        def ingest():
            return [read_session_sweep(session, e) for e in entries]

        def ingest_correct():
            for e in entries:
                H.correct_sweep(read_session_sweep(session, e), ref)

        def ingest_correct_write():
            for k, e in enumerate(entries):
                out, qc = H.correct_sweep(read_session_sweep(session, e), ref)
                write_sweep(tmp / "out" / f"{k}.h5", out, "headcorrect", qc=qc)

        t_ing = best_of(ingest)
        t_all = best_of(ingest_correct)
        t_io = best_of(ingest_correct_write, repeat=1)

        # the transform alone: vectorised vs per-sample loop, on the same filtered references
        prepared = []
        for s in sweeps:
            pos = s.pos_mm.copy()
            pos[~s.valid] = np.nan
            pos, _ = H.fill_gaps(pos, s.fs_hz, 0.05)
            refs = H.lowpass(pos[:, [0, 1]], s.fs_hz, 5.0, 4)
            prepared.append((pos, refs[:, 0], refs[:, 1]))
        ang = np.radians(ref["angle_deg"])
        t_vec = best_of(lambda: [H.rigid_transform(p, a, b, ang) for p, a, b in prepared])
        t_loop = best_of(lambda: [loop_transform(p, a, b, ang) for p, a, b in prepared],
                         repeat=1)
        for (p, a, b) in prepared[:5]:
            assert np.allclose(H.rigid_transform(p, a, b, ang)[0], loop_transform(p, a, b, ang),
                               equal_nan=True)
        t_loop_all = t_all - t_vec + t_loop  # the whole step with the loop transform

    print(f"corpus: {len(entries)} sweeps, {n_samples} samples, {real_s:.1f} s of recording "
          f"(simulated in {t_sim:.2f} s)")
    print(f"ingest only:                {t_ing:.3f} s  {n_samples / t_ing:12.0f} samples/s  "
          f"{real_s / t_ing:8.0f}x real time")
    print(f"ingest + headcorrect:       {t_all:.3f} s  {n_samples / t_all:12.0f} samples/s  "
          f"{real_s / t_all:8.0f}x real time  (goal >= 1000x per core)")
    t_hc = t_all - t_ing
    print(f"  of which headcorrect:     {t_hc:.3f} s  {n_samples / t_hc:12.0f} samples/s  "
          f"{real_s / t_hc:8.0f}x real time")
    print(f"  + HDF5 output per sweep:  {t_io:.3f} s  {n_samples / t_io:12.0f} samples/s  "
          f"{real_s / t_io:8.0f}x real time")
    print(f"transform, vectorised:      {t_vec:.4f} s  {n_samples / t_vec:12.0f} samples/s")
    print(f"transform, per-sample loop: {t_loop:.4f} s  {n_samples / t_loop:12.0f} samples/s")
    print(f"ratio loop / vectorised (transform):          {t_loop / t_vec:8.1f}x")
    print(f"ratio loop / vectorised (ingest+headcorrect): {t_loop_all / t_all:8.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
