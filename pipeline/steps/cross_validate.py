"""Step ``cross-validate``: held-out errors of the pattern, refitted dominance and baseline
models on the pattern database alone (``evaluate`` adds the fitted models' rows)."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import (add_options_argument, code_version, log, parse_options,
                                    setup_logging, step_info)


def add_arguments(p):
    p.add_argument("--db", required=True, type=Path, help="pattern_db.h5")
    p.add_argument("--out", required=True, type=Path, help="cross-validation JSON")
    p.add_argument("--threads", type=int, default=1)
    add_options_argument(p)


def settings(opts: dict) -> dict:
    """Folds, seed and least-squares starts of the cross-validation, from config ``fit``."""
    return {"folds": int(opts["eval_folds"]), "seed": int(opts["seed"]),
            "starts": int(opts["eval_starts"])}


def cross_validate(db_path, opts: dict, threads: int = 1) -> dict:
    """The cross-validation document of a database file (raises PipelineError on a bad one)."""
    import time

    from pipeline.atomic import sha256_file
    from pipeline.evaluate import evaluate
    from pipeline.patterndb import load_pattern_db

    db = load_pattern_db(db_path)
    st = settings(opts)
    t0 = time.perf_counter()
    rows = evaluate(db, None, k=st["folds"], seed=st["seed"], starts=st["starts"],
                    threads=max(int(threads), 1), fit_options=opts)
    return {"rows": rows, **st, "time_s": time.perf_counter() - t0, "db": str(db_path),
            "db_sha256": sha256_file(db_path), "code_version": code_version(),
            "provenance": step_info("cross_validate", opts, [db_path])}


def run(args) -> int:
    import sys

    from pipeline.atomic import write_json
    from pipeline.errors import PipelineError

    setup_logging()
    opts = parse_options(args, "fit")
    try:
        doc = cross_validate(args.db, opts, args.threads)
    except PipelineError as e:
        print(f"cross-validate: {e}", file=sys.stderr)
        return 2
    log.info("cross-validated %d rows in %.1f s", len(doc["rows"]), doc["time_s"])
    write_json(args.out, doc)
    return 0
