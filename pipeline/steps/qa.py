"""``python -m pipeline qa``: the QA figure of one pattern (its sweeps; the first valid drawn)."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import log, setup_logging


def add_arguments(p):
    p.add_argument("--pattern", required=True, help="pattern id, e.g. p-a")
    for name in ("headcorrect", "parameters", "segments", "targets", "lipwidth"):
        p.add_argument(f"--{name}", nargs="*", default=[], type=str,
                       help=f"the pattern's {name} outputs, one per sweep, same order")
    p.add_argument("--normalisation", default="", help="the speaker's normalisation.json")
    p.add_argument("--video", nargs="*", default=[],
                   help="the sweeps' video files ('' where a sweep has none)")
    p.add_argument("--coil-limits", nargs=4, type=float, default=None,
                   metavar=("X0", "X1", "Y0", "Y1"), help="coil plot limits in mm")
    p.add_argument("--out", required=True, type=Path, help="PNG to write")
    p.add_argument("--thumbnail", type=Path, default=None,
                   help="also a JPEG thumbnail (the report's gallery) here")


def _nth(lst, i):
    return lst[i] if i < len(lst) and lst[i] not in ("", "''") else ""


def run(args) -> int:
    setup_logging()
    from pipeline.reporting.qa import load_normalisation_doc, load_sweep_qa, render_pattern_qa

    n = max(len(args.headcorrect), len(args.parameters), len(args.segments), len(args.targets))
    sweeps = []
    for i in range(n):
        paths = {k: _nth(getattr(args, k), i) for k in
                 ("headcorrect", "parameters", "segments", "targets", "lipwidth")}
        name = next((Path(p).stem for p in paths.values() if p), f"sweep{i}")
        sweeps.append(load_sweep_qa(name, video=_nth(args.video, i), **paths))
    norm = load_normalisation_doc(args.normalisation)
    limits = None
    if args.coil_limits:
        x0, x1, y0, y1 = args.coil_limits
        limits = ((x0, x1), (y0, y1))
    summary = render_pattern_qa(args.pattern, sweeps, norm, args.out, limits=limits,
                                thumbnail=args.thumbnail)
    log.info("QA %s: sweep %s usable=%s %s", args.pattern, summary["sweep"], summary["usable"],
             "; ".join(summary["notes"]))
    return 0
