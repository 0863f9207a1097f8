"""``python -m pipeline headcorrect``: the session's reference frame, or one corrected sweep.

Two modes (rules/sweeps.smk):
- ``--reference-only --session S --sweeps ID ... --out reference.json``: mean reference angle
  and distance over the given rest or bite-plate sweeps, read from their raw files (or
  ``--inputs A.h5 ...``: from ingested sweeps). Sweeps that cannot be read are skipped; none
  left gives method ``per_sweep_mean``. The session's ``reference`` section picks the method
  (``two_point``, ``rigid_3d``, ``none``); when the sweeps given are pattern or other sweeps
  (the session has no rest or bite-plate trial) the 2D angle is their median
  (``session_median``);
- ``--sweep-file IN.h5 --reference reference.json --out OUT.h5 [--qc OUT.qc.json]``: the QC
  is in the output's ``/qc`` group; ``--qc`` also writes its scalars as JSON, for a look by
  hand (the workflow does not: one output file fewer per sweep keeps the DAG cheap).
"""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.steps._common import (add_options_argument, log, parse_options, rejecting,
                                    setup_logging, step_info, upstream_rejected)

STAGE = "headcorrect"


def add_arguments(p):
    p.add_argument("--reference-only", action="store_true",
                   help="compute reference.json from --inputs instead of correcting a sweep")
    p.add_argument("--inputs", nargs="*", default=[], type=Path,
                   help="ingested reference sweeps (rest or bite-plate trials); may be empty")
    p.add_argument("--session", type=Path, help="with --sweeps: the session.yaml")
    p.add_argument("--sweeps", nargs="*", default=[],
                   help="reference sweep ids, read from the session's raw files")
    p.add_argument("--sweep-file", type=Path, help="the ingested sweep to correct")
    p.add_argument("--reference", type=Path, help="the session's reference.json")
    p.add_argument("--out", required=True, type=Path, help="output .h5 (or reference.json)")
    p.add_argument("--qc", type=Path, help="also write the QC scalars to this JSON file")
    add_options_argument(p)


def run_reference(args, opts) -> int:
    from pipeline.atomic import write_json
    from pipeline.headmotion import reference_from_sweeps
    from pipeline.sweep import read_sweep

    from pipeline.errors import PipelineError

    sweeps, skipped, inputs = [], [], list(args.inputs)
    for path in args.inputs:
        sw, status = read_sweep(path)
        if sw is None:
            skipped.append({"path": str(path), "reason": status["reason"]})
            continue
        sweeps.append(sw)
    if args.sweeps:
        from pipeline.session import load_session
        from pipeline.steps.ingest import raw_files, read_entry

        if args.session is None:
            raise SystemExit("headcorrect: --sweeps needs --session")
        session = load_session(args.session)
        for sid in args.sweeps:
            try:
                entry = session.sweep_entry(sid)
                inputs += raw_files(session, entry)
                sweeps.append(read_entry(session, entry))
            except PipelineError as e:
                # the sweep's own ingest job records the same rejection for the report
                skipped.append({"sweep": sid, "reason": f"ingest: {e}"})
    sref = session.doc.get("reference", {}) if args.session is not None and args.sweeps else {}
    if args.session is not None and not args.sweeps:
        from pipeline.session import load_session

        sref = load_session(args.session).doc.get("reference", {})
    # the workflow passes every sweep when the session has no rest or bite-plate trial
    kinds = {sw.attrs.get("kind") for sw in sweeps}
    all_sweeps = bool(sweeps) and kinds <= {"pattern", "other"}
    try:
        ref = reference_from_sweeps(sweeps, opts, sref, all_sweeps=all_sweeps)
    except PipelineError as e:
        # no usable reference shape: every sweep's correction records why
        method = sref.get("method") or "two_point"
        ref = {"method": "per_sweep_mean" if method == "two_point" else method, "angle_deg": None,
               "template_mm": None, "note": str(e), "sweeps": [], "n_samples": 0}
    ref["skipped"] = skipped
    ref["info"] = step_info("reference", opts, list(dict.fromkeys(map(str, inputs))))
    log.info("reference: method %s, angle %s deg from %d sweeps", ref["method"],
             ref["angle_deg"], len(sweeps))
    write_json(args.out, ref)
    return 0


def run(args) -> int:
    setup_logging()
    opts = parse_options(args)
    if args.reference_only:
        return run_reference(args, opts)
    if args.sweep_file is None or args.reference is None:
        raise SystemExit("headcorrect: --sweep-file and --reference are required "
                         "unless --reference-only")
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
