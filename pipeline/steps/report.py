"""``python -m pipeline report``: the HTML report, or (``--demo-check``) the ground-truth check."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import log, setup_logging


def add_arguments(p):
    p.add_argument("--derived", default="derived", help="the derived/ folder")
    p.add_argument("--reports", default="reports", help="the reports/ folder (QA plots, figures)")
    p.add_argument("--speakers", nargs="*", default=[], help="speaker ids to report on")
    p.add_argument("--demo-check-files", nargs="*", default=[],
                   help="demo_check.json files to show (demo mode)")
    p.add_argument("--demo-check", action="store_true",
                   help="instead of the report: compare outputs with the virtual speaker's truth")
    p.add_argument("--db", type=Path, help="--demo-check: pattern_db.h5")
    p.add_argument("--model", type=Path, help="--demo-check: models/dominance.h5")
    p.add_argument("--truth", type=Path, help="--demo-check: ground_truth.h5")
    p.add_argument("--headcorrect", nargs="*", default=[],
                   help="--demo-check: head-corrected sweeps")
    p.add_argument("--lipwidth", nargs="*", default=[], help="--demo-check: lip width outputs")
    p.add_argument("--out", required=True, type=Path, help="index.html, or demo_check.json")
    p.add_argument("--threads", type=int, default=1,
                   help="2 or more: the figures are drawn in a second process meanwhile")


def run(args) -> int:
    setup_logging()
    if args.demo_check:
        from pipeline.atomic import write_json
        from pipeline.reporting.report import demo_check

        missing = [n for n in ("db", "truth") if getattr(args, n) is None]
        if missing:
            raise SystemExit(f"--demo-check needs --{' --'.join(missing)}")
        res = demo_check(args.db, args.model, args.truth,
                         [h for h in args.headcorrect if h], [w for w in args.lipwidth if w])
        from pipeline.steps._common import step_info

        res["provenance"] = step_info("demo_check", {}, [args.db, args.model, args.truth])
        write_json(args.out, res)
        log.info("demo check: pass=%s (db %s; head %s; lip width %s)", res["pass"],
                 {k: v.get("pass") for k, v in res["db"].items()}, res["head"].get("pass"),
                 res["lipwidth"].get("pass"))
        return 0
    from pipeline.reporting.report import build_report

    build_report(args.derived, args.reports, [s for s in args.speakers if s],
                 [f for f in args.demo_check_files if f], out=args.out,
                 threads=max(int(args.threads), 1))
    log.info("report written: %s", args.out)
    return 0
