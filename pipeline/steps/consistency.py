"""``python -m pipeline consistency``: the cross-sweep consistency verdicts of one session.

Reads every sweep's raw files (``pipeline.consistency.session_features``), compares each
sweep with the session's medians and writes ``consistency.json``: per sweep ``status``
(``ok``, ``flagged``, ``rejected``), ``reasons``, ``warnings`` and a ``video`` reason. The
ingest step rejects the rejected sweeps and records the warnings, the lip-width step
measures no LipW from a video whose verdict has a reason, and the reference frame leaves
rejected sweeps out (docs/CONSISTENCY.md). Bad sweeps never fail the step.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import add_options_argument, log, parse_options, setup_logging, \
    step_info

STAGE = "consistency"


def add_arguments(p):
    p.add_argument("--session", required=True, type=Path, help="the session.yaml")
    p.add_argument("--out", required=True, type=Path, help="consistency.json")
    add_options_argument(p)


def verdict(path, sweep: str) -> dict:
    """A sweep's verdict from a ``consistency.json`` (``None`` path or no entry: ok)."""
    import json

    if path is None:
        return {"status": "ok", "reasons": [], "warnings": [], "video": None}
    doc = json.loads(Path(path).read_text(encoding="utf-8"))
    return doc["sweeps"].get(sweep) or {"status": "ok", "reasons": [], "warnings": [],
                                        "video": None}


def run(args) -> int:
    from pipeline.atomic import write_json
    from pipeline.consistency import check_session, session_features
    from pipeline.session import load_session
    from pipeline.steps.ingest import raw_files

    setup_logging()
    opts = parse_options(args, "consistency")
    session = load_session(args.session)
    features, kinds, skipped = session_features(session)
    res = check_session(features, kinds, opts)
    inputs = []
    for entry in session.doc["sweeps"]:
        inputs += raw_files(session, entry)
    for sid, v in res["sweeps"].items():
        if v["status"] != "ok" or v["video"]:
            log.warning("sweep %s: %s: %s", sid, v["status"],
                        "; ".join(v["reasons"] + v["warnings"] + [v["video"] or ""]).strip("; "))
    write_json(args.out, {**res, "speaker": session.speaker, "skipped": skipped,
                          "features": features,
                          "info": step_info(STAGE, opts, list(dict.fromkeys(map(str, inputs))))})
    log.info("consistency: %d sweeps compared, %d rejected, %d flagged, %d skipped",
             len(features), sum(v["status"] == "rejected" for v in res["sweeps"].values()),
             sum(v["status"] == "flagged" for v in res["sweeps"].values()), len(skipped))
    return 0
