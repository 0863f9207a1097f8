"""Synthesis: a phone chain to the six motion parameter tracks (seed 2.3, 2.4).

phones -> viseme chain (:mod:`pipeline.phonechain`) -> targets (pattern model, equation 1, or
dominance model, equation 2) -> holds of ``hold_fraction`` of each viseme's interval, centred,
with C1 transitions (:mod:`pipeline.trajectory`) -> tracks sampled at ``rate_hz``.

All values are in the normalised units of the pattern database. Targets are clipped to each
parameter's range (a fitted ideal may lie beyond it; a target there cannot be shown), and the
clipping is reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.dominance import chain_targets, with_pause
from pipeline.errors import InputError
from pipeline.inventory import NEUTRAL, PARAM_RANGE, PARAMETERS, PAUSE, VISEME_IDS
from pipeline.trajectory import frame_times, hold_intervals, track_many

#: Frames one synthesis may write (6 tracks of float64: 0.5 GB; 28 h at 100 Hz).
MAX_FRAMES = 10_000_000

_INDEX = {v: i for i, v in enumerate(VISEME_IDS)}
_INDEX[PAUSE] = len(VISEME_IDS)


@dataclass
class Synthesis:
    t_s: np.ndarray  # (n_frames,)
    tracks: dict  # param -> (n_frames,) normalised
    targets: dict  # param -> (n_visemes,) normalised
    chain: object  # the VisemeChain
    warnings: list = field(default_factory=list)  # fallbacks and clipping, one dict each


def dominance_chain_targets(visemes, I: dict, D: dict, params=PARAMETERS,
                            abort: int | None = None) -> dict:
    """Equation 2 over a viseme chain (pauses: neutral ideal, dominance 1)."""
    if not len(visemes):
        return {p: np.zeros(0) for p in params}
    idx = np.array([_INDEX[v] for v in visemes], int)
    Is, Ds = zip(*(with_pause(I[p], D[p], NEUTRAL[p]) for p in params))
    T = chain_targets(idx, np.vstack(Is), np.vstack(Ds), abort=abort)
    return dict(zip(params, T))


def check_frames(duration_s: float, rate_hz: float, source="<phone chain>") -> int:
    """The number of frames of a synthesis; InputError when over ``MAX_FRAMES``."""
    n_frames = duration_s * rate_hz
    if not n_frames <= MAX_FRAMES:
        raise InputError(source, "duration", f"at most {MAX_FRAMES:,} frames (the phone "
                         f"chain's duration times the frame rate)",
                         f"{duration_s:g} s at {rate_hz:g} Hz = {n_frames:.3g} frames")
    return int(n_frames)


def _hold_fraction(hold_fraction, p):
    return hold_fraction.get(p, 0.6) if isinstance(hold_fraction, dict) else hold_fraction


def synthesize(chain, model: str, pattern_model=None, dominance=None, rate_hz: float = 100.0,
               hold_fraction=0.6, params=PARAMETERS, abort: int | None = None) -> Synthesis:
    """Tracks of a :class:`pipeline.phonechain.VisemeChain`.

    model: ``"pattern"`` (needs ``pattern_model``, a :class:`pipeline.patternmodel.PatternModel`)
    or ``"dominance"`` (needs ``dominance`` with dicts ``.I``, ``.D`` per parameter).
    hold_fraction: a number or ``{param: number}`` (the fraction of each viseme's interval its
    target is held).
    """
    warnings: list = []
    if model == "pattern":
        if pattern_model is None:
            raise ValueError("the pattern model needs a pattern database")
        targets, fb = pattern_model.targets(chain.visemes)
        warnings += fb
    elif model == "dominance":
        if dominance is None:
            raise ValueError("the dominance model needs a model file")
        targets = dominance_chain_targets(chain.visemes, dominance.I, dominance.D, params, abort)
    else:
        raise ValueError(f"model must be 'pattern' or 'dominance', not {model!r}")
    check_frames(chain.duration_s, rate_hz)
    t = frame_times(chain.duration_s, rate_hz)
    for p in params:
        lo, hi = PARAM_RANGE[p]
        T = np.asarray(targets[p], float)
        out = (T < lo) | (T > hi)
        if out.any():
            warnings.append({"kind": "clipped", "param": p, "count": int(out.sum()),
                             "message": f"{p}: {int(out.sum())} target(s) outside [{lo}, {hi}] "
                                        f"clipped"})
            T = np.clip(T, lo, hi)
        targets[p] = T
    tracks = {}
    if not len(chain):
        tracks = {p: np.full(t.shape, NEUTRAL[p]) for p in params}
    # parameters with the same hold fraction share one hold search
    groups: dict = {}
    for p in params:
        groups.setdefault(float(_hold_fraction(hold_fraction, p)), []).append(p)
    for f, ps in groups.items() if len(chain) else ():
        hs, he = hold_intervals(chain.start_s, chain.end_s, f)
        Y = track_many(t, hs, he, np.vstack([targets[p] for p in ps]))
        tracks.update(zip(ps, Y))
    tracks = {p: tracks[p] for p in params}
    return Synthesis(t, tracks, targets, chain, warnings)


def tracks_table(syn: Synthesis, params=PARAMETERS) -> np.ndarray:
    """(n_frames, 1 + n_params): ``t_s`` then the tracks."""
    return np.column_stack([syn.t_s] + [syn.tracks[p] for p in params])


def targets_record(syn: Synthesis, params=PARAMETERS) -> list:
    """One dict per viseme: id, phone index, interval and target per parameter."""
    ch = syn.chain
    return [{"viseme": v, "phone_index": int(ch.phone_index[i]), "start_s": float(ch.start_s[i]),
             "end_s": float(ch.end_s[i]),
             "targets": {p: float(syn.targets[p][i]) for p in params}}
            for i, v in enumerate(ch.visemes)]
