"""Parameter trajectories from targets (seed 2.4): holds and smooth transitions.

Each target is held for a fraction (default 60 %) of its phone, centred in the phone; between
two holds the value moves along a smoothstep (3u^2 - 2u^3), which has zero slope where it meets
the holds, so the track is continuous with a continuous first derivative (C1). Before the first
hold and after the last one the value stays at the first and last target.
"""

from __future__ import annotations

import numpy as np


def hold_intervals(start_s, end_s, hold_fraction=0.6):
    """Centred holds: ``(hold_start_s, hold_end_s)`` of segments [start_s, end_s).

    hold_fraction: scalar or one value per segment (per-viseme, per-parameter holds).
    """
    start_s = np.asarray(start_s, dtype=float)
    end_s = np.asarray(end_s, dtype=float)
    f = np.broadcast_to(np.asarray(hold_fraction, dtype=float), start_s.shape)
    if np.any(end_s < start_s):
        raise ValueError("segment ends before it starts")
    if np.any((f < 0) | (f > 1)):
        raise ValueError("hold_fraction must be in [0, 1]")
    centre = 0.5 * (start_s + end_s)
    half = 0.5 * f * (end_s - start_s)
    return centre - half, centre + half


def track(t_s, hold_start_s, hold_end_s, values) -> np.ndarray:
    """Sample the hold-and-transition track at times ``t_s`` (any rate).

    hold_start_s, hold_end_s, values: (n,) sorted, non-overlapping holds and their targets.
    """
    t = np.asarray(t_s, dtype=float)
    hs = np.asarray(hold_start_s, dtype=float)
    he = np.asarray(hold_end_s, dtype=float)
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return np.full(t.shape, np.nan)
    if np.any(hs[1:] < he[:-1] - 1e-12):
        raise ValueError("holds overlap or are not sorted")
    # k: index of the last hold that starts at or before t
    k = np.searchsorted(hs, t, side="right") - 1
    out = np.empty(t.shape)
    before = k < 0
    out[before] = v[0]
    kk = np.clip(k, 0, v.size - 1)
    in_hold = ~before & (t <= he[kk])
    out[in_hold] = v[kk[in_hold]]
    last = ~before & ~in_hold & (kk == v.size - 1)
    out[last] = v[-1]
    trans = ~before & ~in_hold & ~last
    if trans.any():
        a = kk[trans]
        t0, t1 = he[a], hs[a + 1]
        span = np.where(t1 > t0, t1 - t0, 1.0)
        u = np.clip((t[trans] - t0) / span, 0.0, 1.0)
        s = u * u * (3.0 - 2.0 * u)
        out[trans] = v[a] + (v[a + 1] - v[a]) * s
    return out


def frame_times(duration_s: float, rate_hz: float, t0_s: float = 0.0) -> np.ndarray:
    """Frame times from ``t0_s`` up to (not including) ``t0_s + duration_s`` at ``rate_hz``."""
    n = int(np.floor(duration_s * rate_hz + 1e-9))
    return t0_s + np.arange(n) / rate_hz


def track_many(t_s, hold_start_s, hold_end_s, values) -> np.ndarray:
    """:func:`track` for several parameters sharing the same holds: ``values`` (P, n) ->
    (P, len(t_s)); the hold search is done once."""
    t = np.asarray(t_s, dtype=float)
    hs = np.asarray(hold_start_s, dtype=float)
    he = np.asarray(hold_end_s, dtype=float)
    v = np.atleast_2d(np.asarray(values, dtype=float))
    if v.shape[1] == 0:
        return np.full((v.shape[0],) + t.shape, np.nan)
    if np.any(hs[1:] < he[:-1] - 1e-12):
        raise ValueError("holds overlap or are not sorted")
    k = np.searchsorted(hs, t, side="right") - 1
    kk = np.clip(k, 0, v.shape[1] - 1)
    before = k < 0
    in_hold = ~before & (t <= he[kk])
    last = ~before & ~in_hold & (kk == v.shape[1] - 1)
    trans = ~before & ~in_hold & ~last
    out = v[:, kk]  # holds, and the last target after the last hold
    out[:, before] = v[:, :1]
    if trans.any():
        a = kk[trans]
        t0, t1 = he[a], hs[a + 1]
        span = np.where(t1 > t0, t1 - t0, 1.0)
        u = np.clip((t[trans] - t0) / span, 0.0, 1.0)
        s = u * u * (3.0 - 2.0 * u)
        out[:, trans] = v[:, a] + (v[:, a + 1] - v[:, a]) * s
    return out
