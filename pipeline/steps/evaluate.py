"""Step ``evaluate``: cross-validated errors of both models, a table, a JSON and a plot.

With ``--cv`` (the workflow) the held-out refits come from the ``cross-validate`` step, which
runs while the models are fitted; without it they are made here.
"""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.steps._common import (add_options_argument, code_version, log, parse_options,
                                    setup_logging, step_info)

COLUMNS = ("param", "scheme", "model", "rmse", "rmse_C", "rmse_V", "n", "folds", "in_sample")


def add_arguments(p):
    p.add_argument("--db", required=True, type=Path, help="pattern_db.h5")
    p.add_argument("--cv", type=Path, help="the cross-validate step's JSON (else computed here)")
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
    from pipeline.errors import InputError, PipelineError
    from pipeline.evaluate import fitted_rows, in_table_order, plot, seed_rows
    from pipeline.fit import load_model
    from pipeline.patterndb import load_pattern_db
    from pipeline.steps.cross_validate import cross_validate, settings

    setup_logging()
    opts = parse_options(args, "fit")
    t0 = time.perf_counter()
    try:
        db = load_pattern_db(args.db)
        model = load_model(args.model)
        seed_model = load_model(args.seed_model)
        if args.cv is not None:
            cv = json.loads(Path(args.cv).read_text(encoding="utf-8"))
            if cv.get("db_sha256") != sha256_file(args.db):
                raise InputError(args.cv, "db_sha256", f"the hash of {args.db}",
                                 "another database's (a stale cross-validation)")
        else:
            cv = cross_validate(args.db, opts, args.threads)
    except PipelineError as e:
        print(f"evaluate: {e}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as e:
        print(f"evaluate: {args.cv}: unreadable cross-validation: {e}", file=sys.stderr)
        return 2
    st = settings(opts)
    if any(cv.get(k) != v for k, v in st.items()):
        print(f"evaluate: {args.cv}: made with {({k: cv.get(k) for k in st})}, the config "
              f"asks for {st}", file=sys.stderr)
        return 2
    rows = in_table_order(cv["rows"] + seed_rows(db, seed_model, k=st["folds"], seed=st["seed"]))
    rows += fitted_rows(db, model, "dominance") + fitted_rows(db, seed_model, "seed")
    elapsed = float(cv.get("time_s", 0.0)) + time.perf_counter() - t0
    log.info("evaluated %d rows in %.1f s", len(rows), elapsed)
    no_data = "" if rows else (
        f"no data: {args.db} holds no pattern with targets (every sweep rejected or no "
        f"pattern left; the report lists the rejections), nothing to evaluate")
    if no_data:
        log.warning("%s", no_data)

    def fmt(v):
        return f"{v:.6g}" if isinstance(v, float) else str(v)

    write_text(args.out, ",".join(COLUMNS) + "\n" + "".join(
        ",".join(fmt(r[c]) for c in COLUMNS) + "\n" for r in rows))
    inputs = [args.db, args.model, args.seed_model] + ([args.cv] if args.cv else [])
    write_json(args.json, {
        "rows": rows, "folds": st["folds"], "seed": st["seed"], "starts": st["starts"],
        "time_s": elapsed, **({"no_data": no_data} if no_data else {}),
        "db": str(args.db), "db_sha256": sha256_file(args.db),
        "model": str(args.model), "seed_model": str(args.seed_model),
        "code_version": code_version(),
        "provenance": step_info("evaluate", opts, inputs),
        "notes": "pattern: eq. 1 without the held-out patterns; dominance: refitted per fold; "
                 "seed: the random-search model as fitted on all patterns (in-sample); "
                 "baseline: each viseme's mean training target; fitted: in-sample RMSE of "
                 "the model files"})
    plot(rows, args.plot, no_data)
    return 0
