"""The interactive sweep viewer: one HTML page per speaker that opens from the file system.

The page (``reports/viewer/<speaker>/index.html``) carries only the sweep index (name,
pattern, utterance, status, reason); each sweep's data is a small script file
``data/<sweep>.js`` that the page loads on demand by inserting a ``<script>`` element (a page
opened from ``file://`` may not ``fetch()`` local files in Chromium, but it may load
scripts). A data file calls ``MassyViewer.receive(name, doc)`` with:

- the head-corrected coils (mm) and the six parameter tracks (raw units) on one time base,
  decimated by the largest factor whose linear interpolation reproduces every series to
  within a fraction of a drawn pixel (``decimation_factor``);
- the nose-incisor rigidity deviation (mm) and its tolerance;
- the phone segments and the target frames (time and value per parameter);
- the video frames covering the sweep as one JPEG atlas (a data URI) around the mouth, with
  the lip corners of every frame in the atlas cell's pixels;
- the first stage that rejected the sweep and why, and the lip-width notes.

Everything here reads the documented per-sweep outputs (``headcorrect``, ``lipwidth``,
``segments``, ``parameters``, ``targets``) and the raw video; the drawing is plain canvas code
in ``static/viewer.js`` (docs/VIEWER.md says why no plotting library).
"""

from __future__ import annotations

import base64
import json
import logging
import math
from pathlib import Path

import numpy as np

from pipeline.inventory import PARAMETERS, PATTERN_IDS

log = logging.getLogger("pipeline.reporting.viewer")

STATIC = Path(__file__).resolve().parent / "static"
#: The stages whose outputs the viewer reads, in pipeline order.
STAGES = ("ingest", "headcorrect", "lipwidth", "segments", "parameters", "targets")
#: Decimation tolerances: coils in mm (the coil view draws ~0.17 mm per px), the tracks as a
#: share of each track's range (a track is ~90 px tall): a quarter of a pixel or less.
COIL_TOL_MM = 0.05
TRACK_TOL_FRACTION = 0.0025
#: Never below this rate (a cursor step stays short) nor above this factor.
MIN_RATE_HZ = 100.0
MAX_FACTOR = 16
#: Video atlas: cell width at most this (px), JPEG quality.
CELL_MAX_W_PX = 240
JPEG_QUALITY = 80


# ---------------------------------------------------------------------------------------------
# pure helpers on arrays


def interpolation_error(x: np.ndarray, k: int) -> float:
    """Largest deviation of ``x`` (samples along axis 0, NaN = gap) from the straight lines
    through every ``k``-th sample (and the last): what the drawn, decimated trace would miss.
    ``inf`` when a gap would appear or vanish."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    if k <= 1 or n < 3:
        return 0.0
    i = np.arange(n)
    lo = (i // k) * k
    hi = np.minimum(lo + k, n - 1)
    span = np.where(hi > lo, hi - lo, 1)
    w = ((i - lo) / span).reshape((n,) + (1,) * (x.ndim - 1))
    r = x[lo] * (1 - w) + x[hi] * w
    fx, fr = np.isfinite(x), np.isfinite(r)
    if (fx != fr).any():
        return math.inf
    if not fx.any():
        return 0.0
    return float(np.max(np.abs(x[fx] - r[fr])))


def decimation_factor(series, fs_hz: float, min_rate_hz: float = MIN_RATE_HZ,
                      max_factor: int = MAX_FACTOR) -> int:
    """The largest factor ``k`` (1 = keep every sample) such that every ``(array, tolerance)``
    of ``series`` is reproduced by linear interpolation of every k-th sample to within its
    tolerance, and ``fs_hz / k`` stays at or above ``min_rate_hz``."""
    for k in range(int(min(max_factor, fs_hz // min_rate_hz)), 1, -1):
        if all(interpolation_error(x, k) <= tol for x, tol in series):
            return k
    return 1


def track_tolerance(x, fraction: float = TRACK_TOL_FRACTION) -> float:
    """``fraction`` of a track's finite range (a track is drawn over its own range)."""
    x = np.asarray(x, dtype=float)
    f = x[np.isfinite(x)]
    return fraction * float(f.max() - f.min()) if f.size > 1 and f.max() > f.min() else 0.0


def rounded(x, decimals: int):
    """A (nested) list of ``x`` rounded to ``decimals``, NaN and inf as None (JSON null)."""
    a = np.round(np.asarray(x, dtype=float), decimals)
    bad = ~np.isfinite(a)
    if not bad.any():
        return a.tolist()
    o = a.astype(object)
    o[bad] = None
    return o.tolist()


def decimals_for(x, digits: int = 4) -> int:
    """Decimals that keep ~``digits`` significant digits of a track's range."""
    x = np.asarray(x, dtype=float)
    f = x[np.isfinite(x)]
    span = float(f.max() - f.min()) if f.size else 0.0
    if not span:
        span = float(np.abs(f).max()) if f.size else 1.0
    return int(min(8, max(0, digits - 1 - math.floor(math.log10(span or 1.0)))))


def mouth_box(corners_px, frame_w: int, frame_h: int, scale: float = 2.4):
    """``(x0, y0, w, h)`` px of a crop around the mouth over the whole sweep: centred on the
    median corner midpoint, ``scale`` x the 95th-percentile corner distance wide, 3:4 high.
    The whole frame when no corner was found."""
    c = np.asarray(corners_px, dtype=float).reshape(-1, 2, 2) if corners_px is not None \
        else np.zeros((0, 2, 2))
    ok = np.isfinite(c).all(axis=(1, 2))
    if not ok.any():
        return 0, 0, int(frame_w), int(frame_h)
    c = c[ok]
    mid = np.median(c.mean(axis=1), axis=0)
    dist = np.percentile(np.hypot(*(c[:, 1] - c[:, 0]).T), 95)
    w = int(min(frame_w, max(48, round(scale * dist))))
    h = int(min(frame_h, round(0.75 * w)))
    x0 = int(np.clip(round(mid[0] - w / 2), 0, frame_w - w))
    y0 = int(np.clip(round(mid[1] - h / 2), 0, frame_h - h))
    return x0, y0, w, h


def atlas_layout(n: int, cell_w: int, cell_h: int) -> int:
    """Columns of a near-square atlas of ``n`` cells."""
    return max(1, min(n, int(math.ceil(math.sqrt(n * cell_h / max(1, cell_w))))))


def frame_atlas(frames_bgr: list, box, cell_w_max: int = CELL_MAX_W_PX,
                quality: int = JPEG_QUALITY):
    """The frames cropped to ``box`` and scaled into one JPEG atlas, row-major.

    Returns ``(jpeg bytes, cols, cell_w, cell_h, scale)``; ``scale`` maps frame px to cell px
    (after subtracting the box origin)."""
    import cv2

    x0, y0, w, h = box
    scale = min(1.0, cell_w_max / max(1, w))
    cw, ch = max(1, int(round(w * scale))), max(1, int(round(h * scale)))
    cols = atlas_layout(len(frames_bgr), cw, ch)
    rows = int(math.ceil(len(frames_bgr) / cols))
    atlas = np.full((rows * ch, cols * cw, 3), 128, np.uint8)
    for k, img in enumerate(frames_bgr):
        if img is None:
            continue
        crop = img[y0:y0 + h, x0:x0 + w]
        if crop.ndim == 2:
            crop = cv2.cvtColor(crop, cv2.COLOR_GRAY2BGR)
        cell = cv2.resize(crop, (cw, ch), interpolation=cv2.INTER_AREA) if scale < 1 else crop
        r, c = divmod(k, cols)
        atlas[r * ch:r * ch + cell.shape[0], c * cw:c * cw + cell.shape[1]] = cell[:ch, :cw]
    ok, enc = cv2.imencode(".jpg", atlas, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding of the frame atlas failed")
    return enc.tobytes(), cols, cw, ch, scale


# ---------------------------------------------------------------------------------------------
# one sweep


def _read_stages(derived_spk: Path, sweep: str) -> dict:
    """``{stage: (data or Sweep or None, status)}`` of the sweep's per-sweep outputs."""
    from pipeline.errors import PipelineError
    from pipeline.sweep import read_stage_h5, read_status, read_sweep

    out = {}
    for stage in STAGES:
        path = derived_spk / stage / f"{sweep}.h5"
        if not path.is_file():
            out[stage] = (None, {"status": "absent", "stage": stage,
                                 "reason": f"{path} not found"})
            continue
        try:
            if stage == "ingest":
                out[stage] = (None, read_status(path))
            elif stage == "headcorrect":
                out[stage] = read_sweep(path)
            else:
                out[stage] = read_stage_h5(path)
        except (PipelineError, OSError) as e:
            out[stage] = (None, {"status": "rejected", "stage": stage,
                                 "reason": f"unreadable: {e}"})
    return out


def sweep_status(stages: dict) -> dict:
    """``{"status": "ok"|"rejected"|"absent", "stage", "reason", "lipwidth"}``: the first stage
    (in pipeline order) that rejected the sweep; lip width ``missing`` is a note, not a
    rejection (the sweep goes on without LipW)."""
    from pipeline.reporting.report import first_rejection

    sts = {s: st for s, (_, st) in stages.items() if st["status"] != "absent"}
    rej = first_rejection(sts)
    lw = stages.get("lipwidth", (None, {}))[1]
    lip = "" if lw.get("status") == "ok" else (lw.get("reason") or "no lip width output")
    if rej:
        return {"status": "rejected", "stage": rej[0], "reason": rej[1], "lipwidth": lip}
    absent = [s for s, (_, st) in stages.items() if st["status"] == "absent"]
    if absent:
        return {"status": "absent", "stage": absent[0],
                "reason": stages[absent[0]][1]["reason"], "lipwidth": lip}
    return {"status": "ok", "stage": "", "reason": "", "lipwidth": lip}


def utterance_of(row: dict, segments: dict | None) -> str:
    """What was said: the session's prompted phones, else the labelled phones (no pauses)."""
    if row.get("phones"):
        return str(row["phones"])
    if segments and segments.get("phone"):
        kinds = segments.get("kind") or [""] * len(segments["phone"])
        ph = [p for p, k in zip(segments["phone"], kinds) if k != "pause" and p not in ("", "_")]
        if ph:
            return " ".join(ph)
    return ""


def _ema_part(sweep, qc: dict, params: dict | None):
    """Coils, parameters and rigidity on one (decimated) time base."""
    from pipeline.reporting.qa import rigidity_deviation_mm

    t = sweep.t_s
    pos = np.where(sweep.valid[:, :, None], sweep.pos_mm, np.nan)
    _, dev, masked, tol = rigidity_deviation_mm(sweep, qc)
    tracks = {}
    units = {}
    if params is not None and "t_s" in params:
        pt = np.asarray(params["t_s"], dtype=float)
        same = pt.shape == t.shape and np.allclose(pt, t, atol=1e-9)
        for p in PARAMETERS:
            if p not in params:
                continue
            x = np.asarray(params[p], dtype=float)
            if f"valid_{p}" in params:
                x = np.where(np.asarray(params[f"valid_{p}"]).astype(bool), x, np.nan)
            if not same:  # another time base: onto the sweep's samples, gaps kept
                x = np.interp(t, pt, x, left=np.nan, right=np.nan)
            tracks[p] = x
            units[p] = (params["attrs"].get("units") or {}).get(p, "px" if p == "LipW" else "")
    series = [(pos[:, c], COIL_TOL_MM) for c in range(pos.shape[1])]
    series += [(x, track_tolerance(x)) for x in tracks.values()]
    series.append((dev, track_tolerance(dev)))
    k = decimation_factor(series, sweep.fs_hz)
    keep = np.r_[np.arange(0, len(t), k)] if len(t) else np.zeros(0, int)
    masked_runs = []
    if masked.any():
        edges = np.flatnonzero(np.diff(np.r_[0, masked.astype(int), 0]))
        masked_runs = [[round(float(t[a]), 4), round(float(t[min(b, len(t)) - 1]), 4)]
                       for a, b in zip(edges[::2], edges[1::2])]
    ema = {
        "fs_hz": float(sweep.fs_hz), "factor": int(k), "t0_s": float(sweep.t0_s),
        "dt_s": float(k / sweep.fs_hz), "n": int(len(keep)),
        "coils": [{"role": r, "name": n} for r, n in zip(sweep.roles, sweep.coil_names)],
        "x_mm": [rounded(pos[keep, c, 0], 2) for c in range(pos.shape[1])],
        "y_mm": [rounded(pos[keep, c, 1], 2) for c in range(pos.shape[1])],
    }
    rig = {"dev_mm": rounded(dev[keep], 3), "tolerance_mm": float(tol), "masked_s": masked_runs}
    par = {"names": list(tracks), "units": [units[p] for p in tracks],
           "values": [rounded(x[keep], decimals_for(x)) for x in tracks.values()]}
    return ema, rig, par


def _segments_part(seg: dict | None):
    if seg is None:
        return []
    n = len(np.atleast_1d(seg.get("start_s", [])))
    col = lambda k, d: seg.get(k) if seg.get(k) is not None else [d] * n  # noqa: E731
    starts, ends = np.atleast_1d(seg["start_s"]), np.atleast_1d(seg["end_s"])
    return [{"s": round(float(starts[i]), 4), "e": round(float(ends[i]), 4),
             "phone": str(col("phone", "")[i]), "viseme": str(col("viseme", "")[i]),
             "kind": str(col("kind", "")[i]),
             "syllable": int(np.atleast_1d(col("syllable", 0))[i])} for i in range(n)]


def _targets_part(tg: dict | None):
    if tg is None:
        return []
    roles = tg.get("role") or []
    out = []
    for i in range(len(roles)):
        row = {"role": str(roles[i]), "viseme": str((tg.get("viseme") or [""] * len(roles))[i]),
               "phone": str((tg.get("phone") or [""] * len(roles))[i]),
               "seg_s": [round(float(np.atleast_1d(tg["seg_start_s"])[i]), 4),
                         round(float(np.atleast_1d(tg["seg_end_s"])[i]), 4)]
               if "seg_start_s" in tg else None, "time_s": {}, "value": {}}
        for p in PARAMETERS:
            tt = np.atleast_1d(tg.get(f"time_{p}", []))
            vv = np.atleast_1d(tg.get(f"value_{p}", []))
            if i < len(tt) and np.isfinite(tt[i]):
                row["time_s"][p] = round(float(tt[i]), 4)
                row["value"][p] = float(vv[i]) if i < len(vv) and np.isfinite(vv[i]) else None
        out.append(row)
    return out


def video_part(video: str | None, lw: dict | None, t_range, fps: float, offset_s: float,
               cell_w_max: int = CELL_MAX_W_PX) -> tuple[dict | None, str]:
    """The frames covering ``t_range`` (s, EMA time) as an atlas, with the lip corners.
    ``(part, note)``; part None (and note why) when there is no video to show."""
    import cv2

    from pipeline.reporting.qa import read_frames

    if not video:
        return None, "no video listed for this sweep"
    if not Path(video).is_file():
        return None, f"video {video} not found"
    if lw is not None:
        fps = float(lw["attrs"].get("fps", fps))
        offset_s = float(lw["attrs"].get("offset_s", offset_s))
    cap = cv2.VideoCapture(str(video))
    try:
        n_video = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
    finally:
        cap.release()
    t0, t1 = t_range
    first = max(0, int(math.floor((t0 - offset_s) * fps)))
    last = int(math.ceil((t1 - offset_s) * fps))
    if n_video > 0:
        last = min(last, n_video - 1)
    if last < first:
        return None, f"video {Path(video).name}: no frame inside the sweep"
    frames = read_frames(str(video), range(first, last + 1))
    idx = [k for k in range(first, last + 1) if k in frames]
    if not idx:
        return None, f"video {Path(video).name}: no frame could be read"
    h, w = frames[idx[0]].shape[:2]
    corners = None
    if lw is not None and "corners_px" in lw:
        c = np.asarray(lw["corners_px"], dtype=float).reshape(-1, 2, 2)
        corners = np.full((len(idx), 2, 2), np.nan)
        for j, k in enumerate(idx):
            if k < len(c):
                corners[j] = c[k]
    box = mouth_box(corners, w, h)
    jpg, cols, cw, ch, scale = frame_atlas([frames[k] for k in idx], box, cell_w_max)
    cell_corners = None
    width = None
    if corners is not None:
        cc = (corners - np.array(box[:2], float)) * scale
        cell_corners = [None if not np.isfinite(q).all() else rounded(q.reshape(-1), 1)
                        for q in cc]
        wp = np.asarray(lw.get("width_px", []), dtype=float)
        width = rounded([wp[k] if k < len(wp) else np.nan for k in idx], 2)
    return {
        "atlas": "data:image/jpeg;base64," + base64.b64encode(jpg).decode("ascii"),
        "cols": cols, "cell": [cw, ch], "first_frame": idx[0], "n": len(idx),
        "frame_t_s": [round(offset_s + k / fps, 5) for k in idx], "fps": fps,
        "box_px": list(box), "frame_px": [w, h], "corners": cell_corners, "width_px": width,
        "method": (lw or {}).get("attrs", {}).get("method", ""),
        "file": Path(video).name, "atlas_bytes": len(jpg),
    }, ""


def sweep_doc(derived_spk, row: dict, video_opts: dict | None = None) -> dict:
    """Everything the viewer shows of one sweep (row: the session sheet's row)."""
    video_opts = video_opts or {}
    sweep_id = row["sweep"]
    stages = _read_stages(Path(derived_spk), sweep_id)
    st = sweep_status(stages)
    sweep, hc_status = stages["headcorrect"]
    lw = stages["lipwidth"][0]
    seg = stages["segments"][0]
    params = stages["parameters"][0]
    tg = stages["targets"][0]
    notes = []
    if st["lipwidth"]:
        notes.append(f"lip width: {st['lipwidth']}")
    for w in (lw or {}).get("attrs", {}).get("warnings") or []:
        notes.append(f"lip width: {w}")
    doc = {"name": sweep_id, "pattern": row.get("pattern") or
           ((tg or seg or {}).get("attrs", {}).get("pattern", "")), "kind": row.get("kind", ""),
           "utterance": utterance_of(row, seg), **st, "notes": notes,
           "ema": None, "rigidity": None, "parameters": None,
           "segments": _segments_part(seg), "targets": _targets_part(tg), "video": None}
    if sweep is not None:
        doc["ema"], doc["rigidity"], doc["parameters"] = _ema_part(
            sweep, hc_status.get("qc") or {}, params)
        t_range = (float(sweep.t0_s), float(sweep.t0_s + sweep.duration_s))
    elif lw is not None and len(np.atleast_1d(lw.get("frame_t_s", []))):
        ft = np.asarray(lw["frame_t_s"], dtype=float)
        t_range = (float(ft[0]), float(ft[-1]))
    else:
        t_range = None
    if t_range is not None and (sweep is not None or lw is not None):
        try:
            doc["video"], note = video_part(row.get("video"), lw, t_range,
                                            float(video_opts.get("fps", 25.0)),
                                            float(video_opts.get("offset_s", 0.0)))
        except Exception as e:  # an unreadable video must not cost the sweep its page
            log.warning("sweep %s: video: %s", sweep_id, e)
            doc["video"], note = None, f"video unreadable: {type(e).__name__}: {e}"
        if note:
            doc["notes"].append(note)
    elif sweep is None:
        doc["notes"].append("no head-corrected sweep: nothing to draw")
    return doc


def index_entry(doc: dict, data_file: str) -> dict:
    """The page's row of one sweep (the page holds only these; data loads on demand)."""
    ema = doc.get("ema") or {}
    return {"name": doc["name"], "pattern": doc["pattern"], "kind": doc["kind"],
            "utterance": doc["utterance"], "status": doc["status"], "stage": doc["stage"],
            "reason": doc["reason"], "lipwidth": doc["lipwidth"],
            "duration_s": round(ema.get("n", 0) * ema.get("dt_s", 0.0), 3),
            "video": doc.get("video") is not None, "file": data_file}


# ---------------------------------------------------------------------------------------------
# files


def _json(obj) -> str:
    """Compact JSON safe inside a <script> element."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")


def data_script(doc: dict) -> str:
    return f"MassyViewer.receive({_json(doc['name'])},{_json(doc)});\n"


def page_html(speaker: str, index: list[dict]) -> str:
    """The viewer page, one file: the index, the script and the style inline (each further
    file is a request the page would wait for before its first sweep)."""
    import html

    order = {p: i for i, p in enumerate(PATTERN_IDS)}
    meta = {"speaker": speaker, "sweeps": index, "pattern_order": sorted(
        {e["pattern"] for e in index if e["pattern"]}, key=lambda p: (order.get(p, 1e9), p)),
        "parameters": list(PARAMETERS)}
    parts = {name: (STATIC / name).read_text(encoding="utf-8")
             for name in ("page.html", "viewer.css", "viewer.js")}
    for name in ("viewer.css", "viewer.js"):  # inlined: no request before the first sweep
        if "</" + ("style" if name.endswith("css") else "script") in parts[name].lower():
            raise ValueError(f"{STATIC / name} would end its own element when inlined")
    return (parts["page.html"].replace("{{css}}", parts["viewer.css"])
            .replace("{{js}}", parts["viewer.js"])
            .replace("{{speaker}}", html.escape(speaker))
            .replace("{{index_json}}", _json(meta)))


def sources_signature(derived_spk, row: dict, video_opts: dict | None) -> list:
    """What a sweep's data file is made from, as (name, size, mtime_ns) of each per-sweep
    output and of the video, plus the video options: a data file whose signature is unchanged
    is kept as it is."""
    sig = []
    paths = [Path(derived_spk) / st / f"{row['sweep']}.h5" for st in STAGES]
    if row.get("video"):
        paths.append(Path(row["video"]))
    for p in paths:
        try:
            st = p.stat()
            sig.append([str(p), st.st_size, st.st_mtime_ns])
        except OSError:
            sig.append([str(p), None, None])
    return sig + [json.dumps(video_opts or {}, sort_keys=True)]


#: The viewer's record of what each data file was made from (``data/sources.json``).
SOURCES = "sources.json"


def write_viewer(out_dir, speaker: str, derived_spk, rows: list[dict],
                 video_opts: dict | None = None, threads: int = 1,
                 code_version: str = "") -> dict:
    """Write the viewer of one speaker into ``out_dir``: ``index.html`` (script and style
    inline) and ``data/<sweep>.js`` per sweep of the sheet ``rows``. Returns a summary
    (counts, bytes, how many data files were rebuilt).

    Incremental: ``data/sources.json`` records each data file's signature
    (``sources_signature``) and the code version; a sweep whose signature and code are
    unchanged keeps its file (one changed sweep re-runs this job, but only that sweep is
    read and its video decoded again). Data files of sweeps no longer in the sheet are
    removed. A sweep whose data cannot be gathered still gets a data file saying why (the
    page shows it as rejected)."""
    from concurrent.futures import ThreadPoolExecutor

    from pipeline.atomic import write_json, write_text

    out = Path(out_dir)
    data = out / "data"
    data.mkdir(parents=True, exist_ok=True)
    try:
        old = json.loads((data / SOURCES).read_text(encoding="utf-8"))
        if old.get("code_version") != code_version or not code_version:
            old = {}
    except (OSError, ValueError):
        old = {}
    old_sweeps = old.get("sweeps", {}) if isinstance(old, dict) else {}

    def one(row):
        rel = f"data/{row['sweep']}.js"
        sig = sources_signature(derived_spk, row, video_opts)
        prev = old_sweeps.get(row["sweep"])
        if prev and prev.get("signature") == sig and (out / rel).is_file():
            return prev["entry"], prev["bytes"], sig, False
        try:
            doc = sweep_doc(derived_spk, row, video_opts)
        except Exception as e:  # a bug in one sweep's data must not hide the other sweeps
            log.exception("sweep %s", row["sweep"])
            doc = {"name": row["sweep"], "pattern": row.get("pattern", ""),
                   "kind": row.get("kind", ""), "utterance": row.get("phones") or "",
                   "status": "rejected", "stage": "viewer",
                   "reason": f"viewer could not read the sweep: {type(e).__name__}: {e}",
                   "lipwidth": "", "notes": [], "ema": None, "rigidity": None,
                   "parameters": None, "segments": [], "targets": [], "video": None}
        text = data_script(doc)
        write_text(out / rel, text)
        return index_entry(doc, rel), len(text.encode("utf-8")), sig, True

    if threads > 1 and len(rows) > 1:
        with ThreadPoolExecutor(max_workers=threads) as ex:
            results = list(ex.map(one, rows))
    else:
        results = [one(r) for r in rows]
    keep = {f"{r['sweep']}.js" for r in rows}
    for f in data.glob("*.js"):
        if f.name not in keep:
            f.unlink()
    write_json(data / SOURCES, {"code_version": code_version, "sweeps": {
        r["sweep"]: {"signature": sig, "entry": entry, "bytes": n}
        for r, (entry, n, sig, _) in zip(rows, results)}})
    index = [r[0] for r in results]
    page = page_html(speaker, index)
    write_text(out / "index.html", page)
    sizes = [r[1] for r in results]
    return {"speaker": speaker, "n_sweeps": len(index),
            "n_rejected": sum(e["status"] == "rejected" for e in index),
            "n_video": sum(e["video"] for e in index), "page_bytes": len(page.encode()),
            "data_bytes_total": int(sum(sizes)), "data_bytes_max": int(max(sizes or [0])),
            "n_rebuilt": sum(r[3] for r in results)}
