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


def lengthen_transitions(hold_start_s, hold_end_s, values, min_transition_s: float,
                         keep_fraction: float = 0.3):
    """Holds whose transitions last at least ``min_transition_s`` where the holds allow.

    A transition between two different values that is shorter than ``min_transition_s`` is
    lengthened about its centre: the missing time is taken half from the end of the hold before
    it and half from the start of the hold after it, and when one side cannot give its half the
    other gives more. Every hold keeps at least the central ``keep_fraction`` of its length
    (each end gives at most half of the rest), so each target is still reached and held at
    the middle of its segment; this caps the lengthening. Flat transitions (equal values) are
    left alone. Returns ``(hold_start_s, hold_end_s)`` for :func:`track`.
    """
    hs = np.array(hold_start_s, dtype=float)
    he = np.array(hold_end_s, dtype=float)
    v = np.asarray(values, dtype=float)
    if not 0.0 <= keep_fraction <= 1.0:
        raise ValueError("keep_fraction must be in [0, 1]")
    if v.size < 2:
        return hs, he
    # short[k]: the time missing from the transition k -> k + 1
    short = np.where(v[1:] != v[:-1], float(min_transition_s) - (hs[1:] - he[:-1]), 0.0)
    short = np.maximum(short, 0.0)
    # each end of a hold gives at most half of what the hold may lose, so the hold keeps
    # keep_fraction of its length about its centre (the phone's middle stays on target)
    share = 0.5 * (1.0 - keep_fraction) * (he - hs)
    # transition k takes from the end of hold k and the start of hold k + 1 only, so all of
    # them can be lengthened at once
    a, b = share[:-1], share[1:]
    ga, gb = np.minimum(0.5 * short, a), np.minimum(0.5 * short, b)
    ga, gb = np.minimum(short - gb, a), np.minimum(short - ga, b)  # one side covers the other
    he[:-1] -= ga
    hs[1:] += gb
    return hs, he
