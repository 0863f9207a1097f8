"""``python -m pipeline simulate``: write one virtual speaker's demo corpus (rules/simulate.smk)."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import add_options_argument, log, parse_options, setup_logging


def add_arguments(p):
    p.add_argument("--speaker", required=True, help="demo speaker name (demo, or demo_1 ...)")
    p.add_argument("--out", required=True, type=Path, help="the speaker's raw folder")
    p.add_argument("--threads", type=int, default=1, help="processes for the sweeps")
    add_options_argument(p)


def run(args) -> int:
    import time

    from pipeline.demo.simulate import simulate_speaker

    setup_logging()
    demo = parse_options(args, "demo")
    t = time.perf_counter()
    summary = simulate_speaker(args.out, args.speaker, demo, threads=max(1, args.threads))
    log.info("simulated %s: %d sweeps, %d samples, video %s, in %.1f s", summary["speaker"],
             summary["n_sweeps"], summary["n_samples"], summary["video"],
             time.perf_counter() - t)
    return 0
