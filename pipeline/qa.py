"""QA figure of one CVCVCVCV pattern (issue 6, item 2): does a lab trust this sweep?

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

log = logging.getLogger("pipeline.qa")

#: Default coil plot limits, mm, head frame: ((x_min, x_max), (y_min, y_max)). Wide enough for
#: the nose root above the incisor and the tongue dorsum behind it on an adult speaker.
COIL_LIMITS_MM = ((-75.0, 35.0), (-55.0, 55.0))
#: Default tolerance line when the head-correction QC does not record its own, mm.
DEFAULT_RIGIDITY_TOLERANCE_MM = 1.0
#: Rigidity axis half-height, mm: fixed so that sweeps compare; larger deviations are clipped.
RIGIDITY_YLIM_MM = 3.0
#: Figure size in inches at :data:`DPI`: 1600 x 1000 px.
FIGSIZE_IN = (16.0, 10.0)
DPI = 100
STAGES = ("headcorrect", "lipwidth", "segments", "parameters", "targets")
#: Head-correction QC scalars written in the text panel (others are in the .qc.json).
QC_SHOWN = ("n_masked_rigidity", "rigidity_dev_p95_mm", "rigidity_dev_max_mm", "gaps_filled",
            "gaps_left", "gap_samples_left", "n_invalid_samples", "reference_angle_deg")
#: The text panel's monospace line width and height at 7 pt in its 400 px column.
TEXT_WIDTH_CHARS = 64
TEXT_MAX_LINES = 30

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


def _status_or_absent(path, stage: str) -> dict:
    from pipeline.errors import PipelineError
    from pipeline.sweep import read_status

    if not path or not Path(path).is_file():
        return {"status": "absent", "stage": stage, "reason": f"no file {path}"}
    try:
        return read_status(path)
    except PipelineError as e:
        return {"status": "unreadable", "stage": stage, "reason": str(e)}


def _stage(path, stage: str, into: SweepQA) -> dict | None:
    from pipeline.errors import PipelineError
    from pipeline.sweep import read_stage_h5

    st = _status_or_absent(path, stage)
    if st["status"] != "ok":
        into.status[stage] = st
        return None
    try:
        data, st = read_stage_h5(path)
    except (PipelineError, OSError, KeyError) as e:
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
    st = _status_or_absent(headcorrect, "headcorrect")
    if st["status"] == "ok":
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
# normalisation (read defensively: the normalise stage owns the format)


def load_normalisation_doc(path) -> dict | None:
    """The normalisation as the normalise stage loads it, or the plain JSON; None if absent."""
    if not path or not Path(path).is_file():
        return None
    try:
        from pipeline.normalise import load_normalisation  # the stage's own reader

        return load_normalisation(path)
    except ImportError:
        pass
    except Exception as e:  # a bad file must not kill the QA plot: fall back to raw
        log.warning("%s: could not load normalisation: %s", path, e)
        return None
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        log.warning("%s: not JSON: %s", path, e)
        return None


def _param_section(norm: dict, param: str) -> dict | None:
    if not isinstance(norm, dict):
        return None
    for key in ("parameters", "params"):
        if isinstance(norm.get(key), dict) and isinstance(norm[key].get(param), dict):
            return norm[key][param]
    sec = norm.get(param)
    return sec if isinstance(sec, dict) else None


def _generic_normalise(param: str, raw, sec: dict):
    """Piecewise-linear map raw -> normalised from anchors ``{"raw": [...], "norm": [...]}``
    or named pairs (``raw_min``/``raw_max``, ``lo``/``hi``, ``neutral``)."""
    raw = np.asarray(raw, dtype=float)
    lo_n, hi_n = PARAM_RANGE[param]
    for rk, nk in (("raw", "norm"), ("raw_anchors", "norm_anchors"),
                   ("anchors_raw", "anchors_norm")):
        if rk in sec and nk in sec:
            xr = np.asarray(sec[rk], float)
            xn = np.asarray(sec[nk], float)
            order = np.argsort(xr)
            return _extrap(raw, xr[order], xn[order])
    pairs = [("raw_min", "raw_max"), ("lo", "hi"), ("min", "max"), ("low", "high")]
    for a, b in pairs:
        if a in sec and b in sec:
            ra, rb = float(sec[a]), float(sec[b])
            if ra == rb:
                return None
            return lo_n + (raw - ra) * (hi_n - lo_n) / (rb - ra)
    return None


def _extrap(x, xp, fp):
    y = np.interp(x, xp, fp)
    if len(xp) >= 2:
        lo = x < xp[0]
        hi = x > xp[-1]
        y[lo] = fp[0] + (x[lo] - xp[0]) * (fp[1] - fp[0]) / (xp[1] - xp[0])
        y[hi] = fp[-1] + (x[hi] - xp[-1]) * (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    return y


def normalise_values(param: str, raw, norm: dict | None):
    """Raw values of ``param`` in normalised units, or None when no mapping is known."""
    if norm is None:
        return None
    try:
        from pipeline.normalise import normalise

        x = np.asarray(raw, dtype=float)
        out = np.asarray(normalise(param, x, norm), dtype=float)
        # an unusable mapping gives all NaN: then the raw values are the better picture
        return out if (np.isfinite(out).any() or not np.isfinite(x).any()) else None
    except ImportError:
        pass
    except Exception as e:  # unknown parameter in the file etc.: draw raw
        log.debug("normalise(%s) failed: %s", param, e)
    sec = _param_section(norm, param)
    return None if sec is None else _generic_normalise(param, raw, sec)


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


def _shade_segments(ax, seg: dict | None, label: bool = False):
    """Segments as one bar collection per kind (cheap to draw), phones written above."""
    if not seg:
        return
    starts = np.asarray(seg.get("start_s", []), float)
    ends = np.asarray(seg.get("end_s", []), float)
    kinds = list(seg.get("kind", [""] * len(starts)))
    phones = list(seg.get("phone", [""] * len(starts)))
    syl = np.asarray(seg.get("syllable", np.zeros(len(starts))), int)
    by_kind: dict = {}
    for i, (a, b) in enumerate(zip(starts, ends)):
        k = kinds[i] if i < len(kinds) else ""
        by_kind.setdefault(k if k in KIND_COLOURS else "other", []).append((a, b - a))
    tr = ax.get_xaxis_transform()
    for k, ranges in by_kind.items():
        ax.broken_barh(ranges, (0, 1), transform=tr, color=KIND_COLOURS[k], lw=0, zorder=0,
                       alpha=0.9 if k in ("C", "V") else 0.6)
    if label:
        for i, (a, b) in enumerate(zip(starts, ends)):
            if i >= len(phones):
                break
            target_syl = i < len(syl) and syl[i] > 0
            ax.text((a + b) / 2, 1.02, phones[i] or kinds[i], transform=tr, ha="center",
                    va="bottom", fontsize=8, fontweight="bold" if target_syl else "normal",
                    clip_on=False)


def _mark_targets(ax, times, values, roles):
    """Target frames as dashed lines and circled values: one artist per role."""
    times = np.asarray(times, float)
    values = np.asarray(values, float)
    roles = np.asarray(list(roles) + [""] * max(0, len(times) - len(roles)))[:len(times)]
    for role, col in (("C", "#c00"), ("V", "#06c")):
        sel = (roles == role) if role == "C" else (roles != "C")
        sel &= np.isfinite(times)
        if not sel.any():
            continue
        ax.vlines(times[sel], 0, 1, transform=ax.get_xaxis_transform(), colors=col, lw=0.7,
                  linestyles="--")
        ok = sel & np.isfinite(values)
        if ok.any():
            ax.plot(times[ok], values[ok], "o", ms=4, mfc="none", mec=col, mew=1.2, ls="none")


def _target_rows(targets: dict | None) -> int:
    if not targets:
        return 0
    for k in ("role", "viseme", "seg_start_s"):
        if k in targets:
            return len(targets[k])
    return 0


def _draw_coils(ax, q: SweepQA | None, limits, marks_t=()):
    (x0, x1), (y0, y1) = limits
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x anterior (mm)")
    ax.set_ylabel("y superior (mm)")
    ax.set_title("coils after head correction (midsagittal)", fontsize=10)
    ax.grid(True, lw=0.3, alpha=0.5)
    if q is None or q.sweep is None:
        ax.text(0.5, 0.5, "no head-corrected sweep", transform=ax.transAxes, ha="center",
                color="#b00")
        return
    s = q.sweep
    clipped = False
    for c, role in enumerate(s.roles):
        xy = np.where(s.valid[:, c, None], s.pos_mm[:, c], np.nan)
        if not np.isfinite(xy).any():
            continue
        col = ROLE_COLOURS.get(role, "#9467bd")
        ax.plot(xy[:, 0], xy[:, 1], lw=0.6, color=col, alpha=0.8)
        m = np.nanmedian(xy, axis=0)
        ax.plot(*m, "o", ms=3, color=col)
        ax.annotate(role.replace("_", " "), m, xytext=(4, 4), textcoords="offset points",
                    fontsize=7, color=col)
        if (np.nanmin(xy[:, 0]) < x0 or np.nanmax(xy[:, 0]) > x1 or np.nanmin(xy[:, 1]) < y0
                or np.nanmax(xy[:, 1]) > y1):
            clipped = True
    if len(marks_t):
        idx = np.clip(np.rint((np.asarray(marks_t) - s.t0_s) * s.fs_hz).astype(int), 0,
                      s.n_samples - 1)
        for c, role in enumerate(s.roles):
            if role in ("nose", "upper_incisor"):
                continue
            ax.plot(s.pos_mm[idx, c, 0], s.pos_mm[idx, c, 1], "x", ms=4, color="k", mew=0.8)
    if clipped:
        ax.text(0.01, 0.01, "some coil positions outside the fixed limits", fontsize=7,
                color="#b00", transform=ax.transAxes)


def _draw_parameters(axes, q: SweepQA | None, norm: dict | None, xlim):
    """Six parameter rows; returns the list of notes (raw vs normalised per parameter)."""
    from matplotlib.ticker import MaxNLocator

    axes[0].xaxis.set_major_locator(MaxNLocator(6))  # shared by the six rows
    notes = []
    p = q.parameters if q else None
    t = np.asarray(p["t_s"], float) if p and "t_s" in p else None
    n_tg = _target_rows(q.targets if q else None)
    for ax, param in zip(axes, PARAMETERS):
        _shade_segments(ax, q.segments if q else None, label=(ax is axes[0]))
        ax.set_xlim(*xlim)
        ax.grid(True, axis="y", lw=0.3, alpha=0.5)
        ax.tick_params(labelsize=7)
        y = None if p is None else _arr(p, param)
        if t is None or y is None:
            ax.set_ylabel(param, fontsize=8)
            ax.text(0.5, 0.5, f"{param}: no data", transform=ax.transAxes, ha="center",
                    va="center", color="#b00", fontsize=8)
            ax.set_ylim(*PARAM_RANGE[param])
            continue
        y = np.asarray(y, float)
        valid = _arr(p, f"valid_{param}")
        if valid is not None and len(valid) == len(y):
            y = np.where(np.asarray(valid).astype(bool), y, np.nan)
        yn = normalise_values(param, y, norm)
        normalised = yn is not None and np.shape(yn) == np.shape(y)
        shown = yn if normalised else y
        ax.plot(t, shown, lw=0.9, color="#333")
        if normalised:
            lo, hi = PARAM_RANGE[param]
            pad = 0.1 * (hi - lo)
            ax.set_ylim(lo - pad, hi + pad)
            ax.set_yticks([lo, (lo + hi) / 2, hi])  # few fixed ticks: cheap and comparable
            ax.axhline(0, color="#999", lw=0.4)
            ax.set_ylabel(param, fontsize=8)
        else:
            ax.yaxis.set_major_locator(MaxNLocator(3))
            ax.set_ylabel(f"{param}\n(raw)", fontsize=8, color="#a60")
            notes.append(f"{param} raw (no normalisation)")
        if n_tg and f"time_{param}" in q.targets:
            tt = np.asarray(q.targets[f"time_{param}"], float)
            vv = np.asarray(q.targets.get(f"value_{param}", np.full(n_tg, np.nan)), float)
            if normalised:
                vn = normalise_values(param, vv, norm)
                vv = vn if vn is not None else vv
            _mark_targets(ax, tt, vv, q.targets.get("role", [""] * n_tg))
    axes[-1].set_xlabel("time (s, EMA time base)")
    return notes


def _draw_rigidity(ax, q: SweepQA | None, xlim):
    ax.set_title("rigidity of the references: nose-incisor distance - median", fontsize=9)
    ax.set_ylim(-RIGIDITY_YLIM_MM, RIGIDITY_YLIM_MM)
    ax.set_yticks([-RIGIDITY_YLIM_MM, -1, 0, 1, RIGIDITY_YLIM_MM])
    ax.set_xlim(*xlim)
    ax.set_ylabel("mm", fontsize=8)
    ax.tick_params(labelsize=7)
    if q is None or q.sweep is None:
        ax.text(0.5, 0.5, "no head-corrected sweep", transform=ax.transAxes, ha="center",
                color="#b00")
        return None
    t, dev, masked, tol = rigidity_deviation_mm(q.sweep, q.qc)
    ax.plot(t, np.clip(dev, -RIGIDITY_YLIM_MM, RIGIDITY_YLIM_MM), lw=0.8, color="#333")
    for s in (-tol, tol):
        ax.axhline(s, color="#c00", lw=0.8, ls="--")
    if masked.any():
        ax.fill_between(t, -RIGIDITY_YLIM_MM, RIGIDITY_YLIM_MM, where=masked, color="#f99",
                        alpha=0.4, lw=0, step="mid")
    n_over = int(np.sum(np.abs(dev) > tol))
    mx = float(np.nanmax(np.abs(dev))) if np.isfinite(dev).any() else np.nan
    ax.text(0.01, 0.97, f"tolerance +-{tol:g} mm; max |dev| {mx:.2f} mm; beyond {n_over}; "
            f"masked {int(masked.sum())} of {len(t)}", transform=ax.transAxes, va="top",
            fontsize=7)
    return n_over


def _draw_lipwidth(ax, q: SweepQA | None, xlim):
    from matplotlib.ticker import MaxNLocator

    ax.set_title("lip width (video)", fontsize=9)
    ax.set_xlim(*xlim)
    ax.yaxis.set_major_locator(MaxNLocator(4))
    ax.set_ylabel("px", fontsize=8)
    ax.tick_params(labelsize=7)
    lw = q.lipwidth if q else None
    if lw is None:
        st = (q.status.get("lipwidth", {}) if q else {})
        ax.text(0.5, 0.5, "\n".join(_wrap([f"no lip width: {st.get('status', 'absent')}",
                                           str(st.get("reason", ""))], 60)[:6]),
                transform=ax.transAxes, ha="center", va="center", color="#a60", fontsize=8)
        ax.set_yticks([])
        return
    _shade_segments(ax, q.segments)
    t = np.asarray(lw.get("frame_t_s", []), float)
    w = np.asarray(lw.get("width_px", []), float)
    if len(t) != len(w) or not len(t):
        ax.text(0.5, 0.5, "lip width file has no frames", transform=ax.transAxes, ha="center")
        return
    valid = np.asarray(lw.get("valid", np.ones(len(t))), bool)
    raw = lw.get("width_raw_px")
    if raw is not None and len(raw) == len(t):
        ax.plot(t, raw, lw=0.5, color="#bbb", label="raw")
    ax.plot(t, np.where(valid, w, np.nan), lw=1.0, color="#333", label="smoothed")
    if (~valid).any():
        ax.plot(t[~valid], w[~valid], ".", ms=3, color="#c00", label="invalid")
    neutral = _attrs_of(lw).get("neutral_width_px")
    if isinstance(neutral, (int, float)) and np.isfinite(neutral):
        ax.axhline(neutral, color="#999", lw=0.6, ls=":")
    if q.targets and "time_LipW" in q.targets:
        tt = np.asarray(q.targets["time_LipW"], float)
        _mark_targets(ax, tt, np.full(len(tt), np.nan), q.targets.get("role", []))
    fin = w[np.isfinite(w)]
    if fin.size:
        lo, hi = np.percentile(fin, [0, 100])
        pad = max(2.0, 0.15 * (hi - lo))
        ax.set_ylim(lo - pad, hi + pad)
    ax.legend(fontsize=6, loc="upper right", ncol=3, frameon=False)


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
                      limits=None) -> dict:
    """Draw the QA figure of ``pattern`` into ``out_png`` (written atomically).

    Plots the first usable sweep (or the first sweep with anything) and lists the others.
    Returns a summary: chosen sweep, usable flag, notes.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.gridspec import GridSpec

    from pipeline.atomic import atomic_path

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

    fig = plt.figure(figsize=FIGSIZE_IN, dpi=DPI)
    gs = GridSpec(12, 3, figure=fig, left=0.045, right=0.99, top=0.93, bottom=0.05,
                  wspace=0.22, hspace=0.9, width_ratios=[1.0, 1.35, 1.15])
    title = f"QA {pattern}"
    try:
        from pipeline.inventory import pattern_label

        title += f"  {pattern_label(pattern)}"
    except ValueError:
        pass
    if q is not None:
        title += f"   sweep {q.name}" + ("" if chosen is not None else "  (NOT USABLE)")
    fig.suptitle(title, fontsize=14, fontweight="bold",
                 color="#000" if chosen is not None else "#b00")

    marks = []
    if q is not None and q.targets and "time_LJawH" in q.targets:
        marks = [t for t in np.asarray(q.targets["time_LJawH"], float) if np.isfinite(t)]
    ax_c = fig.add_subplot(gs[0:7, 0])
    _draw_coils(ax_c, q, limits, marks)

    axes_p = [fig.add_subplot(gs[2 * i:2 * i + 2, 1]) for i in range(6)]
    for a in axes_p[1:]:
        a.sharex(axes_p[0])
    for a in axes_p[:-1]:
        a.tick_params(labelbottom=False)
    notes = _draw_parameters(axes_p, q, norm, xlim)
    axes_p[0].set_title("parameters (normalised), segments: C orange, V blue; targets "
                        "dashed", fontsize=9, pad=14)

    ax_r = fig.add_subplot(gs[0:3, 2])
    _draw_rigidity(ax_r, q, xlim)
    ax_l = fig.add_subplot(gs[4:7, 2])
    _draw_lipwidth(ax_l, q, xlim)

    thumbs, why = _thumbnails(q)
    missing = [why] if why else []
    if norm is None:
        missing.append("normalisation missing: parameters shown raw")
    ax_th = fig.add_subplot(gs[8:12, 2])
    ax_th.set_axis_off()
    if thumbs:
        cols = min(4, len(thumbs))
        cw = 640 // cols  # fewer thumbnails, larger ones
        mosaic, boxes = _mosaic([im for _, im in thumbs], cols=cols, cell=(cw, int(cw * 0.62)))
        ax_th.imshow(mosaic, interpolation="antialiased")
        for (label, _), (x0, y0) in zip(thumbs, boxes):
            ax_th.text(x0 + 2, y0 + 2, label, fontsize=6, va="top", ha="left",
                       color="k", backgroundcolor=(1, 1, 1, 0.7))
        ax_th.set_title("video at the LipW target frames", fontsize=9)
    else:
        ax_th.text(0, 0.5, why, fontsize=7, color="#a60", transform=ax_th.transAxes)

    ax_t = fig.add_subplot(gs[8:12, 0])
    ax_t.set_axis_off()
    text = _status_text(pattern, sweeps, chosen, notes, missing)
    ax_t.text(0, 1, text, va="top", ha="left", family="monospace", fontsize=7,
              transform=ax_t.transAxes, color="#000" if chosen is not None else "#b00",
              clip_on=True)

    with atomic_path(out_png, suffix=".tmp.png") as tmp:
        fig.savefig(tmp, format="png", dpi=DPI, pil_kwargs={"compress_level": 3},
                    metadata={"Software": None})
    plt.close(fig)
    return {"pattern": pattern, "sweep": q.name if q is not None else "",
            "usable": chosen is not None, "notes": notes + missing}
