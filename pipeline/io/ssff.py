"""EMU SSFF tracks, one file per coil (``<stem>.<track>``).

An ASCII header (``SSFF -- (c) SHLRC``, ``Machine``, ``Record_Freq``, ``Start_Time``,
``Column <name> <TYPE> <count>`` lines, other ``<name> <TYPE> <value>`` lines) ends with a
line of dashes; then interleaved binary records, byte order from ``Machine`` (IBM-PC and
other PCs little-endian, SPARC/SUN/SGI/Motorola big-endian). A coil file has columns
``<prefix>_posx/_posy/_posz`` (mm); other files of the stem (audio, formants) are skipped.
Rows whose x, y, z are all exactly 0 are padding (invalid). The midsagittal plane comes from
``axes`` (default ``{x: "-y", y: "+z"}``: in EMU's EMA databases y grows backwards).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from pipeline.errors import InputError, not_a_file
from pipeline.io._common import (MAX_CHANNELS, check_count, opt_float, project_3d, provenance,
                                 remaining_axis, roles_for)
from pipeline.sweep import Sweep

READER = "ssff"
MAGIC = b"SSFF -- (c) SHLRC"
DEFAULT_AXES = {"x": "-y", "y": "+z"}
MAX_HEADER_BYTES = 1 << 16
TYPES = {"FLOAT": "f4", "DOUBLE": "f8", "SHORT": "i2", "LONG": "i4", "CHAR": "i1",
         "BYTE": "u1"}
BIG_ENDIAN = ("SPARC", "SUN", "SGI", "MOTOROLA", "MAC", "HP", "IBM-RS")
_END = re.compile(rb"\n-{5,}\r?\n")


def is_ssff(path) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def read_ssff(path) -> dict:
    """``{"fs_hz", "t0_s", "columns": {name: (n, count) array}, "keys": {...}}``."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(path, "file", "a readable SSFF file", str(e)) from None
    if not data.startswith(MAGIC):
        raise InputError(path, "line 1", repr(MAGIC.decode()), repr(data[:20]))
    m = _END.search(data, 0, MAX_HEADER_BYTES)
    if not m:
        raise InputError(path, "header", f"a line of dashes ending the header within "
                         f"{MAX_HEADER_BYTES} bytes", "none")
    try:
        text = data[:m.start()].decode("ascii")
    except UnicodeDecodeError as e:
        raise InputError(path, f"header byte {e.start}", "ASCII", "a non-ASCII byte") from None
    keys, cols = {}, []
    for lineno, line in enumerate(text.splitlines()[1:], 2):
        p = line.split()
        if not p:
            continue
        if p[0] == "Column":
            if len(p) != 4 or p[2] not in TYPES:
                raise InputError(path, f"header line {lineno}", "'Column <name> <TYPE> <count>'"
                                 f" with TYPE in {sorted(TYPES)}", repr(line[:60]))
            cols.append((p[1], p[2], check_count(p[3], f"line {lineno} count", path, 1,
                                                  MAX_CHANNELS)))
        else:
            keys[p[0]] = " ".join(p[1:])
    if not cols:
        raise InputError(path, "header", "at least one Column line", "none")
    names = [c[0] for c in cols]
    twice = sorted({x for x in names if names.count(x) > 1})
    if twice:  # numpy refuses a record type with a repeated field (found by fuzzing)
        raise InputError(path, "header", "distinct Column names", f"{twice[:4]} repeated")
    machine = keys.get("Machine", "IBM-PC").upper()
    order = ">" if machine.startswith(BIG_ENDIAN) else "<"
    fs_hz = opt_float(keys, "Record_Freq", None, path, positive=True) \
        if "Record_Freq" in keys else None
    if fs_hz is None:
        raise InputError(path, "header", "a Record_Freq line", "none")
    t0 = opt_float(keys, "Start_Time", 0.0, path)
    dt = np.dtype([(name, order + TYPES[t], (cnt,)) for name, t, cnt in cols])
    body = len(data) - m.end()
    if body % dt.itemsize:
        raise InputError(path, "body size", f"a whole number of {dt.itemsize}-byte records "
                         "(the Column lines' sizes)",
                         f"{body} bytes ({body // dt.itemsize} records and "
                         f"{body % dt.itemsize} bytes over)")
    rec = np.frombuffer(data, dtype=dt, offset=m.end(), count=body // dt.itemsize)
    columns = {name: rec[name].astype(np.float64).reshape(len(rec), cnt)
               for name, _, cnt in cols}
    return {"fs_hz": fs_hz, "t0_s": t0, "columns": columns, "keys": keys}


def _coil_columns(columns: dict) -> str | None:
    """The prefix of a file's ``<prefix>_posx/_posy/_posz`` columns, or None."""
    for name in columns:
        if name.endswith("_posx"):
            pre = name[:-5]
            if f"{pre}_posy" in columns and f"{pre}_posz" in columns:
                return pre
    return None


def track_files(stem) -> list[Path]:
    """The SSFF coil files of a stem: ``<stem>.<ext>`` files that start with the SSFF magic."""
    stem = Path(stem)
    return sorted(p for p in stem.parent.glob(stem.name + ".*")
                  if p.is_file() and p.suffix.lower() != ".wav" and is_ssff(p))


def read_ssff_sweep(stem, channel_map: dict | None = None, options: dict | None = None,
                    axes: dict | None = None, name: str = "", speaker: str = "",
                    root=None) -> Sweep:
    """Read the coil tracks of ``stem`` (option ``tracks``: the extensions to use; default all
    SSFF files with position columns). Coils are named by extension (``t_tip``); the channel
    map may use the extension or the column prefix (``tt``)."""
    stem = Path(stem)
    from pipeline.config import format_defaults

    opts = {**format_defaults("ssff"), **(options or {})}  # defaults: the session schema
    wanted = opts.get("tracks")
    if wanted is not None and (not isinstance(wanted, list)
                               or not all(isinstance(t, str) and t and "/" not in t
                                          for t in wanted)):
        raise InputError(stem, "format option 'tracks'", "a list of file extensions",
                         repr(wanted)[:80])
    if wanted:
        files = [stem.with_name(f"{stem.name}.{t}") for t in wanted]
        for f in files:
            if not f.is_file():
                raise InputError(f, "file", "the SSFF track listed in format_options.tracks",
                                 not_a_file(f))
    else:
        files = track_files(stem)
    coils, skipped = [], []
    for f in files:
        tr = read_ssff(f)
        pre = _coil_columns(tr["columns"])
        if pre is None:
            if wanted:
                raise InputError(f, "columns", "<prefix>_posx, _posy and _posz",
                                 f"{sorted(tr['columns'])[:6]}")
            skipped.append(f.name)
            continue
        coils.append((f, pre, tr))
    if not coils:
        raise InputError(stem, "tracks", f"SSFF coil files {stem.name}.<track> with _posx/_posy/"
                         "_posz columns", f"none (skipped {skipped})")
    f0, _, tr0 = coils[0]
    n = len(tr0["columns"][f"{coils[0][1]}_posx"])
    for f, pre, tr in coils[1:]:
        nk = len(tr["columns"][f"{pre}_posx"])
        if nk != n or tr["fs_hz"] != tr0["fs_hz"] or tr["t0_s"] != tr0["t0_s"]:
            raise InputError(f, "records", f"{n} records at {tr0['fs_hz']} Hz from "
                             f"{tr0['t0_s']} s (as {f0.name})",
                             f"{nk} at {tr['fs_hz']} Hz from {tr['t0_s']} s")
    xyz = np.stack([np.hstack([tr["columns"][f"{pre}_pos{a}"][:, :1] for a in "xyz"])
                    for _, pre, tr in coils], axis=1)
    pos = project_3d(xyz, axes, DEFAULT_AXES, stem)
    valid = np.isfinite(xyz).all(axis=2)
    if opts["zero_is_missing"]:
        valid &= np.any(xyz != 0, axis=2)
    names = [f.suffix[1:] for f, _, _ in coils]
    prefixes = [pre for _, pre, _ in coils]
    cmap = {str(k): v for k, v in (channel_map or {}).items()}
    # the map may name a coil by its column prefix: fold those keys onto the extension
    for nm, pre in zip(names, prefixes):
        if pre in cmap and pre != nm:
            role = cmap.pop(pre)
            cmap.setdefault(nm, role)
    roles = roles_for(names, list(range(1, len(names) + 1)), cmap, stem,
                      aliases=bool(opts["name_roles"]))
    extra = {"z_mm": xyz[..., remaining_axis(axes, DEFAULT_AXES, stem)]}
    attrs = {"axes": {**DEFAULT_AXES, **(axes or {})}, "column_prefixes": prefixes,
             "skipped_files": skipped}
    return Sweep(pos_mm=pos, coil_names=names, roles=roles, fs_hz=tr0["fs_hz"],
                 t0_s=tr0["t0_s"], valid=valid, name=name, speaker=speaker, extra=extra,
                 attrs=attrs, provenance=provenance(READER, [f for f, _, _ in coils], opts,
                                                    root=root))


def write_ssff(path, columns: dict, fs_hz: float, t0_s: float = 0.0,
               machine: str = "IBM-PC", types: dict | None = None) -> Path:
    """Write an SSFF file: ``columns`` {name: (n,) or (n, count) array}, FLOAT unless
    ``types[name]`` says otherwise; byte order follows ``machine``."""
    from pipeline.atomic import write_bytes

    order = ">" if machine.upper().startswith(BIG_ENDIAN) else "<"
    types = types or {}
    arrs = {}
    for k, v in columns.items():
        a = np.asarray(v, dtype=np.float64)
        arrs[k] = a.reshape(a.shape[0], int(np.prod(a.shape[1:], dtype=int)))
    lines = [MAGIC.decode(), f"Machine {machine}", f"Record_Freq {fs_hz:g}",
             f"Start_Time {t0_s:g}"]
    for k, a in arrs.items():
        lines.append(f"Column {k} {types.get(k, 'FLOAT')} {a.shape[1]}")
    lines.append("-----------------")
    dt = np.dtype([(k, order + TYPES[types.get(k, "FLOAT")], (a.shape[1],))
                   for k, a in arrs.items()])
    n = len(next(iter(arrs.values())))
    rec = np.zeros(n, dtype=dt)
    for k, a in arrs.items():
        rec[k] = a
    write_bytes(path, ("\n".join(lines) + "\n").encode("ascii") + rec.tobytes())
    return Path(path)
