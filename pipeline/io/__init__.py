"""Readers: one module per recording format, each returning the canonical ``Sweep``.

``read_session_sweep(session, entry)`` is what the ingest step calls; the per-format
``read_*_sweep`` functions are there for tools and tests. Formats and options: docs/FORMATS.md.
"""

from __future__ import annotations

import os
import stat

from pipeline.errors import InputError

FORMATS = ("ag100", "est", "pos", "ndi_tsv", "mview", "ssff")
#: Sample rates (Hz) a session's sweeps may have: articulographs record at 100-1250 Hz, optical
#: trackers up to a few kHz; outside this a rate is a typing or unit error (1 MHz made a rest
#: trial 1 ms long, 1 Hz a pattern 10 minutes).
RATE_RANGE_HZ = (10.0, 10000.0)


def session_options(session) -> dict:
    """The session's ``format_options`` with its ``sample_rate_hz`` added when set there only."""
    opts = dict(session.doc.get("format_options") or {})
    if "sample_rate_hz" in session.doc and "sample_rate_hz" not in opts:
        opts["sample_rate_hz"] = session.doc["sample_rate_hz"]
    return opts


def read_session_sweep(session, entry: dict):
    """Read one sweep of a session (``entry``: its item of ``session.doc["sweeps"]``).

    Returns a ``Sweep`` named by the safe sweep id, for the session's speaker, with roles from
    the session's ``channels`` map. Raises InputError for files that are missing or malformed.
    """
    from pipeline.session import ag100_files, refuse_link_out, resolve_inside, safe_sweep_id

    fmt = session.format
    cmap = session.doc.get("channels") or {}
    opts = session_options(session)
    axes = session.doc.get("axes")
    kw = dict(name=safe_sweep_id(entry["id"]), speaker=session.speaker, root=session.folder)
    if fmt == "ag100":
        from pipeline.io.ag100 import read_ag100_sweep

        files = ag100_files(session, entry)
        stats = {}  # one lstat a file: the link check here, the reader's is_file checks
        for what, p in files.items():
            try:
                st = os.lstat(p)
            except (OSError, ValueError):
                st = None
            stats[p] = st
            if st is not None and stat.S_ISLNK(st.st_mode):
                refuse_link_out(session, p, what)
        sw = read_ag100_sweep(files, cmap, opts,
                              number=int(entry["number"]), stats=stats, **kw)
    else:
        path = resolve_inside(session.folder, entry["file"], "file", session.path)
        if fmt == "est":
            from pipeline.io.est import read_est_sweep

            sw = read_est_sweep(path, cmap, opts, **kw)
        elif fmt == "pos":
            from pipeline.io.pos import read_pos_sweep

            sw = read_pos_sweep(path, cmap, opts, axes=axes, **kw)
        elif fmt == "ndi_tsv":
            from pipeline.io.ndi import read_ndi_sweep

            sw = read_ndi_sweep(path, cmap, opts, axes=axes, **kw)
        elif fmt == "mview":
            from pipeline.io.mview import read_mview_sweep

            sw = read_mview_sweep(path, cmap, opts, axes=axes, **kw)
        elif fmt == "ssff":
            from pipeline.io.ssff import read_ssff_sweep

            for p in path.parent.glob(path.name + ".*"):  # one file per coil
                refuse_link_out(session, p, "SSFF track file")
            sw = read_ssff_sweep(path, cmap, opts, axes=axes, **kw)
        else:
            raise InputError(session.path, "format", f"one of {FORMATS}", repr(fmt))
    src = sw.provenance.get("sources") or [{"path": str(session.path)}]
    if sw.n_samples == 0:
        raise InputError(src[0]["path"], "samples", "at least one sample", "none")
    lo, hi = RATE_RANGE_HZ
    if not lo <= sw.fs_hz <= hi:
        given = "sample_rate_hz" in opts
        raise InputError(session.path if given else src[0]["path"],
                         "sample_rate_hz" if given else "sample rate",
                         f"an articulograph's rate between {lo:g} and {hi:g} Hz",
                         f"{sw.fs_hz:g} Hz")
    if entry.get("comment") and "comment" not in sw.attrs:
        sw.attrs["comment"] = entry["comment"]
    for key in ("kind", "pattern", "phones"):
        if entry.get(key):
            sw.attrs[key] = entry[key]
    sw.attrs["raw_id"] = entry["id"]
    sw.attrs["format"] = fmt
    return sw
