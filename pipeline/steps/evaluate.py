"""Step ``evaluate``: cross-validated errors of both models, a table, a JSON and a plot."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import (add_options_argument, code_version, log, parse_options,
                                    setup_logging, step_info)

COLUMNS = ("param", "scheme", "model", "rmse", "rmse_C", "rmse_V", "n", "folds", "in_sample")


def add_arguments(p):
    p.add_argument("--db", required=True, type=Path, help="pattern_db.h5")
    p.add_argument("--model", required=True, type=Path, help="dominance.h5 (least squares)")
    p.add_argument("--seed-model", required=True, type=Path, help="dominance_seed.h5")
    p.add_argument("--out", required=True, type=Path, help="evaluation table (CSV)")
    p.add_argument("--json", required=True, type=Path)
    p.add_argument("--plot", required=True, type=Path, help="PNG")
    p.add_argument("--threads", type=int, default=1)
    add_options_argument(p)


def run(args) -> int:
    import sys
    import time

    from pipeline.atomic import sha256_file, write_json, write_text
    from pipeline.errors import PipelineError
    from pipeline.evaluate import evaluate, fitted_rows, plot
    from pipeline.fit import load_model
    from pipeline.patterndb import load_pattern_db

    setup_logging()
    opts = parse_options(args)
    try:
        db = load_pattern_db(args.db)
        model = load_model(args.model)
        seed_model = load_model(args.seed_model)
    except PipelineError as e:
        print(f"evaluate: {e}", file=sys.stderr)
        return 2
    k = int(opts.get("eval_folds", 5))
    seed = int(opts.get("seed", 7))
    starts = int(opts.get("eval_starts", opts.get("starts", 8)))
    t0 = time.perf_counter()
    rows = evaluate(db, seed_model, k=k, seed=seed, starts=starts,
                    threads=max(int(args.threads), 1), fit_options=opts)
    rows += fitted_rows(db, model, "dominance") + fitted_rows(db, seed_model, "seed")
    elapsed = time.perf_counter() - t0
    log.info("evaluated %d rows in %.1f s", len(rows), elapsed)

    def fmt(v):
        return f"{v:.6g}" if isinstance(v, float) else str(v)

    write_text(args.out, ",".join(COLUMNS) + "\n" + "".join(
        ",".join(fmt(r[c]) for c in COLUMNS) + "\n" for r in rows))
    write_json(args.json, {
        "rows": rows, "folds": k, "seed": seed, "starts": starts, "time_s": elapsed,
        "db": str(args.db), "db_sha256": sha256_file(args.db),
        "model": str(args.model), "seed_model": str(args.seed_model),
        "code_version": code_version(),
        "provenance": step_info("evaluate", opts, [args.db, args.model, args.seed_model]),
        "notes": "pattern: eq. 1 without the held-out patterns; dominance: refitted per fold; "
                 "seed: the random-search model as fitted on all patterns (in-sample); "
                 "baseline: each viseme's mean training target; fitted: in-sample RMSE of "
                 "the model files"})
    plot(rows, args.plot)
    return 0
