"""``python -m pipeline batch-manifest``: the record that a batch of sweeps is complete.

In batches (config ``sweeps_per_job`` > 1, rules/batches.smk) a batch job runs each of its
sweeps' ``process-sweep`` command and then this step, which checks that every sweep's files
are there and writes the manifest: the one file the batch declares to Snakemake and the one
the aggregates wait for. It lists the batch's sweeps and, per sweep, its file of each stage,
with the provenance of every output (``info``: the files' SHA-256 as its inputs).
"""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.steps._common import log, setup_logging


def add_arguments(p):
    p.add_argument("--speaker", required=True)
    p.add_argument("--sweeps", required=True, nargs="+", help="the batch's sweep ids")
    p.add_argument("--layout", required=True,
                   help="JSON: stage -> path of a sweep's file with '{sweep}' for its id")
    p.add_argument("--plots", type=Path, default=None,
                   help="folder to hold a hard link to each sweep's lip-width QA plot (the "
                        "batch's entry in Snakemake's report)")
    p.add_argument("--out", required=True, type=Path, help="the manifest (JSON)")


def manifest(speaker: str, sweeps: list[str], layout: dict[str, str]) -> dict:
    """The manifest of a batch whose sweeps' files all exist (InputError names the first
    that does not: its sweep's command did not write it)."""
    from pipeline.errors import InputError

    files = {}
    for sw in sweeps:
        files[sw] = {stage: pattern.replace("{sweep}", sw) for stage, pattern in layout.items()}
        for stage, f in files[sw].items():
            if not Path(f).is_file():
                raise InputError(f, f"sweep {sw}, stage {stage}",
                                 "the file its process-sweep command writes", "none")
    from pipeline.steps._common import step_info

    return {"speaker": speaker, "sweeps": list(sweeps), "files": files,
            "info": step_info("batch-manifest", inputs=[f for sw in sweeps
                                                        for f in files[sw].values()])}


def link_plots(folder: Path, plots: list[str]) -> None:
    """A hard link to each plot in ``folder``, under its own name (a copy where the file
    system has no hard links)."""
    import os
    import shutil

    folder.mkdir(parents=True, exist_ok=True)
    for f in plots:
        dst = folder / Path(f).name
        dst.unlink(missing_ok=True)
        try:
            os.link(f, dst)
        except OSError:
            shutil.copy2(f, dst)


def run(args) -> int:
    import sys

    from pipeline.atomic import write_json
    from pipeline.errors import PipelineError

    setup_logging()
    try:
        doc = manifest(args.speaker, args.sweeps, json.loads(args.layout))
    except PipelineError as e:
        print(f"batch-manifest: {e}", file=sys.stderr)
        return 2
    if args.plots is not None:
        link_plots(args.plots, [doc["files"][sw]["lipwidth_qa"] for sw in args.sweeps])
    write_json(args.out, doc)
    log.info("batch of %d sweeps of %s complete: %s", len(args.sweeps), args.speaker, args.out)
    return 0
