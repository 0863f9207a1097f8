"""The dominance fit: bounded least squares vs the seed's random search (docs/MODELS.md).

    python benchmarks/bench_fit.py [--db pattern_db.h5] [--factor 100] [--starts 8] [--jobs 2]

Without --db the database is made from a known dominance model with noise of SD 0.01 (the
noise floor, the SSE of the true model on those data, is printed too). All six parameters are
fitted by least squares, ``--jobs`` processes in parallel (goal: <= 1 s wall on 2 cores), then
by the seed's random search given ``--factor`` times that wall time on the same processes.
Prints both SSEs per parameter and the time ratio.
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

from pipeline.fit import (NV, db_from_model, fit_least_squares, fit_random_search,  # noqa: E402
                          problem_from_db, sse)
from pipeline.inventory import PARAM_RANGE, PARAMETERS  # noqa: E402

_DB = None


def _init(db):
    global _DB
    _DB = db
    import scipy.optimize  # noqa: F401  (import once per worker, outside the timing)


def _lsq(args):
    p, starts = args
    t, c = time.perf_counter(), time.process_time()
    r = fit_least_squares(problem_from_db(_DB, p), starts=starts, seed=7)
    return p, r.sse, time.perf_counter() - t, time.process_time() - c


def _rs(args):
    p, seconds = args
    r = fit_random_search(problem_from_db(_DB, p), seconds=seconds, seed=7)
    return p, r.sse, r.info["evaluations"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", type=Path, default=None)
    ap.add_argument("--factor", type=float, default=100.0)
    ap.add_argument("--starts", type=int, default=8)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    truth = None
    if a.db:
        from pipeline.patterndb import load_pattern_db
        db = load_pattern_db(a.db)
    else:
        rng = np.random.default_rng(11)
        I = {p: rng.uniform(*PARAM_RANGE[p], NV) for p in PARAMETERS}
        D = {p: rng.uniform(0.2, 1.0, NV) for p in PARAMETERS}
        db = db_from_model(I, D, noise=0.01, seed=3)
        truth = (I, D)
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(a.jobs, initializer=_init, initargs=(db,)) as ex:
        list(ex.map(_lsq, [(p, 1) for p in PARAMETERS]))  # warm-up: imports, first calls
        t = time.perf_counter()
        lsq = {p: (s, dt, cpu) for p, s, dt, cpu in
               ex.map(_lsq, [(p, a.starts) for p in PARAMETERS])}
        t_lsq = time.perf_counter() - t
        # the random search gets factor x the least-squares wall time on the same processes
        per_param = a.factor * t_lsq * a.jobs / len(PARAMETERS)
        t = time.perf_counter()
        rs = {p: (s, n) for p, s, n in ex.map(_rs, [(p, per_param) for p in PARAMETERS])}
        t_rs = time.perf_counter() - t
    print(f"{'param':12s} {'floor SSE':>10s} {'lsq SSE':>10s} {'seed SSE':>10s} "
          f"{'seed/lsq':>9s} {'lsq s':>7s} {'lsq cpu':>7s} {'seed evals':>10s}")
    for p in PARAMETERS:
        floor = float(sse(problem_from_db(db, p), truth[0][p], truth[1][p])) \
            if truth else float("nan")
        print(f"{p:12s} {floor:10.5f} {lsq[p][0]:10.5f} {rs[p][0]:10.5f} "
              f"{rs[p][0] / lsq[p][0]:9.2f} {lsq[p][1]:7.3f} {lsq[p][2]:7.3f} {rs[p][1]:10d}")
    tot_l, tot_r = sum(v[0] for v in lsq.values()), sum(v[0] for v in rs.values())
    print(f"least squares, all six parameters ({a.starts} starts, {a.jobs} processes): "
          f"{t_lsq:.3f} s wall (goal <= 1 s: {'met' if t_lsq <= 1 else 'NOT met'})")
    cpu = sum(v[2] for v in lsq.values())
    print(f"  CPU time {cpu:.3f} s, i.e. {cpu / a.jobs:.3f} s wall on {a.jobs} idle cores; "
          f"load average now {os.getloadavg()[0]:.1f} (another load slows the wall time)")
    print(f"random search: {t_rs:.1f} s wall = {t_rs / t_lsq:.0f} x the least-squares time")
    print(f"total SSE: least squares {tot_l:.5f}, random search {tot_r:.5f} "
          f"(ratio {tot_r / tot_l:.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
