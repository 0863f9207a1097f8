"""``calibrate``: a speaker's calibration of equations 3b-3e (``calibration.json``).

``--session S --reference reference.json --out calibration.json``: when the session leaves a
constant to be estimated (``calibration: estimate``, the default, or a mapping without it),
every pattern sweep is read, head-corrected and segmented as the per-sweep steps do, and its
tokens feed :func:`pipeline.calibration.speaker_calibration`. Sweeps that fail any of these
are skipped here (their own jobs record the rejection). A session that gives every number
needs no pass over the sweeps.
"""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.steps._common import (add_options_argument, log, parse_options, setup_logging,
                                    step_info)


def add_arguments(p):
    p.add_argument("--session", required=True, type=Path, help="the session.yaml")
    p.add_argument("--reference", required=True, type=Path, help="the session's reference.json")
    p.add_argument("--segments-options", default="{}",
                   help="the segments section of the config (JSON)")
    p.add_argument("--out", required=True, type=Path, help="calibration.json")
    add_options_argument(p)


def session_tokens(session, reference: dict, hm_opts: dict, seg_opts: dict):
    """``(tokens, used inputs, skipped)`` over the session's pattern sweeps."""
    from pipeline.calibration import tokens_of_sweep
    from pipeline.errors import PipelineError
    from pipeline.headmotion import correct_sweep
    from pipeline.session import resolve_inside, safe_sweep_id
    from pipeline.steps.ingest import raw_files, read_entry
    from pipeline.steps.segment import segment_sweep

    tokens, inputs, skipped = [], [], []
    for entry in session.doc["sweeps"]:
        if entry.get("kind", "pattern") != "pattern":
            continue
        sid = safe_sweep_id(entry["id"])
        try:
            inputs += [str(p) for p in raw_files(session, entry)]
            raw = read_entry(session, entry)
            sweep, _ = correct_sweep(raw, reference, hm_opts)
            labels = (str(resolve_inside(session.folder, entry["labels"], "labels",
                                         session.path)) if entry.get("labels") else None)
            if labels:
                inputs.append(labels)
            table, _ = segment_sweep(sweep, entry, labels, raw.annotations, seg_opts)
            tokens += tokens_of_sweep(sweep, table)
        except PipelineError as e:
            skipped.append({"sweep": sid, "reason": str(e)})
    return tokens, inputs, skipped


def run(args) -> int:
    setup_logging()
    from pipeline.atomic import write_json
    from pipeline.calibration import speaker_calibration
    from pipeline.parameters import SEED_CALIBRATION
    from pipeline.session import load_session

    hm_opts = parse_options(args)
    seg_opts = json.loads(args.segments_options or "{}")
    session = load_session(args.session)
    given = session.doc.get("calibration", "estimate")
    reference = json.loads(Path(args.reference).read_text(encoding="utf-8"))
    inputs = [str(args.session), str(args.reference)]
    tokens, skipped = [], []
    complete = isinstance(given, dict) and all(k in given for k in SEED_CALIBRATION)
    if given != "seed" and not complete:
        tokens, more, skipped = session_tokens(session, reference, hm_opts, seg_opts)
        inputs += more
    doc = speaker_calibration(tokens, given)
    doc["speaker"] = session.speaker
    doc["skipped"] = skipped
    doc["provenance"] = step_info("calibrate", {"headmotion": hm_opts, "segments": seg_opts},
                                  list(dict.fromkeys(inputs)))
    for f in doc["flags"]:
        log.warning("%s: %s", session.speaker, f)
    log.info("%s: calibration %s (sources %s) from %d tokens", session.speaker, doc["values"],
             doc["source"], doc["n_tokens"])
    write_json(args.out, doc)
    return 0
