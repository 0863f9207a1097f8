"""The dominance fit on real utterance chains: 100 and 1000 utterances (about 4 000 and
40 000 tokens), all six parameters.

    python benchmarks/bench_tokenfit.py [--sizes 100 1000] [--jobs 2] [--tokens 40]

The corpus is made from a known model (English phone set's 25 visemes, random I, D) with
noise of SD 0.01: chains of about ``--tokens`` visemes, mostly alternating C and V, with a
pause after a phrase of 12 or more now and then (the fit's window reaches the pauses). Goal:
1000 utterances fitted in <= 10 s wall on 2 cores (``--jobs`` processes, one parameter each),
and the cost per token flat from 100 to 1000 utterances: the ratio of the two per-token costs
is printed (the 100-utterance run is the baseline of the same run). The machine is a shared
VM: the workflow benchmark's fixed pure-Python loop is timed before and after (its usual pace
on this machine, idle, is 1.2 s).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from pipeline.inventory import PARAMETERS  # noqa: E402
from pipeline.phonesets import load_phoneset  # noqa: E402
from pipeline.tokenfit import fit_all, synthetic_utterances  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_workflow import machine_speed_s  # noqa: E402  (the same loop as every benchmark)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--tokens", type=int, default=40)
    a = ap.parse_args(argv)
    ps = load_phoneset("en_arpabet")
    V = len(ps.visemes)
    rng = np.random.default_rng(3)
    I = {p: rng.uniform(0.05, 0.95, V) for p in PARAMETERS}
    D = {p: rng.uniform(0.1, 1.0, V) for p in PARAMETERS}
    speed0 = machine_speed_s()
    print(f"machine: speed loop {speed0:.2f} s; {os.cpu_count()} cores; "
          f"load average {os.getloadavg()[0]:.1f}")
    per_token = {}
    for n in a.sizes:
        utts = synthetic_utterances(n, ps.consonants, ps.vowels, I, D, noise=0.01, seed=n,
                                    mean_tokens=a.tokens)
        n_tok = sum(len(u["tokens"]["viseme"]) for u in utts)
        t = time.perf_counter()
        fits = fit_all(utts, ps.visemes, PARAMETERS, starts=1, processes=a.jobs)
        wall = time.perf_counter() - t
        cpu = sum(f.time_s for f in fits.values())
        per_token[n] = wall / n_tok
        err = max(float(np.abs(f.D - D[p])[f.identifiable].max(initial=0.0))
                  for p, f in fits.items())
        rmse = np.mean([f.rmse for f in fits.values()])
        print(f"{n:5d} utterances, {n_tok:6d} tokens, window {fits['LJawH'].info['window']}: "
              f"six parameters in {wall:.2f} s wall on {a.jobs} processes ({cpu:.2f} s of fits), "
              f"{per_token[n] * 1e6:.1f} us per token; mean RMSE {rmse:.4f} (noise 0.01); "
              f"identifiable D within {err:.3f} of the truth")
    if len(a.sizes) > 1:
        lo, hi = min(a.sizes), max(a.sizes)
        print(f"cost per token {hi} / {lo} utterances: {per_token[hi] / per_token[lo]:.2f} "
              f"(flat = 1)")
    print(f"speed loop at the end: {machine_speed_s():.2f} s; load average "
          f"{os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
