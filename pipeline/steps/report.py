"""``python -m pipeline report``: the HTML report (``pipeline.reporting.report``)."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import log, setup_logging


def add_arguments(p):
    p.add_argument("--derived", default="derived", help="the derived/ folder")
    p.add_argument("--reports", default="reports", help="the reports/ folder (QA plots, figures)")
    p.add_argument("--speakers", nargs="*", default=[], help="speaker ids to report on")
    p.add_argument("--demo-check-files", nargs="*", default=[],
                   help="demo_check.json files to show (demo mode)")
    p.add_argument("--out", required=True, type=Path, help="index.html")
    p.add_argument("--threads", type=int, default=1,
                   help="2 or more: the figures are drawn in a second process meanwhile")


def run(args) -> int:
    from pipeline.reporting.report import build_report

    setup_logging()
    build_report(args.derived, args.reports, [s for s in args.speakers if s],
                 [f for f in args.demo_check_files if f], out=args.out,
                 threads=max(int(args.threads), 1))
    log.info("report written: %s", args.out)
    return 0
