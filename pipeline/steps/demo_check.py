"""``python -m pipeline demo-check``: the outputs of one virtual speaker against its ground
truth (``pipeline.reporting.demo_check``), written as ``demo_check.json`` for the report."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import log, setup_logging, step_info


def add_arguments(p):
    p.add_argument("--db", required=True, type=Path, help="pattern_db.h5")
    p.add_argument("--model", type=Path, help="models/dominance.h5")
    p.add_argument("--truth", required=True, type=Path, help="the demo's ground_truth.h5")
    p.add_argument("--headcorrect", nargs="*", default=[], help="head-corrected sweeps")
    p.add_argument("--lipwidth", nargs="*", default=[], help="lip width outputs")
    p.add_argument("--out", required=True, type=Path, help="demo_check.json")


def run(args) -> int:
    from pipeline.atomic import write_json
    from pipeline.reporting.demo_check import demo_check

    setup_logging()
    res = demo_check(args.db, args.model, args.truth,
                     [h for h in args.headcorrect if h], [w for w in args.lipwidth if w])
    res["provenance"] = step_info("demo_check", {}, [args.db, args.model, args.truth])
    write_json(args.out, res)
    log.info("demo check: pass=%s (db %s; head %s; lip width %s)", res["pass"],
             {k: v.get("pass") for k, v in res["db"].items()}, res["head"].get("pass"),
             res["lipwidth"].get("pass"))
    return 0
