"""QA figure of one CVCVCVCV pattern: does a lab trust this sweep? (docs/REPORT.md)

One PNG per pattern, about 1600 x 1000 px, with fixed axes so that patterns compare at a glance:

- midsagittal coil traces after head correction (x anterior, y superior, mm, upper incisor at
  the origin); limits from the normalisation file's ``coil_limits_mm`` when it has one, else
  :data:`COIL_LIMITS_MM`;
- the six parameters over time, normalised with the corpus normalisation when it is available
  (fixed limits from ``inventory.PARAM_RANGE``), raw otherwise; segments shaded and labelled,
  the chosen target frames marked;
- the rigidity QC of the references: nose-incisor distance minus its median, tolerance lines,
  masked samples;
- lip width over time with thumbnails of the video at the target frames;
- the stage statuses, rejections and warnings of the sweep, and the other sweeps of the pattern.

Loading (:func:`load_sweep_qa`) tolerates every kind of missing or rejected input; drawing
(:func:`render_pattern_qa`) draws what exists and says what is missing.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.inventory import PARAM_RANGE, PARAMETERS
from pipeline.reporting.canvas import DPI, Canvas, Panel, _font, legend, nice_ticks

log = logging.getLogger("pipeline.reporting.qa")

#: Default coil plot limits, mm, head frame: ((x_min, x_max), (y_min, y_max)). Wide enough for
#: the nose root above the incisor and the tongue dorsum behind it on an adult speaker.
COIL_LIMITS_MM = ((-75.0, 35.0), (-55.0, 55.0))
#: Default tolerance line when the head-correction QC does not record its own, mm.
DEFAULT_RIGIDITY_TOLERANCE_MM = 1.0
#: Rigidity axis half-height, mm: fixed so that sweeps compare; larger deviations are clipped.
RIGIDITY_YLIM_MM = 3.0
#: Figure size in inches at :data:`DPI`: 1600 x 1000 px.
FIGSIZE_IN = (16.0, 10.0)
STAGES = ("headcorrect", "lipwidth", "segments", "parameters", "targets")
#: Head-correction QC scalars in the text panel (the rest are in the sweep's /qc group).
QC_SHOWN = ("n_masked_rigidity", "rigidity_dev_p95_mm", "rigidity_dev_max_mm", "gaps_filled",
            "gaps_left", "gap_samples_left", "n_invalid_samples", "reference_angle_deg")
#: The text panel's monospace line width and height at 7 pt in its 400 px column.
TEXT_WIDTH_CHARS = 64
TEXT_MAX_LINES = 30
#: Fixed panel boxes (x0, y0, w, h), px from the top left of the 1600 x 1000 figure: every
#: pattern's figure has the same layout, and no layout engine runs.
LAYOUT_PX = {
    "coils": (72, 90, 390, 440),
    "text": (72, 640, 440, 350),
    "parameters": (545, 80, 510, 855),
    "rigidity": (1130, 70, 454, 190),
    "lipwidth": (1130, 345, 454, 190),
    "thumbnails": (1130, 650, 454, 330),
}
PARAM_GAP_PX = 30

ROLE_COLOURS = {
    "nose": "#7f7f7f", "upper_incisor": "#000000", "upper_lip": "#d62728",
    "lower_lip": "#ff7f0e", "jaw": "#8c564b", "tongue_tip": "#2ca02c",
    "tongue_blade": "#17becf", "tongue_dorsum": "#1f77b4",
}
KIND_COLOURS = {"C": "#fdd0a2", "V": "#c6dbef", "pause": "#eeeeee", "other": "#f7f7f7"}


@dataclass
class SweepQA:
    """Everything the QA figure needs of one sweep; ``None`` where an input is absent."""

    name: str
    status: dict = field(default_factory=dict)  # stage -> read_status dict (or a stand-in)
    sweep: object = None  # head-corrected pipeline.sweep.Sweep
    qc: dict = field(default_factory=dict)
    parameters: dict | None = None
    segments: dict | None = None
    targets: dict | None = None
    lipwidth: dict | None = None
    video: str = ""

    @property
    def usable(self) -> bool:
        """Head correction, parameters, segments and targets all ok (lip width optional)."""
        return all(self.status.get(s, {}).get("status") == "ok"
                   for s in ("headcorrect", "segments", "parameters", "targets"))

    def problems(self) -> list[str]:
        """One line per stage that is not ok, first the rejecting stage."""
        out = []
        seen = set()
        for s in STAGES:
            st = self.status.get(s)
            if st is None or st.get("status") == "ok":
                continue
            reason = st.get("reason", "")
            if reason in seen:  # a passed-on rejection repeats the first one
                continue
            seen.add(reason)
            out.append(f"{s}: {st.get('status')} - {reason}")
        return out


# ---------------------------------------------------------------------------------------------
# loading


def _absent(path, stage: str) -> dict | None:
    if not path or not Path(path).is_file():
        return {"status": "absent", "stage": stage, "reason": f"no file {path}"}
    return None


def _stage(path, stage: str, into: SweepQA) -> dict | None:
    """The stage's data, status into ``into``; the status comes with the data (one open)."""
    from pipeline.errors import PipelineError
    from pipeline.sweep import read_stage_h5

    st = _absent(path, stage)
    if st is not None:
        into.status[stage] = st
        return None
    try:
        data, st = read_stage_h5(path)
    except (PipelineError, OSError, KeyError, ValueError) as e:
        into.status[stage] = {"status": "unreadable", "stage": stage, "reason": str(e)}
        return None
    into.status[stage] = st
    return data


def load_sweep_qa(name: str, headcorrect=None, parameters=None, segments=None, targets=None,
                  lipwidth=None, video: str = "") -> SweepQA:
    """Read the per-sweep outputs of one sweep; any of them may be missing or rejected."""
    from pipeline.errors import PipelineError
    from pipeline.sweep import read_sweep

    q = SweepQA(name=name, video=video or "")
    st = _absent(headcorrect, "headcorrect")
    if st is None:
        try:
            q.sweep, st = read_sweep(headcorrect)
            q.qc = st.pop("qc", {}) or {}
        except (PipelineError, OSError, KeyError, ValueError) as e:
            st = {"status": "unreadable", "stage": "headcorrect", "reason": str(e)}
    q.status["headcorrect"] = st
    q.lipwidth = _stage(lipwidth, "lipwidth", q)
    q.segments = _stage(segments, "segments", q)
    q.parameters = _stage(parameters, "parameters", q)
    q.targets = _stage(targets, "targets", q)
    return q


def choose_sweep(sweeps: list[SweepQA]) -> int | None:
    """Index of the first usable sweep (the pattern database takes the first valid too)."""
    for i, s in enumerate(sweeps):
        if s.usable:
            return i
    return None


# ---------------------------------------------------------------------------------------------
# normalisation: the normalise stage's own reader and mapping


def load_normalisation_doc(path) -> dict | None:
    """The normalisation as the normalise stage loads it; None when absent or unreadable (a
    bad file must not kill the QA plot: the parameters are then drawn raw)."""
    if not path or not Path(path).is_file():
        return None
    from pipeline.errors import PipelineError
    from pipeline.normalise import load_normalisation

    try:
        return load_normalisation(path)
    except (PipelineError, OSError, ValueError, KeyError, TypeError) as e:
        log.warning("%s: could not load normalisation: %s", path, e)
        return None


def normalise_values(param: str, raw, norm: dict | None):
    """Raw values of ``param`` in normalised units, or None when no mapping is known."""
    if norm is None:
        return None
    from pipeline.normalise import normalise

    x = np.asarray(raw, dtype=float)
    try:
        out = np.asarray(normalise(param, x, norm), dtype=float)
    except (KeyError, ValueError, TypeError) as e:  # a parameter the file lacks: draw raw
        log.debug("normalise(%s) failed: %s", param, e)
        return None
    # an unusable mapping gives all NaN: then the raw values are the better picture
    return out if (np.isfinite(out).any() or not np.isfinite(x).any()) else None


def coil_limits(norm: dict | None):
    """Coil plot limits: the normalisation file's ``coil_limits_mm`` or the defaults."""
    if isinstance(norm, dict):
        lim = norm.get("coil_limits_mm")
        try:
            (x0, x1), (y0, y1) = lim
            return (float(x0), float(x1)), (float(y0), float(y1))
        except (TypeError, ValueError):
            pass
    return COIL_LIMITS_MM


# ---------------------------------------------------------------------------------------------
# pure helpers


def rigidity_deviation_mm(sweep, qc: dict | None = None):
    """``(t_s, deviation_mm, masked, tolerance_mm)`` of the nose-incisor distance.

    Taken from the head-correction QC when it stores a per-sample deviation, else recomputed
    from the corrected reference coils (a rigid transform keeps their distance).
    """
    qc = qc or {}
    t = sweep.t_s
    tol = DEFAULT_RIGIDITY_TOLERANCE_MM
    for k in ("rigidity_tolerance_mm", "tolerance_mm"):
        if isinstance(qc.get(k), (int, float)) and np.isfinite(qc[k]):
            tol = float(qc[k])
    dev = None
    for k, v in qc.items():
        if isinstance(v, np.ndarray) and v.ndim == 1 and len(v) == len(t) and v.dtype.kind == "f" \
                and any(w in k.lower() for w in ("dev", "rigid")):
            dev = v.astype(float)
            break
    masked = np.zeros(len(t), dtype=bool)
    for k, v in qc.items():
        if isinstance(v, np.ndarray) and v.ndim == 1 and len(v) == len(t) and v.dtype.kind in "bu" \
                and "mask" in k.lower():
            masked |= v.astype(bool)
    if sweep.has_role("nose") and sweep.has_role("upper_incisor"):
        i_n, i_u = sweep.index("nose"), sweep.index("upper_incisor")
        masked |= ~(sweep.valid[:, i_n] & sweep.valid[:, i_u])
        if dev is None:
            d = np.hypot(*(sweep.pos_mm[:, i_n] - sweep.pos_mm[:, i_u]).T)
            med = np.nanmedian(d) if np.isfinite(d).any() else np.nan
            dev = d - med
    if dev is None:
        dev = np.full(len(t), np.nan)
    return t, dev, masked, tol


def frame_index(t_s, fps: float, offset_s: float) -> np.ndarray:
    """Video frame index of EMA time ``t_s``: frame k is shown at ``offset_s + k / fps``."""
    return np.rint((np.asarray(t_s, dtype=float) - offset_s) * fps).astype(int)


def read_frames(video: str, indices) -> dict:
    """``{index: BGR image}`` of the requested frames (sequential read: exact for any codec)."""
    import cv2

    want = sorted({int(i) for i in indices if i >= 0})
    out = {}
    if not want or not video or not Path(video).is_file():
        return out
    cap = cv2.VideoCapture(str(video))
    try:
        if not cap.isOpened():
            return out
        k = 0
        last = want[-1]
        targets = set(want)
        while k <= last:
            ok = cap.grab()
            if not ok:
                break
            if k in targets:
                ok, img = cap.retrieve()
                if ok:
                    out[k] = img
            k += 1
    finally:
        cap.release()
    return out


def mouth_crop(img, corners_px=None, scale: float = 1.8):
    """Crop around the mouth (corner midpoint, ``scale`` x corner distance wide) as RGB."""
    h, w = img.shape[:2]
    rgb = img[:, :, ::-1] if img.ndim == 3 else img
    if corners_px is None or not np.isfinite(corners_px).all():
        return rgb
    c = np.asarray(corners_px, float).reshape(2, 2)
    mid = c.mean(axis=0)
    half = max(12.0, scale * np.hypot(*(c[1] - c[0])) / 2)
    x0, x1 = int(max(0, mid[0] - half)), int(min(w, mid[0] + half))
    y0, y1 = int(max(0, mid[1] - 0.75 * half)), int(min(h, mid[1] + 0.75 * half))
    if x1 - x0 < 4 or y1 - y0 < 4:
        return rgb
    return rgb[y0:y1, x0:x1]


def _attrs_of(data: dict | None) -> dict:
    return (data or {}).get("attrs", {}) or {}


def _arr(data: dict | None, key: str):
    if not data or key not in data:
        return None
    return data[key]


# ---------------------------------------------------------------------------------------------
# drawing


def _kind_rgba(kind: str):
    from matplotlib.colors import to_rgba

    return to_rgba(KIND_COLOURS[kind], 0.9 if kind in ("C", "V") else 0.6)


def _shade_segments(p: Panel, seg: dict | None, label: bool = False):
    """Segments as one band collection, phones written above (the target syllable bold)."""
    if not seg:
        return
    starts = np.asarray(seg.get("start_s", []), float)
    ends = np.asarray(seg.get("end_s", []), float)
    kinds = list(seg.get("kind", [""] * len(starts)))
    phones = list(seg.get("phone", [""] * len(starts)))
    syl = np.asarray(seg.get("syllable", np.zeros(len(starts))), int)
    n = min(len(starts), len(ends))
    cols = [_kind_rgba(kinds[i] if i < len(kinds) and kinds[i] in KIND_COLOURS else "other")
            for i in range(n)]
    p.spans(starts[:n], ends[:n], cols, zorder=0.2)
    if label:
        for i in range(min(n, len(phones))):
            mid = (starts[i] + ends[i]) / 2
            if not p.xlim[0] <= mid <= p.xlim[1]:
                continue
            bold = bool(i < len(syl) and syl[i] > 0)
            p.cv.text(p.px(mid, 0)[0], p.y0 - 2, phones[i] or kinds[i], 8.0, anchor="md",
                      bold=bold)


def _mark_targets(p: Panel, times, values, roles):
    """Target frames as dashed lines and circled values: one collection and one line per role."""
    times = np.asarray(times, float)
    values = np.asarray(values, float)
    roles = np.asarray(list(roles) + [""] * max(0, len(times) - len(roles)))[:len(times)]
    for role, col in (("C", "#c00"), ("V", "#06c")):
        sel = (roles == role) if role == "C" else (roles != "C")
        sel &= np.isfinite(times)
        if not sel.any():
            continue
        p.vlines(times[sel], colors=col, linewidths=0.7, linestyles="--", zorder=1.5)
        ok = sel & np.isfinite(values)
        if ok.any():
            p.markers(times[ok], values[ok], "o", ms=4, mfc="none", mec=col, mew=1.2, zorder=3)


def _target_rows(targets: dict | None) -> int:
    if not targets:
        return 0
    for k in ("role", "viseme", "seg_start_s"):
        if k in targets:
            return len(targets[k])
    return 0


def _equal_box(box, limits):
    """The largest box inside ``box`` with equal x and y scale for ``limits``, centred."""
    x0, y0, w, h = box
    (a, b), (c, d) = limits
    s = min(w / (b - a), h / (d - c))
    return x0 + (w - s * (b - a)) / 2, y0 + (h - s * (d - c)) / 2, s * (b - a), s * (d - c)


def _draw_coils(cv: Canvas, box, q: SweepQA | None, limits, marks_t=()):
    (x0, x1), (y0, y1) = limits
    p = Panel(cv, _equal_box(box, limits), (x0, x1), (y0, y1))
    tx, ty = nice_ticks(x0, x1, 7), nice_ticks(y0, y1, 7)
    p.frame(tx, ty, grid="xy", size_pt=8.0)
    p.xlabel("x anterior (mm)", 9.0, offset_px=21)
    p.ylabel("y superior (mm)", 9.0, offset_px=42)
    p.title("coils after head correction (midsagittal)", 10.0)
    if q is None or q.sweep is None:
        p.text_frac(0.5, 0.5, "no head-corrected sweep", colour="#b00", anchor="mm", size_pt=10)
        return
    s = q.sweep
    clipped = False
    segs, cols = [], []
    for c, role in enumerate(s.roles):
        xy = np.where(s.valid[:, c, None], s.pos_mm[:, c], np.nan)
        if not np.isfinite(xy).any():
            continue
        col = ROLE_COLOURS.get(role, "#9467bd")
        segs.append(xy)
        cols.append(col)
        m = np.nanmedian(xy, axis=0)
        p.markers([m[0]], [m[1]], "o", ms=3, color=col, zorder=3)
        mx, my = p.px(*m)
        cv.text(mx + 4, my - 4, role.replace("_", " "), 7.0, colour=col, anchor="ls")
        if (np.nanmin(xy[:, 0]) < x0 or np.nanmax(xy[:, 0]) > x1 or np.nanmin(xy[:, 1]) < y0
                or np.nanmax(xy[:, 1]) > y1):
            clipped = True
    if segs:  # NaN (invalid samples) breaks a trace, as in a plain line
        p.segments(segs, colors=cols, linewidths=0.6, alpha=0.8, zorder=2)
    if len(marks_t):
        idx = np.clip(np.rint((np.asarray(marks_t) - s.t0_s) * s.fs_hz).astype(int), 0,
                      s.n_samples - 1)
        keep = [c for c, role in enumerate(s.roles) if role not in ("nose", "upper_incisor")]
        pts = s.pos_mm[idx][:, keep].reshape(-1, 2)
        p.markers(pts[:, 0], pts[:, 1], "x", ms=4, color="k", mew=0.8, zorder=4)
    if clipped:
        p.text_frac(0.01, 0.01, "some coil positions outside the fixed limits", size_pt=7,
                    colour="#b00", anchor="ld")


def _draw_parameters(cv: Canvas, boxes, q: SweepQA | None, norm: dict | None, xlim):
    """Six parameter rows; returns the list of notes (raw vs normalised per parameter)."""
    notes = []
    p = q.parameters if q else None
    t = np.asarray(p["t_s"], float) if p and "t_s" in p else None
    n_tg = _target_rows(q.targets if q else None)
    xt = nice_ticks(*xlim, 7)
    for k, (box, param) in enumerate(zip(boxes, PARAMETERS)):
        y = None if p is None else _arr(p, param)
        if t is None or y is None:
            pn = Panel(cv, box, xlim, PARAM_RANGE[param])
            _shade_segments(pn, q.segments if q else None, label=(k == 0))
            lo, hi = PARAM_RANGE[param]
            pn.frame(xt, [lo, (lo + hi) / 2, hi], xlabels=(k == len(boxes) - 1), grid="y")
            pn.ylabel(param, 8.0)
            pn.text_frac(0.5, 0.5, f"{param}: no data", colour="#b00", anchor="mm")
            continue
        y = np.asarray(y, float)
        valid = _arr(p, f"valid_{param}")
        if valid is not None and len(valid) == len(y):
            y = np.where(np.asarray(valid).astype(bool), y, np.nan)
        yn = normalise_values(param, y, norm)
        normalised = yn is not None and np.shape(yn) == np.shape(y)
        shown = yn if normalised else y
        if normalised:
            lo, hi = PARAM_RANGE[param]
            pad = 0.1 * (hi - lo)
            ylim = (lo - pad, hi + pad)
            yt = [lo, (lo + hi) / 2, hi]  # few fixed ticks: comparable across patterns
        else:
            fin = shown[np.isfinite(shown)]
            lo, hi = (float(fin.min()), float(fin.max())) if fin.size else (0.0, 1.0)
            pad = max(0.05 * (hi - lo), 1e-6)
            ylim = (lo - pad, hi + pad)
            yt = nice_ticks(*ylim, 4)
            notes.append(f"{param} raw (no normalisation)")
        pn = Panel(cv, box, xlim, ylim)
        _shade_segments(pn, q.segments if q else None, label=(k == 0))
        pn.frame(xt, yt, xlabels=(k == len(boxes) - 1), grid="y")
        if normalised:
            pn.hline(0, color="#999", lw=0.4, zorder=1)
            pn.ylabel(param, 8.0)
        else:
            pn.ylabel(f"{param} (raw)", 8.0, colour="#a60")
        pn.line(t, shown, lw=0.9, color="#333", zorder=2)
        if n_tg and f"time_{param}" in q.targets:
            tt = np.asarray(q.targets[f"time_{param}"], float)
            vv = np.asarray(q.targets.get(f"value_{param}", np.full(n_tg, np.nan)), float)
            if normalised:
                vn = normalise_values(param, vv, norm)
                vv = vn if vn is not None else vv
            _mark_targets(pn, tt, vv, q.targets.get("role", [""] * n_tg))
    last = boxes[-1]
    cv.text(last[0] + last[2] / 2, last[1] + last[3] + 20, "time (s, EMA time base)", 10.0,
            anchor="ma")
    return notes


def _runs(mask):
    """(start, end) index pairs of the True runs of ``mask`` (end exclusive)."""
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def _draw_rigidity(cv: Canvas, box, q: SweepQA | None, xlim):
    p = Panel(cv, box, xlim, (-RIGIDITY_YLIM_MM, RIGIDITY_YLIM_MM))
    p.frame(nice_ticks(*xlim, 7), [-RIGIDITY_YLIM_MM, -1, 0, 1, RIGIDITY_YLIM_MM])
    p.title("rigidity of the references: nose-incisor distance - median", 9.0)
    p.ylabel("mm", 8.0, offset_px=26)
    if q is None or q.sweep is None:
        p.text_frac(0.5, 0.5, "no head-corrected sweep", colour="#b00", anchor="mm")
        return None
    t, dev, masked, tol = rigidity_deviation_mm(q.sweep, q.qc)
    if masked.any():  # step="mid": each masked sample covers half a sample either side
        a, b = _runs(masked)
        half = 0.5 / q.sweep.fs_hz
        p.spans(t[a] - half, t[b - 1] + half, [(1.0, 0.6, 0.6, 0.4)] * len(a), zorder=0.3)
    p.line(t, np.clip(dev, -RIGIDITY_YLIM_MM, RIGIDITY_YLIM_MM), lw=0.8, color="#333", zorder=2)
    p.segments([((xlim[0], s), (xlim[1], s)) for s in (-tol, tol)], colors="#c00",
               linewidths=0.8, linestyles="--", zorder=2)
    n_over = int(np.sum(np.abs(dev) > tol))
    mx = float(np.nanmax(np.abs(dev))) if np.isfinite(dev).any() else np.nan
    p.text_frac(0.01, 0.97, f"tolerance +-{tol:g} mm; max |dev| {mx:.2f} mm; beyond {n_over}; "
                f"masked {int(masked.sum())} of {len(t)}", size_pt=7.0, anchor="la")
    return n_over


def _draw_lipwidth(cv: Canvas, box, q: SweepQA | None, xlim):
    lw = q.lipwidth if q else None
    t = np.asarray(lw.get("frame_t_s", []), float) if lw is not None else np.array([])
    w = np.asarray(lw.get("width_px", []), float) if lw is not None else np.array([])
    fin = w[np.isfinite(w)] if len(t) == len(w) else np.array([])
    if fin.size:
        lo, hi = np.percentile(fin, [0, 100])
        pad = max(2.0, 0.15 * (hi - lo))
        ylim = (lo - pad, hi + pad)
    else:
        ylim = (0.0, 1.0)
    p = Panel(cv, box, xlim, ylim)
    p.title("lip width (video)", 9.0)
    p.ylabel("px", 8.0, offset_px=26)
    if lw is None:
        p.frame(nice_ticks(*xlim, 7), [])
        st = (q.status.get("lipwidth", {}) if q else {})
        msg = _wrap([f"no lip width: {st.get('status', 'absent')}",
                     str(st.get("reason", ""))], 60)[:6]
        cx, cy = p.frac(0.5, 0.5)
        for i, ln in enumerate(msg):
            cv.text(cx, cy + (i - (len(msg) - 1) / 2) * 13, ln, 8.0, colour="#a60", anchor="mm")
        return
    p.frame(nice_ticks(*xlim, 7), nice_ticks(*ylim, 7))
    _shade_segments(p, q.segments)
    if len(t) != len(w) or not len(t):
        p.text_frac(0.5, 0.5, "lip width file has no frames", anchor="mm")
        return
    valid = np.asarray(lw.get("valid", np.ones(len(t))), bool)
    raw = lw.get("width_raw_px")
    legend_entries = []
    if raw is not None and len(raw) == len(t):
        p.line(t, raw, lw=0.5, color="#bbb", zorder=1.8)
        legend_entries.append(("raw", {"lw": 0.5, "color": "#bbb"}))
    p.line(t, np.where(valid, w, np.nan), lw=1.0, color="#333", zorder=2)
    legend_entries.append(("smoothed", {"lw": 1.0, "color": "#333"}))
    if (~valid).any():
        p.markers(t[~valid], w[~valid], ".", ms=3, color="#c00", zorder=3)
        legend_entries.append(("invalid", {"marker": ".", "ms": 3, "color": "#c00"}))
    neutral = _attrs_of(lw).get("neutral_width_px")
    if isinstance(neutral, (int, float)) and np.isfinite(neutral):
        p.hline(neutral, color="#999", lw=0.6, ls=":", zorder=1.5)
    if q.targets and "time_LipW" in q.targets:
        tt = np.asarray(q.targets["time_LipW"], float)
        _mark_targets(p, tt, np.full(len(tt), np.nan), q.targets.get("role", []))
    legend(p, legend_entries)


def _thumbnails(q: SweepQA | None, max_n: int = 8):
    """[(label, RGB image)] of the video at the LipW target frames (or the V/C segment mids)."""
    if q is None or q.lipwidth is None or q.targets is None:
        return [], "no thumbnails: no lip width or no targets"
    video = q.video
    if not video or not Path(video).is_file():
        return [], f"no thumbnails: video {video or '(none)'} not found"
    a = _attrs_of(q.lipwidth)
    fps, off = a.get("fps"), a.get("offset_s", 0.0)
    if not isinstance(fps, (int, float)) or not fps > 0:
        # no attrs: the frame times themselves give the rate and the first frame's time
        ft = np.asarray(q.lipwidth.get("frame_t_s", []), float)
        if len(ft) < 2 or not np.isfinite(ft[:2]).all() or not np.nanmedian(np.diff(ft)) > 0:
            return [], "no thumbnails: lip width file has neither fps nor frame times"
        fps, off = 1.0 / float(np.nanmedian(np.diff(ft))), float(ft[0])
    n = _target_rows(q.targets)
    tt = np.asarray(q.targets.get("time_LipW", np.full(n, np.nan)), float)
    if not np.isfinite(tt).any() and "seg_start_s" in q.targets:
        tt = (np.asarray(q.targets["seg_start_s"], float)
              + np.asarray(q.targets["seg_end_s"], float)) / 2
    roles = list(q.targets.get("role", [""] * n))
    phones = list(q.targets.get("phone", [""] * n))
    keep = [j for j in range(min(n, len(tt))) if np.isfinite(tt[j])][:max_n]
    idx = frame_index(tt[keep], float(fps), float(off or 0.0))
    frames = read_frames(video, idx)
    corners = q.lipwidth.get("corners_px")
    ftimes = np.asarray(q.lipwidth.get("frame_t_s", []), float)
    out = []
    for j, k in zip(keep, idx):
        img = frames.get(int(k))
        if img is None:
            continue
        c = None
        if corners is not None and len(ftimes):
            m = int(np.argmin(np.abs(ftimes - tt[j])))
            c = np.asarray(corners)[m]
        out.append((f"{roles[j]} {phones[j]} {tt[j]:.2f}s #{k}", mouth_crop(img, c)))
    return out, "" if out else "no thumbnails: frames could not be read"


def _mosaic(images, cols: int = 4, cell=(160, 100)):
    """Thumbnails on one white canvas (one imshow instead of one axes each): ``(canvas,
    top-left corners)``; each image scaled to fit ``cell`` (w, h) px keeping its aspect."""
    import cv2

    cw, ch = cell
    rows = (len(images) + cols - 1) // cols
    canvas = np.full((rows * (ch + 14), cols * (cw + 4), 3), 255, np.uint8)
    boxes = []
    for i, im in enumerate(images):
        h, w = im.shape[:2]
        f = min(cw / w, ch / h)
        small = cv2.resize(np.ascontiguousarray(im), (max(1, int(w * f)), max(1, int(h * f))),
                           interpolation=cv2.INTER_AREA)
        if small.ndim == 2:
            small = np.repeat(small[:, :, None], 3, axis=2)
        x0 = (i % cols) * (cw + 4)
        y0 = (i // cols) * (ch + 14) + 12
        canvas[y0:y0 + small.shape[0], x0:x0 + small.shape[1]] = small
        boxes.append((x0, y0 - 12))
    return canvas, boxes


def _status_text(pattern: str, sweeps: list[SweepQA], chosen: int | None, notes: list[str],
                 missing: list[str]) -> str:
    lines = [f"pattern {pattern}"]
    if chosen is None:
        lines.append("NO USABLE SWEEP")
    for i, s in enumerate(sweeps):
        mark = "*" if i == chosen else " "
        state = "ok" if s.usable else "rejected"
        lines.append(f"{mark} {s.name}: {state}")
        for pr in s.problems():
            lines.append("    " + pr[:400])
    q = sweeps[chosen] if chosen is not None else None
    if q is not None:
        a = _attrs_of(q.lipwidth)
        if a:
            lines.append(f"lip width: method {a.get('method', '?')}, fps {a.get('fps', '?')}, "
                         f"offset {a.get('offset_s', '?')} s")
            oc = a.get("offset_check")
            if oc:
                lines.append(f"  offset check: {json.dumps(_rounded(oc), default=str)[:200]}")
            for w in (a.get("warnings") or [])[:4]:
                lines.append(f"  warning: {str(w)[:140]}")
        src = _attrs_of(q.segments).get("source")
        if src:
            lines.append(f"segments: {src}")
        scal = [(k, q.qc[k]) for k in QC_SHOWN if isinstance(q.qc.get(k), (int, float))]
        if scal:
            lines.append("head QC: " + ", ".join(
                f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in scal))
    lines += notes[:6] + missing
    return "\n".join(_wrap(lines))


def _rounded(x, digits: int = 3):
    """Floats in a JSON-able structure rounded to ``digits`` significant digits, for display."""
    if isinstance(x, float):
        return float(f"{x:.{digits}g}")
    if isinstance(x, dict):
        return {k: _rounded(v, digits) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_rounded(v, digits) for v in x]
    return x


def _wrap(lines, width: int = TEXT_WIDTH_CHARS):
    import textwrap

    out = []
    for ln in lines:
        indent = " " * (len(ln) - len(ln.lstrip(" ")) + 2)
        out += textwrap.wrap(ln, width, subsequent_indent=indent, break_long_words=True) or [""]
    return out[:TEXT_MAX_LINES]


def render_pattern_qa(pattern: str, sweeps: list[SweepQA], norm: dict | None, out_png,
                      limits=None, thumbnail=None) -> dict:
    """Draw the QA figure of ``pattern`` into ``out_png`` (written atomically), and its JPEG
    thumbnail into ``thumbnail`` when given.

    Plots the first usable sweep (or the first sweep with anything) and lists the others.
    Returns a summary: chosen sweep, usable flag, notes. Fixed pixel layout (no layout engine),
    fixed ticks, strings and thumbnails by PIL: see the pixel canvas section.
    """
    chosen = choose_sweep(sweeps)
    shown = chosen
    if shown is None:  # draw whatever the first sweep has
        shown = next((i for i, s in enumerate(sweeps) if s.sweep is not None), None)
    q = sweeps[shown] if shown is not None else None
    limits = limits or coil_limits(norm)

    if q is not None and q.sweep is not None:
        xlim = (float(q.sweep.t_s[0]), float(q.sweep.t_s[-1]))
    elif q is not None and q.parameters and "t_s" in q.parameters and len(q.parameters["t_s"]):
        xlim = (float(q.parameters["t_s"][0]), float(q.parameters["t_s"][-1]))
    else:
        xlim = (0.0, 1.0)

    cv = Canvas(FIGSIZE_IN[0] * DPI, FIGSIZE_IN[1] * DPI)
    title = f"QA {pattern}"
    try:
        from pipeline.inventory import pattern_label

        title += f"  {pattern_label(pattern)}"
    except ValueError:
        pass
    if q is not None:
        title += f"   sweep {q.name}" + ("" if chosen is not None else "  (NOT USABLE)")
    cv.text(cv.w / 2, 24, title, 14.0, colour="#000" if chosen is not None else "#b00",
            anchor="mm", bold=True)

    marks = []
    if q is not None and q.targets and "time_LJawH" in q.targets:
        marks = [t for t in np.asarray(q.targets["time_LJawH"], float) if np.isfinite(t)]
    _draw_coils(cv, LAYOUT_PX["coils"], q, limits, marks)

    x0, y0, w, h = LAYOUT_PX["parameters"]
    row_h = (h - 5 * PARAM_GAP_PX) / 6
    boxes = [(x0, y0 + i * (row_h + PARAM_GAP_PX), w, row_h) for i in range(6)]
    notes = _draw_parameters(cv, boxes, q, norm, xlim)
    cv.text(x0 + w / 2, y0 - 16, "parameters (normalised), segments: C orange, V blue; targets "
            "dashed", 9.0, anchor="md")

    _draw_rigidity(cv, LAYOUT_PX["rigidity"], q, xlim)
    _draw_lipwidth(cv, LAYOUT_PX["lipwidth"], q, xlim)

    thumbs, why = _thumbnails(q)
    missing = [why] if why else []
    if norm is None:
        missing.append("normalisation missing: parameters shown raw")
    x0, y0, w, h = LAYOUT_PX["thumbnails"]
    if thumbs:
        cols = min(4, len(thumbs))
        cw = w // cols - 4  # fewer thumbnails, larger ones
        mosaic, boxes = _mosaic([im for _, im in thumbs], cols=cols, cell=(cw, int(cw * 0.62)))
        mosaic = mosaic[:h]
        cv.image(x0, y0, mosaic)
        for (label, _), (bx, by) in zip(thumbs, boxes):
            cv.text(x0 + bx + 1, y0 + by + 1, label, 6.0, anchor="la")
        cv.text(x0 + w / 2, y0 - 4, "video at the LipW target frames", 9.0, anchor="md")
    else:
        cv.text(x0, y0 + h / 2, why, 7.0, colour="#a60", anchor="lm")

    x0, y0, _, _ = LAYOUT_PX["text"]
    text = _status_text(pattern, sweeps, chosen, notes, missing)
    cv.lines_of_text(x0, y0, text.split("\n"), 7.0,
                     colour="#000" if chosen is not None else "#b00")

    cv.save(out_png, thumbnail)
    return {"pattern": pattern, "sweep": q.name if q is not None else "",
            "usable": chosen is not None, "notes": notes + missing}


#: Font sizes (pt) the QA figures use: loaded by :func:`warm_up`.
FONT_SIZES_PT = (6.0, 7.0, 8.0, 9.0, 10.0, 14.0)


def warm_up() -> None:
    """Pay once what the first QA figure of a process pays (the fork server calls this before
    forking): the modules the figures import, the fonts, a first render and PNG encoding."""
    import importlib

    for mod in ("pipeline.normalise", "pipeline.inventory", "pipeline.atomic",
                "pipeline.steps.qa", "pipeline.reporting.lipwidth_qa", "PIL.ImageDraw"):
        importlib.import_module(mod)
    for size in FONT_SIZES_PT:
        _font(size)
        _font(size, bold=True)
    _font(7.0, mono=True)
    cv = Canvas(240, 120)
    p = Panel(cv, (40, 20, 180, 70), (0.0, 1.0), (0.0, 1.0))
    p.frame(nice_ticks(0.0, 1.0, 3), [0.0, 1.0], grid="xy")
    p.spans([0.1], [0.2], [(1.0, 0.6, 0.6, 0.4)])
    p.line([0.0, 1.0], [0.0, 1.0], lw=0.8, color="#333")
    p.segments([((0.5, 0.0), (0.5, 1.0))], colors="#c00", linewidths=0.7, linestyles="--")
    for m in ("o", "x", "v", "."):
        p.markers([0.5], [0.5], m, ms=4, color="k")
    p.title("warm-up", 9.0, bold=True)
    p.ylabel("y", 8.0)
    cv.lines_of_text(2, 100, ["mono"], 7.0)
    cv.image(0, 0, np.zeros((4, 4, 3), np.uint8))
    cv.png()
