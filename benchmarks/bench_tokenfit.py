"""The dominance fit on real utterance chains: 100 and 1000 utterances (about 4 000 and
40 000 tokens), all six parameters.

    python benchmarks/bench_tokenfit.py [--sizes 100 1000] [--jobs 2] [--tokens 40]
                                        [--no-baseline]

The corpus is made from a known model (English phone set's 25 visemes, random I, D) with
noise of SD 0.01: chains of about ``--tokens`` visemes, mostly alternating C and V, with a
pause after a phrase of 12 or more now and then (the fit's window reaches the pauses). Goal:
1000 utterances fitted in <= 10 s wall on 2 cores (``--jobs`` processes, one parameter each),
and the cost per token flat from 100 to 1000 utterances: the ratio of the two per-token costs
is printed (the 100-utterance run is the baseline of the same run). On the largest corpus the
fit is run a second time with the reference solver (scipy's trust-region reflective, the
same residuals and Jacobian): its time, the ratio and the largest differences of the fitted
I, D (identifiable visemes) and RMSE. The machine is a shared VM: the workflow benchmark's
fixed pure-Python loop is timed before and after (its usual pace on this machine is 1.2 s),
and the times are also given scaled by it to that pace.
"""

from __future__ import annotations

import argparse
import os
import resource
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


USUAL_LOOP_S = 1.2  # the speed loop's usual time on this machine


def cpu_s() -> float:
    """CPU seconds of this process and its finished children (the fit's workers)."""
    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                 resource.getrusage(resource.RUSAGE_CHILDREN)))


def timed_fit(utts, visemes, jobs, options=None):
    """(fits, wall s, CPU s) of fitting all six parameters, the problems' set-up included."""
    t, c = time.perf_counter(), cpu_s()
    fits = fit_all(utts, visemes, PARAMETERS, starts=1, processes=jobs, options=options)
    return fits, time.perf_counter() - t, cpu_s() - c


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--tokens", type=int, default=40)
    ap.add_argument("--no-baseline", action="store_true",
                    help="skip the reference solver's run on the largest corpus")
    a = ap.parse_args(argv)
    ps = load_phoneset("en_arpabet")
    V = len(ps.visemes)
    rng = np.random.default_rng(3)
    I = {p: rng.uniform(0.05, 0.95, V) for p in PARAMETERS}
    D = {p: rng.uniform(0.1, 1.0, V) for p in PARAMETERS}
    speed0 = machine_speed_s()
    print(f"machine: speed loop {speed0:.2f} s (usual {USUAL_LOOP_S} s); {os.cpu_count()} "
          f"cores; load average {os.getloadavg()[0]:.1f}")
    per_token, runs = {}, {}
    for n in a.sizes:
        utts = synthetic_utterances(n, ps.consonants, ps.vowels, I, D, noise=0.01, seed=n,
                                    mean_tokens=a.tokens)
        n_tok = sum(len(u["tokens"]["viseme"]) for u in utts)
        fits, wall, cpu = timed_fit(utts, ps.visemes, a.jobs)
        per_token[n] = wall / n_tok
        runs[n] = (utts, fits, wall, cpu, n_tok)
        err = max(float(np.abs(f.D - D[p])[f.identifiable].max(initial=0.0))
                  for p, f in fits.items())
        rmse = np.mean([f.rmse for f in fits.values()])
        print(f"{n:5d} utterances, {n_tok:6d} tokens, window {fits['LJawH'].info['window']}: "
              f"six parameters in {wall:.2f} s wall on {a.jobs} processes, {cpu:.2f} s CPU, "
              f"{per_token[n] * 1e6:.1f} us wall and {cpu / n_tok * 1e6:.1f} us CPU per token, "
              f"{sum(f.info['nfev'] for f in fits.values())} evaluations; mean RMSE "
              f"{rmse:.4f} (noise 0.01); identifiable D within {err:.3f} of the truth",
              flush=True)
    if len(a.sizes) > 1:
        lo, hi = min(a.sizes), max(a.sizes)
        print(f"cost per token {hi} / {lo} utterances: {per_token[hi] / per_token[lo]:.2f} "
              f"(flat = 1)")
    big = max(a.sizes)
    utts, fits, wall, cpu, n_tok = runs[big]
    if not a.no_baseline:
        ref, rwall, rcpu = timed_fit(utts, ps.visemes, a.jobs, {"solver": "trf"})
        dI = max(float(np.abs(fits[p].I - ref[p].I)[fits[p].I_identifiable].max(initial=0.0))
                 for p in PARAMETERS)
        dD = max(float(np.abs(fits[p].D - ref[p].D)[fits[p].identifiable].max(initial=0.0))
                 for p in PARAMETERS)
        dR = max(abs(fits[p].rmse - ref[p].rmse) for p in PARAMETERS)
        print(f"reference solver (scipy trf, lsmr) on {big} utterances: {rwall:.2f} s wall, "
              f"{rcpu:.2f} s CPU, {sum(f.info['nfev'] for f in ref.values())} evaluations; "
              f"ours {rwall / wall:.2f}x faster wall, {rcpu / cpu:.2f}x CPU; largest "
              f"differences: I {dI:.2e}, D {dD:.2e} (identifiable), RMSE {dR:.2e}")
    speed1 = machine_speed_s()
    scale = USUAL_LOOP_S / (0.5 * (speed0 + speed1))
    print(f"speed loop at the end: {speed1:.2f} s; load average {os.getloadavg()[0]:.1f}")
    print(f"{big} utterances scaled to the loop's usual pace (x{scale:.2f}): {wall * scale:.2f} s "
          f"wall, {cpu * scale:.2f} s CPU (goal: <= 10 s wall on 2 cores)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
