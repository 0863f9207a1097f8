"""``python -m pipeline fit-dominance``: the dominance model of one parameter, by bounded least
squares and by the seed's random search (``merge-dominance`` joins the parameters)."""

from __future__ import annotations

import os

# the fit's linear algebra is small (270 x 48): BLAS threads only contend with each other and
# with the parallel jobs of the other parameters
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from pathlib import Path  # noqa: E402

from pipeline.steps._common import (add_options_argument, log, parse_options,  # noqa: E402
                                    setup_logging)


def add_arguments(p):
    p.add_argument("--db", required=True, type=Path, help="pattern_db.h5")
    p.add_argument("--param", required=True, help="motion parameter, e.g. LipH")
    p.add_argument("--out", required=True, type=Path, help="least-squares model (HDF5)")
    p.add_argument("--seed-out", required=True, type=Path,
                   help="the seed's random-search model (HDF5)")
    add_options_argument(p)


def model_meta(db_path, db, method: str, opts: dict) -> dict:
    from pipeline import __version__
    from pipeline.atomic import sha256_file
    from pipeline.config import config_hash

    return {"db": str(db_path), "db_sha256": sha256_file(db_path), "speaker": db.speaker,
            "syllable": int(db.syllable), "code_version": __version__, "method": method,
            "options": opts, "config_hash": config_hash(opts)}


def run(args) -> int:
    import sys

    from pipeline.errors import PipelineError
    from pipeline.fit import (fit_least_squares, fit_random_search, model_from_fits,
                              problem_from_db, save_model)
    from pipeline.inventory import PARAMETERS
    from pipeline.patterndb import load_pattern_db

    setup_logging()
    opts = parse_options(args, "fit")
    if args.param not in PARAMETERS:
        print(f"fit-dominance: --param: expected one of {', '.join(PARAMETERS)}, found "
              f"{args.param!r}", file=sys.stderr)
        return 2
    try:
        db = load_pattern_db(args.db)
    except PipelineError as e:
        print(f"fit-dominance: {e}", file=sys.stderr)
        return 2
    prob = problem_from_db(db, args.param, abort=opts["abort"])
    seed = int(opts["seed"])
    margin = float(opts["ideal_margin"])
    if prob.n == 0:
        # no data (every pattern a hole): nothing to fit, the model says so instead of failing
        log.warning("%s: no targets for %s; writing the start model", args.db, args.param)
    lsq = fit_least_squares(prob, starts=int(opts["starts"]), seed=seed, margin=margin,
                            options=opts)
    log.info("%s least squares: SSE %.6g RMSE %.4g (%d starts, %.2f s)", args.param, lsq.sse,
             lsq.rmse, lsq.starts, lsq.time_s)
    # an iteration budget keeps the baseline reproducible; a time budget is optional
    secs = opts["random_search_seconds"]
    iters = opts["random_search_iterations"]
    if secs is None and iters is None:
        iters = 1000
    rs = fit_random_search(prob, seconds=None if secs is None else float(secs),
                           iterations=None if iters is None else int(iters), seed=seed,
                           margin=margin, options=opts)
    log.info("%s random search: SSE %.6g RMSE %.4g (%d iterations, %.2f s)", args.param,
             rs.sse, rs.rmse, rs.info["iterations"], rs.time_s)
    no_data = {"no_data": f"no data: {args.db} has no targets for {args.param} (every sweep "
                          f"rejected or no pattern left): the start values"} if prob.n == 0 else {}
    save_model(args.out, model_from_fits([lsq], {**model_meta(args.db, db, "least_squares", opts),
                                                 **no_data}))
    save_model(args.seed_out, model_from_fits([rs], {**model_meta(args.db, db, "random_search",
                                                                  opts), **no_data}))
    return 0
