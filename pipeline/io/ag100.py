"""Carstens AG100 sweep family (docs/FORMATS.md): STUDY.0NN/1NN coordinates, .TNN/.UNN tilt,
STUDY.PRT protocol.

The binary record layout is not publicly documented, so it comes from ``format_options``
(docs/FORMATS.md). Default: int16, little-endian, sample-major (per sample ch1 x, ch1 y, ...,
ch5 y), 0.01 mm per unit, the most negative integer marks an invalid value, 200 Hz.
Tilt files use the same integer layout with one value per channel and sample, 0.001 per unit.
"""

from __future__ import annotations

import functools
import os
import re
from pathlib import Path

import numpy as np

from pipeline.errors import InputError, not_a_file
from pipeline.io._common import (agree_rate, as_path, is_file, is_file_stat, opt_choice,
                                 opt_float, provenance, read_bytes, require_file, roles_for)
from pipeline.sweep import Sweep

READER = "ag100"
CHANNELS_PER_FILE = 5


#: layouts already built, by the options' repr: a session's sweeps share their options
_LAYOUTS: dict = {}


def _layout(options: dict | None, where) -> dict:
    """The record layout from ``format_options``; defaults from the session schema
    (``$defs/ag100_options``, docs/FORMATS.md). Shared between calls with equal options
    (callers must not change it); options in error name ``where``."""
    key = repr(sorted((options or {}).items()))
    lay = _LAYOUTS.get(key)
    if lay is None:
        if len(_LAYOUTS) > 64:
            _LAYOUTS.clear()
        lay = _LAYOUTS[key] = _build_layout(options, where)
    return lay


def _build_layout(options: dict | None, where) -> dict:
    from pipeline.config import format_defaults

    o = {**format_defaults(READER), **(options or {})}
    nb = opt_choice(o, "int_bytes", None, (2, 4), where)
    bo = opt_choice(o, "byte_order", None, ("little", "big"), where)
    il = opt_choice(o, "interleave", None, ("sample_major", "channel_major"), where)
    xs = opt_choice(o, "x_sign", None, (1, -1), where)
    ys = opt_choice(o, "y_sign", None, (1, -1), where)
    dtype = np.dtype(("<" if bo == "little" else ">") + ("i2" if nb == 2 else "i4"))
    info = np.iinfo(dtype)
    try:
        sentinel = int(o.get("sentinel", info.min))
    except (TypeError, ValueError):
        raise InputError(where, "format option 'sentinel'", "an integer",
                         repr(o.get("sentinel"))) from None
    return {"dtype": dtype, "interleave": il, "sentinel": sentinel, "signs": (xs, ys),
            "fs_hz": opt_float(o, "sample_rate_hz", None, where, positive=True),
            "unit_mm": opt_float(o, "unit_mm", None, where, positive=True),
            "tilt_unit": opt_float(o, "tilt_unit", None, where, positive=True),
            "int_min": int(info.min), "int_max": int(info.max)}


def _read_block(path: Path, values_per_sample: int, lay: dict,
                known: dict | None = None) -> np.ndarray:
    """(n_samples, values_per_sample) float with NaN at the sentinel; size checked.
    ``known``: the file's digest and size recorded there (:func:`read_bytes`)."""
    data = read_bytes(path, known)
    size = len(data)
    rec = values_per_sample * lay["dtype"].itemsize
    if size % rec:
        raise InputError(path, "file size",
                         f"a whole number of {rec}-byte records ({values_per_sample} x "
                         f"{lay['dtype'].itemsize}-byte integers per sample)",
                         f"{size} bytes ({size // rec} records and {size % rec} bytes left over)")
    raw = np.frombuffer(data, dtype=lay["dtype"])
    n = raw.size // values_per_sample
    if lay["interleave"] == "sample_major":
        raw = raw.reshape(n, values_per_sample)
    else:
        raw = raw.reshape(values_per_sample, n).T
    out = raw.astype(np.float64)
    lost = raw == lay["sentinel"]
    if lost.any():
        out[lost] = np.nan
    return out


def _encode(values: np.ndarray, unit: float, lay: dict, path, what: str) -> bytes:
    """Float values -> integers in ``unit``; NaN -> sentinel; the file's byte layout."""
    v = np.asarray(values, dtype=np.float64)
    q = np.round(v / unit)
    bad = np.isfinite(q) & ((q <= lay["int_min"]) | (q > lay["int_max"]))
    if bad.any():
        raise ValueError(f"{path}: {what} out of range for {lay['dtype']} in units of {unit}")
    ints = np.where(np.isfinite(q), q, lay["sentinel"]).astype(lay["dtype"])
    if lay["interleave"] == "channel_major":
        ints = np.ascontiguousarray(ints.T)
    return ints.tobytes()


def write_ag100_sweep(folder, study: str, number: int, pos_mm, tilt=None,
                      options: dict | None = None) -> list[Path]:
    """Write one sweep as STUDY.0NN + STUDY.1NN (and .TNN/.UNN when ``tilt`` is given).

    pos_mm: (n_samples, 10, 2) in mm, x anterior / y superior; NaN is written as the sentinel.
    tilt: (n_samples, 10) tilt factor per channel. Positions are quantised to ``unit_mm``.
    """
    from pipeline.atomic import write_bytes

    folder = Path(folder)
    lay = _layout(options, folder / study)
    pos = np.asarray(pos_mm, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[1:] != (2 * CHANNELS_PER_FILE, 2):
        raise ValueError(f"pos_mm must be (n_samples, 10, 2), got {pos.shape}")
    nn = f"{int(number):02d}"
    if not 1 <= int(number) <= 99:
        raise ValueError(f"AG100 sweep number must be 1..99, got {number}")
    sx, sy = lay["signs"]
    dev = pos * np.array([sx, sy])
    written = []
    for i, prefix in enumerate(("0", "1")):
        block = dev[:, i * 5:(i + 1) * 5, :].reshape(len(dev), 10)
        path = folder / f"{study}.{prefix}{nn}"
        write_bytes(path, _encode(block, lay["unit_mm"], lay, path, "position"))
        written.append(path)
    if tilt is not None:
        tilt = np.asarray(tilt, dtype=np.float64)
        if tilt.shape != (len(pos), 10):
            raise ValueError(f"tilt must be (n_samples, 10), got {tilt.shape}")
        for i, prefix in enumerate(("T", "U")):
            path = folder / f"{study}.{prefix}{nn}"
            write_bytes(path, _encode(tilt[:, i * 5:(i + 1) * 5], lay["tilt_unit"], lay, path,
                                      "tilt"))
            written.append(path)
    return written


# ---------------------------------------------------------------------------------------------
# protocol


def write_ag100_protocol(folder, study: str, sweeps: list[dict], fs_hz: float = 200.0,
                         options: dict | None = None) -> Path:
    """Write STUDY.PRT: a [system] section of ``key = value`` lines and a [sweeps] table.

    sweeps: dicts with ``number``, ``n_samples``, ``start_s``, ``comment`` (one line).
    """
    from pipeline.atomic import write_text

    lay = _layout(options, Path(folder) / study)
    lines = ["; Carstens AG100 protocol", "[system]", f"study = {study}",
             f"sample_rate_hz = {float(fs_hz):g}", "channels = 10",
             f"resolution_mm = {lay['unit_mm']:g}", f"integer_bytes = {lay['dtype'].itemsize}",
             f"byte_order = {'little' if lay['dtype'].byteorder in '<=' else 'big'}",
             f"interleave = {lay['interleave']}", "[sweeps]",
             "; number  samples  start_s  comment"]
    for s in sweeps:
        comment = " ".join(str(s.get("comment", "")).split())
        lines.append(f"{int(s['number']):02d}  {int(s['n_samples'])}  "
                     f"{float(s.get('start_s', 0.0)):.3f}  {comment}".rstrip())
    path = Path(folder) / f"{study}.PRT"
    write_text(path, "\n".join(lines) + "\n")
    return path


_SWEEP_LINE = re.compile(r"^\s*(\d{1,2})\s+(\S+)\s+(\S+)(?:\s+(.*))?$")


def read_ag100_protocol(path) -> dict:
    """``{"system": {key: str}, "sweeps": {number: {n_samples, start_s, comment}}, "unparsed"}``.

    Lines outside the two sections, comments (``;`` or ``#``) and blank lines are skipped; a
    sweep line with non-numeric counts is an InputError naming the line.
    """
    p = _protocol_cached(path)
    return {"system": dict(p["system"]), "sweeps": {k: dict(v) for k, v in p["sweeps"].items()},
            "unparsed": p["unparsed"]}


#: protocols read, by path and file identity (size, modification and change times, inode):
#: (sha256, size, parsed); every sweep of a study reads the same protocol
_PROTOCOLS: dict = {}


def _protocol_cached(path, known: dict | None = None, st=None) -> dict:
    """The parsed protocol, shared between calls: callers must not change it. ``known``: the
    file's digest and size recorded there (:func:`read_bytes`). A protocol whose file has not
    changed since it was last read here (same size, times and inode) is not read again.
    ``st``: the file's stat result when the caller has it."""
    path = as_path(path)
    try:
        st = st if st is not None else os.stat(path)
        sig = (str(path), st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev)
    except OSError:
        sig = None
    hit = _PROTOCOLS.get(sig) if sig is not None else None
    if hit is not None:
        if known is not None:
            known[path] = hit[:2]
        return hit[2]
    mine: dict = {}
    try:
        data = read_bytes(path, mine)
    except OSError as e:
        raise InputError(path, "file", "a readable protocol file", str(e)) from None
    # as read_text decodes it: UTF-8 with replacement, universal newlines
    text = data.decode("utf-8", errors="replace").replace("\r\n", "\n").replace("\r", "\n")
    # one study's sweeps share the protocol: parse each content once per process
    parsed = _parse_protocol(str(path), text)
    if known is not None:
        known.update(mine)
    if sig is not None and sig[1] == len(data):  # not changed while read
        if len(_PROTOCOLS) > 16:
            _PROTOCOLS.clear()
        _PROTOCOLS[sig] = (*mine[path], parsed)
    return parsed


@functools.lru_cache(maxsize=8)
def _parse_protocol(path_str: str, text: str) -> dict:
    path = Path(path_str)
    system, sweeps, unparsed, section = {}, {}, 0, None
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s[0] in ";#":
            continue
        if s.startswith("[") and s.endswith("]"):
            section = s[1:-1].strip().lower()
            continue
        if section == "sweeps":
            m = _SWEEP_LINE.match(s)
            if not m:
                unparsed += 1
                continue
            try:
                n_samples = int(m.group(2))
                start_s = float(m.group(3))
            except ValueError:
                raise InputError(path, f"line {lineno}", "sweep number, sample count, start "
                                 "time in s, comment", repr(s[:80])) from None
            if n_samples < 0 or not np.isfinite(start_s):
                raise InputError(path, f"line {lineno}", "a sample count >= 0 and a finite "
                                 "start time", repr(s[:80]))
            sweeps[int(m.group(1))] = {"n_samples": n_samples, "start_s": start_s,
                                       "comment": (m.group(4) or "").strip()}
        elif "=" in s:
            k, v = s.split("=", 1)
            system[k.strip().lower()] = v.strip()
        else:
            unparsed += 1
    return {"system": system, "sweeps": sweeps, "unparsed": unparsed}


# ---------------------------------------------------------------------------------------------
# reading


def read_ag100_sweep(files: dict, channel_map: dict | None, options: dict | None = None,
                     name: str = "", speaker: str = "", number: int | None = None,
                     root=None, stats: dict | None = None) -> Sweep:
    """Read one AG100 sweep from the paths of ``pipeline.session.ag100_files``.

    The 0NN file is required; the 1NN file too unless no channel 6-10 is mapped (then the sweep
    has five coils). Tilt files are read when both exist (``extra["tilt"]``, (n, coils)). The
    protocol, when present, gives the sweep's comment, start time and a sample count that must
    match. The sample rate is ``options["sample_rate_hz"]``, else the protocol's, else 200 Hz.
    stats: {path: os.lstat result or None} of the files, when the caller has them.
    """
    c1 = require_file(files["coords_1_5"], "AG100 coordinates (channels 1-5)", stats)
    where = c1
    opts = dict(options or {})
    lay = _layout(opts, where)
    if number is None:
        m = re.search(r"\.0(\d\d)$", c1.name)
        number = int(m.group(1)) if m else None

    proto = None
    known: dict = {}  # digest and size of each file read, for the provenance
    prt = files.get("protocol")
    if prt is not None and is_file(as_path(prt), stats):
        st = stats.get(as_path(prt)) if stats else None
        proto = _protocol_cached(prt, known, st if is_file_stat(st) else None)

    c2 = as_path(files["coords_6_10"]) if files.get("coords_6_10") is not None else None
    mapped = {str(k).strip() for k in (channel_map or {})}
    need_6_10 = any(str(n) in mapped for n in range(6, 11))
    blocks = [_read_block(c1, 10, lay, known)]
    used = [c1]
    if c2 is not None and is_file(c2, stats):
        b2 = _read_block(c2, 10, lay, known)
        if len(b2) != len(blocks[0]):
            raise InputError(c2, "sample count", f"{len(blocks[0])} samples (as in {c1.name})",
                             f"{len(b2)} samples")
        blocks.append(b2)
        used.append(c2)
    elif need_6_10:
        raise InputError(c2 or c1, "file", "the AG100 coordinates of channels 6-10 (the channel "
                         "map uses channels 6-10)", not_a_file(c2 or c1))
    n = len(blocks[0])
    n_coils = 5 * len(blocks)
    pos = np.concatenate([b.reshape(n, 5, 2) for b in blocks], axis=1) * lay["unit_mm"]
    for axis, sign in enumerate(lay["signs"]):  # per axis: broadcasting over 2 is slow
        if sign != 1:  # times 1.0 changes no value
            pos[..., axis] *= float(sign)

    extra = {}
    t1, t2 = files.get("tilt_1_5"), files.get("tilt_6_10")
    tilt_paths = [p for p in (t1, t2)[:len(blocks)]
                  if p is not None and is_file(as_path(p), stats)]
    if tilt_paths and len(tilt_paths) != len(blocks):  # tilt is optional, half of it is odd
        have = {Path(p).name for p in tilt_paths}
        lost = [Path(p).name for p in (t1, t2)[:len(blocks)] if p is not None
                and Path(p).name not in have]
        attrs_warn = [f"tilt file {', '.join(lost) or 'of channels 6-10'} missing beside "
                      f"{', '.join(sorted(have))}: tilt not read"]
    else:
        attrs_warn = []
    if len(tilt_paths) == len(blocks):
        tilts = []
        for p in tilt_paths:
            tb = _read_block(Path(p), 5, lay, known)
            if len(tb) != n:
                raise InputError(p, "sample count", f"{n} samples (as in {c1.name})",
                                 f"{len(tb)} samples")
            tilts.append(tb * lay["tilt_unit"])
            used.append(Path(p))
        extra["tilt"] = np.concatenate(tilts, axis=1)

    fs_hz = lay["fs_hz"]
    attrs = {"warnings": attrs_warn} if attrs_warn else {}
    t0_s = 0.0
    if proto is not None:
        used.append(as_path(prt))
        if "sample_rate_hz" in proto["system"]:
            try:
                prt_hz = float(proto["system"]["sample_rate_hz"])
            except ValueError:
                raise InputError(prt, "system parameter sample_rate_hz", "a number",
                                 repr(proto["system"]["sample_rate_hz"])) from None
            if not (np.isfinite(prt_hz) and prt_hz > 0):
                raise InputError(prt, "system parameter sample_rate_hz", "a positive rate",
                                 repr(proto["system"]["sample_rate_hz"]))
            fs_hz = agree_rate(fs_hz, prt_hz, prt, "system parameter sample_rate_hz") \
                if "sample_rate_hz" in opts else prt_hz
        rec = proto["sweeps"].get(number) if number is not None else None
        if rec is not None:
            if rec["n_samples"] != n:
                raise InputError(prt, f"sweep {number:02d} sample count",
                                 f"{n} samples (as in {c1.name})", str(rec["n_samples"]))
            attrs["comment"] = str(rec["comment"])
            # the protocol's start time is the sweep's place in the session; the sweep's own
            # time base still starts at 0 (video offsets are given per sweep)
            attrs["start_s"] = rec["start_s"]
        attrs["protocol_system"] = dict(proto["system"])

    numbers = list(range(1, n_coils + 1))
    names = [str(k) for k in numbers]
    roles = roles_for(names, numbers, channel_map, where, aliases=False)
    return Sweep(pos_mm=pos, coil_names=names, roles=roles, fs_hz=fs_hz, t0_s=t0_s, name=name,
                 speaker=speaker, extra=extra, attrs=attrs,
                 provenance=provenance(READER, used, opts, root=root, known=known,
                                       layout={"dtype": lay["dtype"].str,
                                               "interleave": lay["interleave"],
                                               "sentinel": lay["sentinel"],
                                               "unit_mm": lay["unit_mm"]}))
