"""``python -m pipeline ingest``: one raw sweep -> the canonical sweep HDF5 (device frame)."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import add_sweep_arguments, rejecting, setup_logging, step_info


def add_arguments(p):
    add_sweep_arguments(p)
    p.add_argument("--out", required=True, type=Path, help="the sweep's ingest .h5")


def run(args) -> int:
    from pipeline.errors import PipelineError
    from pipeline.session import load_session, sweep_inputs

    setup_logging()
    session = load_session(args.session)
    entry = session.sweep_entry(args.sweep)
    try:
        inputs = [args.session] + sweep_inputs(session, entry, existing_only=True)
    except PipelineError:
        inputs = [args.session]  # a path that leaves the folder: the reader rejects it below
    # channel keys may be YAML ints or strings: str keys keep the hash's JSON sortable
    channels = {str(k): v for k, v in (session.doc.get("channels") or {}).items()}
    info = step_info("ingest", {"format": session.format,
                                "format_options": session.doc.get("format_options", {}),
                                "channels": channels,
                                "axes": session.doc.get("axes", {})}, inputs)

    def work():
        from pipeline.io import read_session_sweep
        from pipeline.sweep import write_sweep

        from pipeline.errors import InputError
        from pipeline.session import duplicate_of

        other = duplicate_of(session, entry)
        if other is not None:  # the same recording twice would count twice in the corpus
            raise InputError(session.path, f"sweep {entry['id']!r}", "a recording of its own",
                             f"the same raw files as sweep {other!r} (a duplicated entry)")
        sweep = read_session_sweep(session, entry)
        write_sweep(args.out, sweep, stage="ingest", info=info)

    return rejecting("ingest", args.out, name=args.sweep, speaker=session.speaker,
                     info=info)(work)
