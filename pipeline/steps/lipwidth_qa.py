"""``python -m pipeline lipwidth-qa``: the lip-width QA figure of one sweep
(``pipeline.reporting.lipwidth_qa``)."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import add_sweep_arguments, setup_logging


def add_arguments(p):
    add_sweep_arguments(p)
    p.add_argument("--lipwidth", required=True, type=Path, help="the sweep's lipwidth.h5")
    p.add_argument("--targets", required=True, type=Path, help="the sweep's targets.h5")
    p.add_argument("--out", required=True, type=Path, help="output .png")


def run(args) -> int:
    from pipeline.reporting.lipwidth_qa import draw_sweep

    setup_logging()
    draw_sweep(args.session, args.sweep, args.lipwidth, args.targets, args.out)
    return 0
