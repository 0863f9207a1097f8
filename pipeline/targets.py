"""Target frames at minimum motion (seed 4.1).

Inside a segment, each parameter's target is taken where that parameter changes least: the
smoothed absolute velocity is computed over the whole track, and among the segment's valid
samples those within a small tolerance of the segment's minimum speed are candidates; the
target is the centre of the longest run of consecutive candidates (flat stretches and ties
resolve to the middle of the quietest plateau). Its time is stored per parameter (articulator)
and the value is the track smoothed over the same window at that time. LipW instead takes the
extreme frame inside the segment (farthest from the neutral width, seed 4.1).
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import DataError
from pipeline.lipwidth import lipw_extreme
from pipeline.parameters import EMA_PARAMETERS

FLAT_TOLERANCE = 0.05  # fraction of the segment's speed range that still counts as "minimum"
# the extreme of LipW is sought in the segment's central part: at the segment's edges the lips
# are half-way to the neighbour, which may lie farther from neutral than the segment's own target
LIPW_CORE_FRACTION = 0.6
# minimum motion is sought in the central part of the segment: at its edges a neighbour's
# transition is just starting and moves slowly too, and quantisation ripples in a short hold can
# make the hold look no quieter than those edges
MOTION_CORE_FRACTION = 0.8


def _moving_mean(x, window: int):
    """NaN-aware centred moving mean; NaN where the centre sample is NaN."""
    x = np.asarray(x, float)
    if window <= 1:
        return x.copy()
    ok = np.isfinite(x)
    # a window longer than the track would make "same" convolution longer than the track
    k = np.ones(min(int(window), len(x)))
    num = np.convolve(np.where(ok, x, 0.0), k, mode="same")
    cnt = np.convolve(ok.astype(float), k, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / cnt
    out[~ok] = np.nan
    return out


def smoothed_speed(t_s, x, smoothing_s: float = 0.02):
    """|dx/dt| (units of x per s), moving-mean smoothed over ``smoothing_s``; NaN where x is
    NaN or has a NaN neighbour."""
    t = np.asarray(t_s, float)
    x = np.asarray(x, float)
    if len(x) < 2:
        return np.full(x.shape, np.nan)
    v = np.abs(np.gradient(x, t))
    dt = np.median(np.diff(t))
    win = max(1, int(round(smoothing_s / dt))) if smoothing_s > 0 else 1
    return _moving_mean(v, win)


def _longest_run_centre(mask: np.ndarray, prefer: int) -> int:
    """Index at the centre of the longest run of True in ``mask``; ties go to the run that
    contains (or lies nearest to) index ``prefer``."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts = np.nonzero(d == 1)[0]
    ends = np.nonzero(d == -1)[0]  # exclusive
    lengths = ends - starts
    best = np.nonzero(lengths == lengths.max())[0]
    if len(best) > 1:
        dist = [0 if s <= prefer < e else min(abs(prefer - s), abs(prefer - (e - 1)))
                for s, e in zip(starts[best], ends[best])]
        best = best[[int(np.argmin(dist))]]
    s, e = starts[best[0]], ends[best[0]]
    return int((s + e - 1) // 2)


def min_motion_target(t_s, x, seg_start_s: float, seg_end_s: float, smoothing_s: float = 0.02,
                      flat_tolerance: float = FLAT_TOLERANCE, speed=None,
                      core_fraction: float = 1.0):
    """``(time_s, value)`` of minimum motion of track ``x`` inside [seg_start_s, seg_end_s]
    (its central ``core_fraction``; the whole segment when the core has no valid sample);
    ``(nan, nan)`` when the segment has no valid sample. ``speed``: precomputed
    :func:`smoothed_speed` (saves recomputing it per segment)."""
    t = np.asarray(t_s, float)
    x = np.asarray(x, float)
    sp = smoothed_speed(t, x, smoothing_s) if speed is None else speed
    if core_fraction < 1.0:
        half = 0.5 * core_fraction * (seg_end_s - seg_start_s)
        mid = 0.5 * (seg_start_s + seg_end_s)
        core = (t >= mid - half) & (t <= mid + half) & np.isfinite(x)
        if core.any():
            seg_start_s, seg_end_s = mid - half, mid + half
    inside = np.nonzero((t >= seg_start_s) & (t <= seg_end_s))[0]
    if len(inside) == 0:
        return np.nan, np.nan
    s = sp[inside]
    ok = np.isfinite(s)
    if not ok.any():
        # single valid samples (speed undefined) still give a value
        okx = np.isfinite(x[inside])
        if not okx.any():
            return np.nan, np.nan
        j = inside[np.nonzero(okx)[0][okx.sum() // 2]]
        return float(t[j]), float(x[j])
    lo, hi = np.nanmin(s), np.nanmax(s)
    # the absolute floor keeps rounding noise of a flat track from splitting its plateau
    cand = ok & (s <= lo + flat_tolerance * (hi - lo) + 1e-9 * (1.0 + abs(hi)))
    centre = len(inside) // 2
    j = inside[_longest_run_centre(cand, centre)]
    dt = np.median(np.diff(t)) if len(t) > 1 else 1.0
    win = max(1, int(round(smoothing_s / dt))) if smoothing_s > 0 else 1
    h = win // 2
    a, b = max(0, j - h), min(len(x), j + h + 1)
    value = float(np.nanmean(x[a:b])) if np.isfinite(x[a:b]).any() else float(x[j])
    return float(t[j]), value


def target_rows(table: dict, mode: str = "pattern", syllable: int = 3) -> list[int]:
    """Rows of a segment table whose targets are measured: the C and V of ``syllable``
    (``pattern``), or every non-pause segment (``all``)."""
    from pipeline.segments import syllable_rows

    if mode == "all":
        return [i for i, k in enumerate(table["kind"]) if k != "pause"]
    c, v = syllable_rows(table, syllable)
    return [c, v]


def pick_targets(params: dict, table: dict, rows: list[int], smoothing_s: float = 0.02,
                 flat_tolerance: float = FLAT_TOLERANCE, lipw_neutral_px: float = np.nan,
                 source: str = "", lipw_core_fraction: float = LIPW_CORE_FRACTION,
                 core_fraction: float = MOTION_CORE_FRACTION) -> dict:
    """Targets of the segments ``rows`` of ``table``.

    params: ``t_s``, one raw track per EMA parameter, and optionally ``lipw_frame_t_s``,
    ``lipw_frame_px`` (frame-rate lip width from video, NaN where invalid) or else ``LipW``
    at the EMA rate (from lip-corner coils, mm); the LipW extreme is searched
    in the central ``lipw_core_fraction`` of the segment (the whole segment when no frame
    falls there); minimum motion in the central ``core_fraction``. Returns the targets table:
    ``role``, ``viseme``, ``phone``, ``seg_start_s``, ``seg_end_s``, ``syllable``, ``flags``
    and ``value_<param>``, ``time_<param>`` per parameter (NaN + a flag when not measurable).
    A target segment in which no EMA parameter has a valid sample is a DataError."""
    t = np.asarray(params["t_s"], float)
    speeds = {p: smoothed_speed(t, params[p], smoothing_s) for p in EMA_PARAMETERS if p in params}
    out = {"role": [], "viseme": [], "phone": [], "seg_start_s": [], "seg_end_s": [],
           "syllable": [], "flags": []}
    for p in EMA_PARAMETERS + ("LipW",):
        out[f"value_{p}"], out[f"time_{p}"] = [], []
    if "lipw_frame_px" in params:  # video: the frames themselves
        lw_t = np.asarray(params["lipw_frame_t_s"], float)
        lw_v = np.asarray(params["lipw_frame_px"], float)
    else:  # lip-corner coils (mm) or nothing: the track at the EMA rate
        lw_t, lw_v = t, np.asarray(params.get("LipW", np.full(len(t), np.nan)), float)
    have_lipw = bool(np.isfinite(lw_v).any())
    extreme = lipw_extreme if have_lipw else None
    for i in rows:
        s, e = float(table["start_s"][i]), float(table["end_s"][i])
        flags = []
        n_ok = 0
        for p in EMA_PARAMETERS:
            if p not in params:
                tt, vv = np.nan, np.nan
            else:
                tt, vv = min_motion_target(t, params[p], s, e, smoothing_s, flat_tolerance,
                                           speeds[p], core_fraction)
            if np.isfinite(vv):
                n_ok += 1
            else:
                flags.append(f"no_valid:{p}")
            out[f"value_{p}"].append(vv)
            out[f"time_{p}"].append(tt)
        if n_ok == 0:
            raise DataError(f"{source}: segment {i + 1} ({table['phone'][i]!r}, {s:.3f}-{e:.3f} "
                            f"s): expected valid samples of at least one parameter, found none")
        if have_lipw:
            fw, ft = lw_v, lw_t
            ok = np.isfinite(fw)
            half = 0.5 * lipw_core_fraction * (e - s)
            c0, c1 = 0.5 * (s + e) - half, 0.5 * (s + e) + half
            if np.any((ft[ok] >= c0) & (ft[ok] <= c1)):
                vv, tt = extreme(ft[ok], fw[ok], c0, c1, lipw_neutral_px)
            else:
                vv, tt = extreme(ft[ok], fw[ok], s, e, lipw_neutral_px)
        else:
            vv, tt = np.nan, np.nan
        if not np.isfinite(vv):
            flags.append("no_valid:LipW")
        out["value_LipW"].append(float(vv))
        out["time_LipW"].append(float(tt))
        out["role"].append(str(table["kind"][i]))
        out["viseme"].append(str(table["viseme"][i]))
        out["phone"].append(str(table["phone"][i]))
        out["seg_start_s"].append(s)
        out["seg_end_s"].append(e)
        out["syllable"].append(int(table["syllable"][i]))
        out["flags"].append(";".join(flags))
    for k, v in out.items():
        if k not in ("role", "viseme", "phone", "flags"):
            out[k] = np.asarray(v, dtype=int if k == "syllable" else float)
    return out
