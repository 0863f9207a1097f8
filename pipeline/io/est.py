"""Edinburgh Speech Tools track files (MOCHA-TIMIT EMA), with header or header-less.

A track file is an ASCII header (``EST_File Track`` ... ``EST_Header_End``) and a body of
frames: time (s), a break flag when ``BreaksPresent`` is true (1 = frame present, 0 = break),
then ``NumChannels`` values; ascii (one frame a line) or binary float32 (``ByteOrder`` 01
little, 10 big). Channels named ``<coil>_x`` / ``<coil>_y`` pair into coils. Values are in
``unit_mm`` (default 0.01 mm, MOCHA's unit); MOCHA's x grows backwards, so ``x_sign`` defaults
to -1 (x anterior). A body without header is read as MOCHA's layout (docs/FORMATS.md).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pipeline.errors import InputError
from pipeline.io._common import (MAX_CHANNELS, agree_rate, check_count, opt_choice, opt_float, provenance,
                                 rate_from_times, require_file, roles_for)
from pipeline.sweep import Sweep

READER = "est"
#: MOCHA's channel order in the header-less sample; ``****`` columns are unused.
MOCHA_CHANNELS = ("ui_x", "li_x", "ul_x", "ll_x", "tt_x", "ui_y", "li_y", "ul_y", "ll_y", "tt_y",
                  "tb_x", "td_x", "v_x", "****", "bn_x", "tb_y", "td_y", "v_y", "****", "bn_y")
MOCHA_FS_HZ = 500.0
MAX_HEADER_BYTES = 1 << 20
UNUSED = "****"


def _parse_header(path: Path, data: bytes) -> tuple[dict, list[str], int]:
    """(header keys, channel names, body offset in bytes)."""
    end = data.find(b"EST_Header_End", 0, MAX_HEADER_BYTES)
    if end < 0:
        raise InputError(path, "header", "an 'EST_Header_End' line within the first "
                         f"{MAX_HEADER_BYTES} bytes", "none")
    nl = data.find(b"\n", end)
    body = len(data) if nl < 0 else nl + 1
    try:
        text = data[:end].decode("ascii")
    except UnicodeDecodeError as e:
        raise InputError(path, f"header byte {e.start}", "ASCII text", "a non-ASCII byte") from None
    lines = text.splitlines()
    if not lines or lines[0].split()[:2] != ["EST_File", "Track"]:
        raise InputError(path, "line 1", "'EST_File Track'", repr(lines[0][:40] if lines else ""))
    keys = {}
    for line in lines[1:]:
        parts = line.split(None, 1)
        if parts:
            keys[parts[0]] = parts[1].strip() if len(parts) > 1 else ""
    for k in ("NumFrames", "NumChannels"):
        if k not in keys:
            raise InputError(path, "header", f"a {k} line", "none")
    n_ch = check_count(keys["NumChannels"], "NumChannels", path, 0, MAX_CHANNELS)
    names = []
    for i in range(n_ch):
        names.append(keys.get(f"Channel_{i}", f"ch{i}"))
    return keys, names, body


def _is_true(v: str) -> bool:
    return str(v).strip().lower() in ("true", "1", "yes")


def _ascii_body(path: Path, text: str, n_cols: int, start_line: int) -> np.ndarray:
    """Parse whitespace-separated numeric rows; every row must have ``n_cols`` fields."""
    import io

    if not text.strip():
        return np.zeros((0, n_cols))  # no rows (loadtxt would warn); the caller checks the count
    try:
        # numpy's C parser checks that every row has the same number of fields
        a = np.loadtxt(io.StringIO(text), dtype=np.float64, comments=None, ndmin=2)
        if a.size == 0:
            return np.zeros((0, n_cols))
        if a.shape[1] == n_cols:
            return a
    except ValueError:
        pass
    # the slow path finds and names the first bad line or field
    lines = text.splitlines()
    out = np.empty((len(lines), n_cols))
    k = 0
    for i, ln in enumerate(lines):
        fields = ln.split()
        if not fields:
            continue
        if len(fields) != n_cols:
            raise InputError(path, f"line {start_line + i}", f"{n_cols} fields",
                             f"{len(fields)} fields")
        try:
            out[k] = [float(f) for f in fields]
        except ValueError:
            j = next(j for j, f in enumerate(fields) if not _is_number(f))
            raise InputError(path, f"line {start_line + i}, field {j + 1}", "a number",
                             repr(fields[j][:40])) from None
        k += 1
    return out[:k]


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def read_est_frames(path) -> dict:
    """Raw frames of an EST track: ``{"t_s", "present", "values" (n, ch), "names", "keys"}``.

    A file without an EST header is read as MOCHA's header-less ascii body (time, flag, 20
    channels in ``MOCHA_CHANNELS`` order).
    """
    path = require_file(path, "EST track")
    data = path.read_bytes()
    if not data.lstrip().startswith(b"EST_File"):
        text = _decode(path, data)
        first = next((ln for ln in text.splitlines() if ln.strip()), "")
        n_cols = len(first.split())
        if n_cols != 2 + len(MOCHA_CHANNELS):
            raise InputError(path, "line 1", f"an EST header or a header-less MOCHA body of "
                             f"{2 + len(MOCHA_CHANNELS)} fields", f"{n_cols} fields")
        a = _ascii_body(path, text, n_cols, 1)
        return {"t_s": a[:, 0], "present": a[:, 1] != 0, "values": a[:, 2:],
                "names": list(MOCHA_CHANNELS), "keys": {}, "headerless": True}

    keys, names, off = _parse_header(path, data)
    n_frames = check_count(keys["NumFrames"], "NumFrames", path, 0)
    breaks = _is_true(keys.get("BreaksPresent", "false"))
    n_cols = 1 + int(breaks) + len(names)
    dtype = opt_choice({"d": keys.get("DataType", "ascii")}, "d", "ascii", ("ascii", "binary"),
                       path)
    if dtype == "binary":
        order = keys.get("ByteOrder", "01")
        if order not in ("01", "10"):
            raise InputError(path, "header ByteOrder", "01 (little) or 10 (big)", repr(order))
        body = len(data) - off
        expected = n_frames * n_cols * 4
        if body != expected:
            raise InputError(path, "binary body", f"{expected} bytes ({n_frames} frames x "
                             f"{n_cols} float32, as NumFrames and NumChannels say)",
                             f"{body} bytes")
        a = np.frombuffer(data, dtype="<f4" if order == "01" else ">f4", offset=off,
                          count=n_frames * n_cols).astype(np.float64).reshape(n_frames, n_cols)
    else:
        text = _decode(path, data[off:])
        start = data[:off].count(b"\n") + 1
        a = _ascii_body(path, text, n_cols, start)
        if len(a) != n_frames:
            raise InputError(path, "ascii body", f"{n_frames} frames (NumFrames)",
                             f"{len(a)} frames")
    present = a[:, 1] != 0 if breaks else np.ones(len(a), bool)
    return {"t_s": a[:, 0], "present": present, "values": a[:, 1 + int(breaks):],
            "names": names, "keys": keys, "headerless": False}


def _decode(path: Path, data: bytes) -> str:
    try:
        return data.decode("ascii")
    except UnicodeDecodeError as e:
        raise InputError(path, f"byte {e.start}", "ASCII text", "a non-ASCII byte") from None


def read_est_sweep(path, channel_map: dict | None = None, options: dict | None = None,
                   name: str = "", speaker: str = "", root=None) -> Sweep:
    """Read an EST track (or MOCHA header-less body) as a sweep.

    Options: ``unit_mm`` (0.01), ``x_sign`` (-1), ``y_sign`` (1), ``sample_rate_hz`` (else from
    the time column; 500 Hz for a one-frame body), ``name_roles`` (True: MOCHA coil names the
    channel map does not name get their usual role, e.g. li -> jaw, bn -> nose).
    """
    from pipeline.config import format_defaults

    opts = {**format_defaults("est"), **(options or {})}  # defaults: the session schema
    fr = read_est_frames(path)
    path = Path(path)
    unit = opt_float(opts, "unit_mm", None, path, positive=True)
    xs = opt_choice(opts, "x_sign", None, (1, -1), path)
    ys = opt_choice(opts, "y_sign", None, (1, -1), path)
    if "sample_rate_hz" in opts:
        fs_hz = opt_float(opts, "sample_rate_hz", None, path, positive=True)
        try:
            file_hz = rate_from_times(fr["t_s"], path)
        except InputError:  # no usable time column: the option is the only rate
            file_hz = None
        if file_hz is not None:
            fs_hz = agree_rate(fs_hz, file_hz, path, "time column", tolerance=0.02)
    else:
        fs_hz = rate_from_times(fr["t_s"], path, MOCHA_FS_HZ)

    coils: dict[str, list[int | None]] = {}
    others = []
    for i, nm in enumerate(fr["names"]):
        if nm == UNUSED:
            continue
        base, _, ax = nm.rpartition("_")
        if base and ax.lower() in ("x", "y"):
            coils.setdefault(base, [None, None])["xy".index(ax.lower())] = i
        else:
            others.append(i)
    missing = [b for b, (ix, iy) in coils.items() if ix is None or iy is None]
    if missing:
        raise InputError(path, f"channel {missing[0]!r}", "both _x and _y channels", "only one")
    n = len(fr["values"])
    names = list(coils)
    if not names:
        raise InputError(path, "channels", "coil channel pairs named <coil>_x and <coil>_y",
                         f"{fr['names'][:8]}")
    pos = np.empty((n, len(names), 2))
    for k, b in enumerate(names):
        ix, iy = coils[b]
        pos[:, k, 0] = xs * fr["values"][:, ix] * unit
        pos[:, k, 1] = ys * fr["values"][:, iy] * unit
    valid = np.isfinite(pos).all(axis=2) & fr["present"][:, None]

    roles = roles_for(names, list(range(1, len(names) + 1)), channel_map, path,
                      aliases=bool(opts["name_roles"]))
    t0 = float(fr["t_s"][0]) if n and np.isfinite(fr["t_s"][0]) else 0.0
    extra = {}
    if others:
        extra["other_channels"] = fr["values"][:, others]
    attrs = {"est_header": fr["keys"], "headerless": fr["headerless"],
             "other_channel_names": [fr["names"][i] for i in others]}
    return Sweep(pos_mm=pos, coil_names=names, roles=roles, fs_hz=fs_hz, t0_s=t0, valid=valid,
                 name=name, speaker=speaker, extra=extra, attrs=attrs,
                 provenance=provenance(READER, [path], opts, root=root))


def write_est_track(path, t_s, values, channel_names, data_type: str = "ascii",
                    byte_order: str = "01", breaks: np.ndarray | None = None,
                    header: bool = True) -> Path:
    """Write an EST track: frames ``t_s`` (n,), ``values`` (n, ch) in file units.

    ``breaks``: (n,) bool, True where a frame is present; given -> BreaksPresent true.
    ``header=False`` writes only the ascii body (MOCHA's distributed sample form).
    """
    from pipeline.atomic import write_bytes

    t = np.asarray(t_s, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64).reshape(len(t), -1)
    cols = [t[:, None]]
    if breaks is not None:
        cols.append(np.asarray(breaks, dtype=bool).astype(np.float64)[:, None])
    cols.append(v)
    a = np.hstack(cols)
    if data_type not in ("ascii", "binary") or byte_order not in ("01", "10"):
        raise ValueError("data_type ascii|binary, byte_order 01|10")
    lines = []
    if header:
        lines = ["EST_File Track", f"DataType {data_type}"]
        if data_type == "binary":
            lines.append(f"ByteOrder {byte_order}")
        lines += [f"NumFrames {len(t)}", f"NumChannels {v.shape[1]}", "NumAuxChannels 0",
                  "EqualSpace 1", f"BreaksPresent {'true' if breaks is not None else 'false'}",
                  "CommentChar ;"]
        lines += [f"Channel_{i} {nm}" for i, nm in enumerate(channel_names)]
        lines.append("EST_Header_End")
    head = ("\n".join(lines) + "\n").encode("ascii") if lines else b""
    if data_type == "binary" and header:
        body = a.astype("<f4" if byte_order == "01" else ">f4").tobytes()
    else:
        brk = 1 if breaks is not None else 0
        out = []
        for row in a:
            f = [f"{row[0]:.6f}"]
            if brk:
                f.append(str(int(row[1])))
            f += [("nan" if math.isnan(x) else f"{x:.6f}") for x in row[1 + brk:]]
            out.append(" ".join(f))
        body = ("\n".join(out) + "\n").encode("ascii") if out else b""
    write_bytes(path, head + body)
    return Path(path)
