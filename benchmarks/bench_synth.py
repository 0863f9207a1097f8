"""Synthesis speed: 10 minutes of phones to six tracks at 100 Hz (docs/MODELS.md).

    python benchmarks/bench_synth.py [--minutes 10] [--rate 100] [--repeat 3]

A random German phone chain (SAMPA phones incl. diphthongs, affricates, /h/ and pauses, 40 to
160 ms each) is mapped to visemes and synthesised with both models (dominance: a random model;
pattern: a database made from it). Times the best of ``--repeat`` runs of phone chain ->
tracks (the CSV writing is timed separately) and prints the real-time factor against the goal
of 10^4, and against the dense (L x L) equation 2 of ``dominance_targets`` on the first
two minutes as a baseline measured in the same run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from pipeline.fit import DominanceModel, db_from_model  # noqa: E402
from pipeline.inventory import PARAM_RANGE, PARAMETERS, VISEME_IDS  # noqa: E402

PHONES = ["p", "b", "m", "t", "d", "n", "k", "g", "N", "f", "v", "s", "z", "S", "C", "j", "x",
          "R", "l", "h", "?", "a", "a:", "e:", "i:", "o:", "u:", "E", "2:", "y:", "I", "O", "U",
          "9", "Y", "@", "6", "aI", "aU", "OY", "ts", "pf", "tS"]


def phone_chain(minutes: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    n = int(minutes * 60 / 0.1 * 1.1)
    names = rng.choice(PHONES, n)
    dur = rng.uniform(0.04, 0.16, n)
    names[rng.random(n) < 0.03] = "_"  # pauses
    t = np.cumsum(dur)
    k = int(np.searchsorted(t, minutes * 60))
    return list(zip(names[:k].tolist(), dur[:k].tolist()))


def best(fn, repeat):
    out, ts = None, []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return min(ts), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    import tempfile

    from pipeline.dominance import dominance_targets, with_pause
    from pipeline.patternmodel import PatternModel
    from pipeline.phonechain import viseme_chain
    from pipeline.synthesize import dominance_chain_targets, synthesize, tracks_table

    rng = np.random.default_rng(1)
    I = {p: rng.uniform(*PARAM_RANGE[p], len(VISEME_IDS)) for p in PARAMETERS}
    D = {p: rng.uniform(0.05, 1.0, len(VISEME_IDS)) for p in PARAMETERS}
    model = DominanceModel(I, D)
    pm = PatternModel(db_from_model(I, D, noise=0.01))
    phones = phone_chain(a.minutes)
    speech_s = sum(d for _, d in phones)
    goal = 1e4
    print(f"{len(phones)} phones, {speech_s:.1f} s of speech, {a.rate:g} Hz")
    for name, kw in (("dominance", {"dominance": model}), ("pattern", {"pattern_model": pm})):
        dt, syn = best(lambda: synthesize(viseme_chain(phones), name, rate_hz=a.rate, **kw),
                       a.repeat)
        print(f"{name:9s}: {dt * 1e3:8.1f} ms  {speech_s / dt:10.0f} x real time "
              f"({speech_s / dt / goal:.1f} x the goal of 10^4), {syn.t_s.size} frames")
    with tempfile.TemporaryDirectory() as tmp:
        def write():
            np.savetxt(Path(tmp) / "t.csv", tracks_table(syn), fmt="%.6g", delimiter=",")
        dt_w, _ = best(write, 1)
    print(f"CSV writing (not part of the goal): {dt_w * 1e3:.0f} ms")
    # baseline: the dense equation 2 (an L x L weight matrix) on the first two minutes
    ch = viseme_chain(phone_chain(min(a.minutes, 2.0)))
    two_s = ch.duration_s
    from pipeline.synthesize import _INDEX
    idx = np.array([_INDEX[v] for v in ch.visemes])
    dt_dense, _ = best(lambda: [dominance_targets(idx, *with_pause(I[p], D[p])) for p in
                                PARAMETERS], 1)
    dt_band, _ = best(lambda: dominance_chain_targets(ch.visemes, I, D), a.repeat)
    print(f"equation 2 targets, {two_s:.0f} s: dense {dt_dense * 1e3:.0f} ms, banded "
          f"{dt_band * 1e3:.1f} ms: {dt_dense / dt_band:.0f} x faster")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
