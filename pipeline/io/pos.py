"""Carstens AG50x ``.pos`` files (AG500, AG501).

AG501 files start with ``AG50xDATA_V00n`` on line 1 and the header size in bytes on line 2
(it differs between files), then ``key=value`` lines (``NumberOfChannels``,
``SamplingFrequencyHz``) padded to that size. AG500 files have no header. The body is
little-endian float32, per frame and channel 7 values: x, y, z (mm), phi, theta (deg), rms,
extra. Channels that are zero throughout are unused (invalid). The midsagittal plane comes
from ``axes`` (default ``{x: "+x", y: "+z"}``: Carstens' x anterior, z superior).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from pipeline.errors import InputError
from pipeline.io._common import (MAX_CHANNELS, agree_rate, check_count, opt_float, project_3d, provenance,
                                 remaining_axis, require_file, roles_for)
from pipeline.sweep import Sweep

READER = "pos"
VALUES_PER_CHANNEL = 7
AG500_CHANNELS = 12
AG500_FS_HZ = 200.0
DEFAULT_AXES = {"x": "+x", "y": "+z"}
MAX_HEADER_BYTES = 1 << 20
_MAGIC = re.compile(rb"^AG50xDATA_V(\d{3})\r?\n")


def read_pos_header(path: Path, data: bytes) -> tuple[dict, int]:
    """(header keys, header size in bytes); ``({}, 0)`` for a header-less AG500 file."""
    m = _MAGIC.match(data)
    if not m:
        if data[:9] == b"AG50xDATA":
            raise InputError(path, "line 1", "'AG50xDATA_V00n'", repr(data[:20]))
        return {}, 0
    nl = data.find(b"\n", m.end())
    line2 = data[m.end():nl if nl >= 0 else m.end() + 20].strip()
    if nl < 0 or not line2.isdigit():
        raise InputError(path, "line 2", "the header size in bytes (digits)", repr(line2[:20]))
    size = int(line2)
    if size < nl + 1 or size > min(len(data), MAX_HEADER_BYTES):
        raise InputError(path, "line 2 (header size)",
                         f"a size between {nl + 1} and {min(len(data), MAX_HEADER_BYTES)} bytes",
                         str(size))
    keys = {"version": m.group(1).decode()}
    text = data[nl + 1:size].split(b"\x00", 1)[0].decode("latin-1")
    for line in text.splitlines():
        if "=" in line:
            k, v = line.split("=", 1)
            keys[k.strip()] = v.strip()
    return keys, size


def read_pos_sweep(path, channel_map: dict | None = None, options: dict | None = None,
                   axes: dict | None = None, name: str = "", speaker: str = "",
                   root=None) -> Sweep:
    """Read a .pos file. Options ``n_channels`` and ``sample_rate_hz`` override the header's
    values; header-less (AG500) files, read only with option ``ag500: true``, default to 12
    channels at 200 Hz. A header without
    them is an InputError unless the options give them."""
    path = require_file(path, "AG50x .pos")
    opts = dict(options or {})
    data = path.read_bytes()
    keys, off = read_pos_header(path, data)
    if "n_channels" in opts:
        n_ch = check_count(opts["n_channels"], "n_channels option", path, 1, MAX_CHANNELS)
    elif "NumberOfChannels" in keys:
        n_ch = check_count(keys["NumberOfChannels"], "NumberOfChannels", path, 1, MAX_CHANNELS)
    elif off:
        # an AG501 header without the count: guessing from the size could pick a wrong divisor
        raise InputError(path, "header", "a NumberOfChannels= line (or format_options."
                         "n_channels)", "none")
    else:
        if not opts.get("ag500", False):
            raise InputError(path, "line 1", "an 'AG50xDATA_V00n' header (or format_options."
                             "ag500: true for a header-less AG500 file)", repr(data[:20]))
        n_ch = AG500_CHANNELS
    if "sample_rate_hz" in opts:
        fs_hz = opt_float(opts, "sample_rate_hz", None, path, positive=True)
        if "SamplingFrequencyHz" in keys:
            fs_hz = agree_rate(fs_hz, opt_float(keys, "SamplingFrequencyHz", None, path,
                                                positive=True), path,
                               "header SamplingFrequencyHz")
    elif "SamplingFrequencyHz" in keys:
        fs_hz = opt_float(keys, "SamplingFrequencyHz", None, path, positive=True)
    elif off:
        raise InputError(path, "header", "a SamplingFrequencyHz= line (or format_options."
                         "sample_rate_hz)", "none")
    else:
        fs_hz = AG500_FS_HZ
    body = len(data) - off
    frame = n_ch * VALUES_PER_CHANNEL * 4
    if body % frame:
        raise InputError(path, "body size", f"a whole number of {frame}-byte frames ({n_ch} "
                         f"channels x {VALUES_PER_CHANNEL} float32)",
                         f"{body} bytes ({body // frame} frames and {body % frame} bytes over)")
    n = body // frame
    a = np.frombuffer(data, dtype="<f4", offset=off, count=n * n_ch * VALUES_PER_CHANNEL)
    a = a.astype(np.float64).reshape(n, n_ch, VALUES_PER_CHANNEL)
    xyz = a[..., :3]
    unused = ~np.any(xyz != 0, axis=(0, 2)) if n else np.ones(n_ch, bool)
    pos = project_3d(xyz, axes, DEFAULT_AXES, path)
    valid = np.isfinite(a[..., :3]).all(axis=2) & ~unused[None, :]
    numbers = list(range(1, n_ch + 1))
    names = [str(k) for k in numbers]
    roles = roles_for(names, numbers, channel_map, path, aliases=False)
    lateral = remaining_axis(axes, DEFAULT_AXES, path)
    extra = {"z_mm": xyz[..., lateral], "angles_deg": a[..., 3:5], "rms": a[..., 5]}
    attrs = {"pos_header": keys, "unused_channels": [k for k, u in zip(numbers, unused) if u],
             "axes": {**DEFAULT_AXES, **(axes or {})}}
    return Sweep(pos_mm=pos, coil_names=names, roles=roles, fs_hz=fs_hz, valid=valid, name=name,
                 speaker=speaker, extra=extra, attrs=attrs,
                 provenance=provenance(READER, [path], opts, root=root))


def write_pos(path, data, fs_hz: float = 250.0, version: int | None = 3,
              header_bytes: int = 4096, extra_keys: dict | None = None) -> Path:
    """Write a .pos file: ``data`` (n_frames, n_channels, 7) float32 values.

    ``version=None`` writes a header-less AG500 file; otherwise an ``AG50xDATA_V00n`` header
    of ``header_bytes`` bytes (NUL-padded after the key lines, as AG501 software does).
    """
    from pipeline.atomic import write_bytes

    a = np.asarray(data, dtype="<f4")
    if a.ndim != 3 or a.shape[2] != VALUES_PER_CHANNEL:
        raise ValueError(f"data must be (frames, channels, 7), got {a.shape}")
    head = b""
    if version is not None:
        lines = [f"AG50xDATA_V{int(version):03d}", f"{int(header_bytes):08d}",
                 f"NumberOfChannels={a.shape[1]}", f"SamplingFrequencyHz={fs_hz:g}"]
        lines += [f"{k}={v}" for k, v in (extra_keys or {}).items()]
        head = ("\n".join(lines) + "\n").encode("latin-1")
        if len(head) > header_bytes:
            raise ValueError(f"header needs {len(head)} bytes, more than {header_bytes}")
        head = head + b"\x00" * (header_bytes - len(head))
    write_bytes(path, head + a.tobytes())
    return Path(path)
