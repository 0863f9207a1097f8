"""``python -m pipeline ingest``: one raw sweep -> the canonical sweep HDF5 (device frame)."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import add_sweep_arguments, rejecting, setup_logging, step_info


def add_arguments(p):
    add_sweep_arguments(p)
    p.add_argument("--out", required=True, type=Path, help="the sweep's ingest .h5")
    p.add_argument("--consistency", type=Path, default=None,
                   help="the session's consistency.json (cross-sweep verdicts)")


def raw_files(session, entry) -> list:
    """The session file and the sweep's raw files that exist (the provenance inputs)."""
    from pipeline.errors import PipelineError
    from pipeline.session import sweep_inputs

    try:
        return [session.path] + sweep_inputs(session, entry, existing_only=True)
    except PipelineError:
        return [session.path]  # a path that leaves the folder: the reader rejects it


def provenance(session, entry) -> dict:
    # channel keys may be YAML ints or strings: str keys keep the hash's JSON sortable
    channels = {str(k): v for k, v in (session.doc.get("channels") or {}).items()}
    return step_info("ingest", {"format": session.format,
                                "format_options": session.doc.get("format_options", {}),
                                "channels": channels,
                                "axes": session.doc.get("axes", {})},
                     raw_files(session, entry))


def read_entry(session, entry):
    """The canonical sweep of one sheet entry; PipelineError on bad or duplicated input."""
    from pipeline.errors import InputError
    from pipeline.io import read_session_sweep
    from pipeline.session import duplicate_of

    other = duplicate_of(session, entry)
    if other is not None:  # the same recording twice would count twice in the corpus
        raise InputError(session.path, f"sweep {entry['id']!r}", "a recording of its own",
                         f"the same raw files as sweep {other!r} (a duplicated entry)")
    return read_session_sweep(session, entry)


def run(args) -> int:
    from pipeline.session import load_session

    setup_logging()
    session = load_session(args.session)
    entry = session.sweep_entry(args.sweep)
    info = provenance(session, entry)

    def work():
        from pipeline.errors import DataError
        from pipeline.steps.consistency import verdict
        from pipeline.sweep import write_sweep

        sw = read_entry(session, entry)
        v = verdict(args.consistency, args.sweep)
        if v["status"] == "rejected":  # disagrees with the rest of its session
            raise DataError(f"sweep {args.sweep!r}: cross-sweep consistency: "
                            + "; ".join(v["reasons"]))
        if v["warnings"]:
            sw.attrs["warnings"] = list(sw.attrs.get("warnings") or []) + [
                f"cross-sweep consistency: {w}" for w in v["warnings"]]
        write_sweep(args.out, sw, stage="ingest", info=info)

    return rejecting("ingest", args.out, name=args.sweep, speaker=session.speaker,
                     info=info)(work)
