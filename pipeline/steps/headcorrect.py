"""``python -m pipeline headcorrect``: one sweep with the head motion removed.

``--sweep-file IN.h5 --reference reference.json --out OUT.h5 [--qc OUT.qc.json]``: the
reference is the session's (step ``reference-frame``); the QC is in the output's ``/qc``
group; ``--qc`` also writes its scalars as JSON, for a look by hand (the workflow does not:
one output file fewer per sweep keeps the DAG cheap).
"""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.steps._common import (add_options_argument, log, parse_options, rejecting,
                                    setup_logging, step_info, upstream_rejected)

STAGE = "headcorrect"


def add_arguments(p):
    p.add_argument("--sweep-file", required=True, type=Path, help="the ingested sweep to correct")
    p.add_argument("--reference", required=True, type=Path, help="the session's reference.json")
    p.add_argument("--out", required=True, type=Path, help="output .h5")
    p.add_argument("--qc", type=Path, help="also write the QC scalars to this JSON file")
    add_options_argument(p)


def run(args) -> int:
    setup_logging()
    opts = parse_options(args, "headmotion")
    from pipeline.atomic import write_json as _write_json
    from pipeline.errors import PipelineError
    from pipeline.headmotion import correct_sweep, qc_scalars

    def write_json(path, doc):
        if path is not None:
            _write_json(path, doc)
    from pipeline.sweep import read_sweep, write_sweep

    info = step_info(STAGE, opts, [args.sweep_file, args.reference])
    sweep, status = read_sweep(args.sweep_file)
    if sweep is None:
        write_json(args.qc, {"status": status["status"], "reason": status["reason"],
                             "provenance": info})
        return upstream_rejected(status, STAGE, args.out, info)
    reference = json.loads(Path(args.reference).read_text(encoding="utf-8"))

    def work():
        try:
            corrected, qc = correct_sweep(sweep, reference, opts)
        except PipelineError as e:
            write_json(args.qc, {"status": "rejected", "name": sweep.name,
                                 "reason": f"{STAGE}: {e}", "provenance": info})
            raise
        write_sweep(args.out, corrected, STAGE, info=info, qc=qc)
        write_json(args.qc, {"status": "ok", "name": sweep.name, "speaker": sweep.speaker,
                             **qc_scalars(qc), "provenance": info})
        log.info("%s: method %s, %s samples masked by rigidity, %s gaps filled, %s left",
                 sweep.name, qc["reference_method"], qc.get("n_masked_rigidity", 0),
                 qc.get("gaps_filled", 0), qc.get("gaps_left", 0))

    return rejecting(STAGE, args.out, name=sweep.name, speaker=sweep.speaker, info=info)(work)
