"""``python -m pipeline reference-frame``: the session's head reference frame.

``--session S --sweeps ID ... --out reference.json``: mean reference angle and nose-incisor
distance over the given rest or bite-plate sweeps, read from their raw files (or ``--inputs
A.h5 ...``: from ingested sweeps). Sweeps that cannot be read are skipped; none left gives
method ``per_sweep_mean`` (docs/HEADMOTION.md). The session's ``reference`` section picks the
method (``two_point``, ``rigid_3d``, ``none``); when the sweeps given are pattern or other
sweeps (the session has no rest or bite-plate trial) the 2D angle is their median
(``session_median``). The file is the input of every sweep's
head correction (``headcorrect --reference``).
"""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import (add_options_argument, log, parse_options, setup_logging,
                                    step_info)


def add_arguments(p):
    p.add_argument("--inputs", nargs="*", default=[], type=Path,
                   help="ingested reference sweeps (rest or bite-plate trials); may be empty")
    p.add_argument("--session", type=Path, help="with --sweeps: the session.yaml")
    p.add_argument("--sweeps", nargs="*", default=[],
                   help="reference sweep ids, read from the session's raw files")
    p.add_argument("--consistency", type=Path, default=None,
                   help="with --sweeps: the session's consistency.json (rejected sweeps are "
                        "left out of the reference)")
    p.add_argument("--out", required=True, type=Path, help="reference.json")
    add_options_argument(p)


def run(args) -> int:
    setup_logging()
    opts = parse_options(args, "headmotion")
    from pipeline.atomic import write_json
    from pipeline.headmotion import reference_from_sweeps
    from pipeline.errors import PipelineError
    from pipeline.sweep import read_sweep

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
            raise SystemExit("reference-frame: --sweeps needs --session")
        from pipeline.steps.consistency import verdict

        session = load_session(args.session)
        for sid in args.sweeps:
            v = verdict(args.consistency, sid)
            if v["status"] == "rejected":
                skipped.append({"sweep": sid, "reason": "ingest: cross-sweep consistency: "
                                + "; ".join(v["reasons"])})
                continue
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
