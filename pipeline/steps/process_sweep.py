"""``python -m pipeline process-sweep``: one sweep from its raw files to its target frames.

The per-sweep stages in order, in one process: ingest (canonical sweep, device frame) ->
headcorrect (head frame, with the session's reference) -> lipwidth (from the video) ->
segment (phones) -> parameters (equations 3a-e and LipW) -> targets (minimum motion) ->
the lip-width QA figure. Each stage is its own step module and writes its own file, exactly
as when it runs alone (``python -m pipeline <stage> ...``), so any stage can be re-run or
inspected by hand. A rejected sweep is passed on as a rejection from stage to stage: every
output exists, and the job succeeds (only a bug fails it).

One job per sweep instead of one per stage: Snakemake pays per job and per file when it
builds the DAG and when it schedules (docs/WORKFLOW.md).
"""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path

from pipeline.steps._common import add_sweep_arguments, parse_options

#: output argument -> what it holds
OUTPUTS = {
    "ingest": "the canonical sweep (.h5, device frame)",
    "headcorrect": "the head-corrected sweep (.h5)",
    "lipwidth": "lip width per video frame (.h5)",
    "segments": "phone segments (.h5)",
    "parameters": "motion parameters (.h5)",
    "targets": "target frames and values (.h5)",
    "lipwidth_qa": "the lip-width QA figure (.png)",
}
#: config sections the stages take (``--options`` holds one object per section)
SECTIONS = ("headmotion", "lipwidth", "segments", "targets")


def add_arguments(p):
    add_sweep_arguments(p)
    p.add_argument("--reference", required=True, type=Path, help="the session's reference.json")
    p.add_argument("--consistency", type=Path, default=None,
                   help="the session's consistency.json (cross-sweep verdicts)")
    p.add_argument("--calibration", type=Path, default=None,
                   help="the speaker's calibration.json (constants of eq. 3b-3e)")
    p.add_argument("--model", required=True, type=Path,
                   help="face_landmark.tflite (or the fetch step's 'unavailable' marker)")
    for name, help_ in OUTPUTS.items():
        p.add_argument(f"--{name.replace('_', '-')}", required=True, type=Path, help=help_)
    p.add_argument("--options", default="{}",
                   help=f"JSON object, one config section each: {', '.join(SECTIONS)}")


def chain(args, opts: dict) -> list[tuple[str, list[str]]]:
    """``[(step module, argv), ...]``: the stages of one sweep, in order."""
    s, w = str(args.session), args.sweep
    o = {k: str(getattr(args, k)) for k in OUTPUTS}
    cons = ["--consistency", str(args.consistency)] if args.consistency else []
    calib = ["--calibration", str(args.calibration)] if args.calibration else []

    def section(name):
        return json.dumps(opts.get(name, {}), sort_keys=True)

    return [
        ("ingest", ["--session", s, "--sweep", w, "--out", o["ingest"], *cons]),
        ("headcorrect", ["--sweep-file", o["ingest"], "--reference", str(args.reference),
                         "--out", o["headcorrect"], "--options", section("headmotion")]),
        ("lipwidth", ["--session", s, "--sweep", w, "--sweep-file", o["headcorrect"],
                      "--model", str(args.model), "--out", o["lipwidth"],
                      "--options", section("lipwidth"), *cons]),
        ("segment", ["--session", s, "--sweep", w, "--sweep-file", o["headcorrect"],
                     "--ingested", o["ingest"], "--out", o["segments"],
                     "--options", section("segments")]),
        ("parameters", ["--session", s, "--sweep", w, "--sweep-file", o["headcorrect"],
                        "--lipwidth", o["lipwidth"], "--out", o["parameters"], *calib]),
        ("targets", ["--parameters", o["parameters"], "--segments", o["segments"],
                     "--out", o["targets"], "--options", section("targets")]),
        ("lipwidth_qa", ["--session", s, "--sweep", w, "--lipwidth", o["lipwidth"],
                         "--targets", o["targets"], "--out", o["lipwidth_qa"]]),
    ]


def run(args) -> int:
    opts = parse_options(args)
    unknown = sorted(set(opts) - set(SECTIONS))
    if unknown:
        raise SystemExit(f"process-sweep: --options: expected the sections {list(SECTIONS)}, "
                         f"found {unknown}")
    for module, argv in chain(args, opts):
        mod = importlib.import_module(f"pipeline.steps.{module}")
        parser = argparse.ArgumentParser(prog=f"process-sweep: {module}")
        mod.add_arguments(parser)
        code = int(mod.run(parser.parse_args(argv)) or 0)
        if code:
            return code
    return 0
