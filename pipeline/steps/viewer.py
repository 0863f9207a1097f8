"""``python -m pipeline viewer``: the interactive sweep viewer of one speaker (its page, and a
data file per sweep of the session's sheet, from the per-sweep outputs and the raw video)."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import log, setup_logging


def add_arguments(p):
    p.add_argument("--session", required=True, type=Path, help="the speaker's session.yaml")
    p.add_argument("--derived", default="derived",
                   help="the derived/ folder (per-sweep outputs in <derived>/<speaker>/<stage>/)")
    p.add_argument("--out", required=True, type=Path,
                   help="folder to write (index.html, data/<sweep>.js, data/sources.json); "
                        "data files whose inputs did not change are kept")
    p.add_argument("--threads", type=int, default=1, help="sweeps gathered in parallel")


def run(args) -> int:
    setup_logging()
    from pipeline.session import load_session, sweep_sheet
    from pipeline.steps._common import code_version
    from pipeline.reporting.viewer import write_viewer

    session = load_session(args.session)
    rows = sweep_sheet(session)
    for r in rows:  # the prompted phones: the sweep's utterance in the picker
        r["phones"] = session.sweep_entry(r["sweep"]).get("phones", "")
    video = session.doc.get("video")  # a mapping, or "none" for a set-up without camera
    summary = write_viewer(args.out, session.speaker, Path(args.derived) / session.speaker, rows,
                           dict(video) if isinstance(video, dict) else {},
                           threads=max(1, args.threads),
                           code_version=code_version())
    log.info("viewer %s: %d sweeps (%d rejected, %d with video; %d data files rebuilt); page "
             "%d bytes, data %.1f MB (largest sweep %.0f kB)", summary["speaker"],
             summary["n_sweeps"], summary["n_rejected"], summary["n_video"],
             summary["n_rebuilt"], summary["page_bytes"], summary["data_bytes_total"] / 1e6,
             summary["data_bytes_max"] / 1e3)
    return 0
