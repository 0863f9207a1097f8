"""The pattern selection model (seed 2.3, equation 1; docs/MODELS.md).

For a consonant C with nearest preceding vowel Vl at distance dl and nearest following vowel Vr
at distance dr (distances counted in visemes along the chain):

    T(C) = (dr * P(C|Vl) + dl * P(C|Vr)) / (dl + dr)

so each pattern is weighted by the reciprocal of its context's distance (/atmo/: t gets 2/3 of
P(t|a) and 1/3 of P(t|o)). Vowels use the nearest consonants and P(V|C) the same way. One side
only: that side's pattern alone. No context at all: the viseme's mean over the database.
Pauses are the neutral position (``inventory.NEUTRAL``) and break contexts.

Holes (patterns not in the database) are filled once per database by the nearest available
context: for P(C|V) the vowel whose column of P(.|V') is closest to V's column (RMS over the
consonants and parameters both have), for P(V|C) the consonant whose row of P(V'|.) is closest;
failing that the viseme's mean; failing that the mean of its class. Every fill is reported.
"""

from __future__ import annotations

import numpy as np

from pipeline.inventory import (CONSONANT_IDS, NEUTRAL, PARAMETERS, PAUSE, VOWEL_IDS,
                                is_consonant, is_vowel)

_CI = {c: i for i, c in enumerate(CONSONANT_IDS)}
_VI = {v: i for i, v in enumerate(VOWEL_IDS)}


def _context_distance(X: np.ndarray) -> np.ndarray:
    """RMS distance between the columns of ``X`` (rows: observations, NaN = missing); inf where
    two columns share no observation."""
    n = X.shape[1]
    D = np.full((n, n), np.inf)
    for a in range(n):
        diff = X - X[:, [a]]
        ok = np.isfinite(diff)
        cnt = ok.sum(axis=0)
        ss = np.where(ok, diff * diff, 0.0).sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            D[a] = np.where(cnt > 0, np.sqrt(ss / np.maximum(cnt, 1)), np.inf)
    np.fill_diagonal(D, 0.0)
    return D


def _fill(tables: dict, params, axis: int, role: str):
    """Fill the holes of ``tables[p]`` (9 x 15, [consonant, vowel]).

    axis 1: the consonant's target P(C|V), substitute vowel contexts (columns);
    axis 0: the vowel's target P(V|C), substitute consonant contexts (rows).
    Returns (filled tables, viseme means, notes).
    """
    if axis == 0:  # work on transposes: rows = target viseme, columns = context
        T = {p: np.asarray(tables[p], float).T for p in params}
        targets, contexts = VOWEL_IDS, CONSONANT_IDS
    else:
        T = {p: np.asarray(tables[p], float) for p in params}
        targets, contexts = CONSONANT_IDS, VOWEL_IDS
    # columns = contexts; observations = every target viseme in every parameter
    X = np.vstack([T[p] for p in params])
    dist = _context_distance(X)
    out, means, notes = {}, {}, []
    for p in params:
        tab = T[p]
        filled = tab.copy()
        with np.errstate(invalid="ignore"):
            row_mean = np.array([np.nanmean(r) if np.isfinite(r).any() else np.nan for r in tab])
        class_mean = np.nanmean(tab) if np.isfinite(tab).any() else NEUTRAL[p]
        row_mean_used = np.where(np.isfinite(row_mean), row_mean, class_mean)
        for t, ctx in zip(*np.nonzero(~np.isfinite(tab))):
            order = np.argsort(dist[ctx], kind="stable")
            sub = [k for k in order if k != ctx and np.isfinite(dist[ctx, k])
                   and np.isfinite(tab[t, k])]
            if sub:
                k = sub[0]
                filled[t, ctx] = tab[t, k]
                how = f"nearest context {contexts[k]}"
            elif np.isfinite(row_mean[t]):
                filled[t, ctx] = row_mean[t]
                how = f"mean of {targets[t]}"
            else:
                filled[t, ctx] = class_mean
                how = "mean of all " + ("consonant" if axis == 1 else "vowel") + " targets"
            notes.append({"role": role, "viseme": targets[t], "context": contexts[ctx],
                          "param": p, "used": how})
        out[p] = filled.T if axis == 0 else filled
        means[p] = row_mean_used
    return out, means, notes


def _prev_index(mask: np.ndarray, barrier: np.ndarray) -> np.ndarray:
    """Index of the nearest earlier position where ``mask`` holds, -1 if none or if a barrier
    (pause) lies between."""
    n = mask.size
    idx = np.arange(n)
    last = np.maximum.accumulate(np.where(mask, idx, -1))
    last_bar = np.maximum.accumulate(np.where(barrier, idx, -1))
    prev = np.concatenate([[-1], last[:-1]])
    prev_bar = np.concatenate([[-1], last_bar[:-1]])
    return np.where(prev > prev_bar, prev, -1)


def _next_index(mask: np.ndarray, barrier: np.ndarray) -> np.ndarray:
    n = mask.size
    p = _prev_index(mask[::-1], barrier[::-1])[::-1]
    return np.where(p >= 0, n - 1 - p, -1)


class PatternModel:
    """Equation 1 over a :class:`pipeline.patterndb.PatternDB` (holes filled at construction).

    ``notes``: the fills of holes (one dict per hole and parameter).
    """

    def __init__(self, db, params=PARAMETERS):
        self.params = tuple(params)
        self.CV, self.mean_C, notes_c = _fill(db.P_CV, self.params, 1, "C")
        self.VC, self.mean_V, notes_v = _fill(db.P_VC, self.params, 0, "V")
        self.notes = notes_c + notes_v
        self._holes_C = {(n["viseme"], n["context"]): n["used"] for n in notes_c}
        self._holes_V = {(n["viseme"], n["context"]): n["used"] for n in notes_v}

    def targets(self, visemes) -> tuple[dict, list]:
        """Targets of a viseme chain: ``({param: (n,) normalised}, fallbacks)``.

        ``fallbacks``: one dict per distinct filled hole used and per viseme without context.
        """
        vis = list(visemes)
        n = len(vis)
        if n == 0:
            return {p: np.zeros(0) for p in self.params}, []
        kind = np.array([0 if is_consonant(v) else 1 if is_vowel(v) else 2 for v in vis], int)
        if n and np.any((kind == 2) & np.array([v != PAUSE for v in vis])):
            bad = next(v for v, k in zip(vis, kind) if k == 2 and v != PAUSE)
            raise ValueError(f"not a viseme id: {bad!r}")
        cidx = np.array([_CI.get(v, 0) for v in vis], int)
        vidx = np.array([_VI.get(v, 0) for v in vis], int)
        is_c, is_v, is_p = kind == 0, kind == 1, kind == 2
        # context of a consonant: vowels; of a vowel: consonants
        lv, rv = _prev_index(is_v, is_p), _next_index(is_v, is_p)
        lc, rc = _prev_index(is_c, is_p), _next_index(is_c, is_p)
        left = np.where(is_c, lv, lc)
        right = np.where(is_c, rv, rc)
        pos = np.arange(n)
        dl = (pos - left).astype(float)
        dr = (right - pos).astype(float)
        has_l, has_r = left >= 0, right >= 0
        lctx_v, rctx_v = vidx[np.clip(left, 0, None)], vidx[np.clip(right, 0, None)]
        lctx_c, rctx_c = cidx[np.clip(left, 0, None)], cidx[np.clip(right, 0, None)]
        out = {}
        for p in self.params:
            a = np.where(is_c, self.CV[p][cidx, lctx_v], self.VC[p][lctx_c, vidx])
            b = np.where(is_c, self.CV[p][cidx, rctx_v], self.VC[p][rctx_c, vidx])
            both = has_l & has_r
            with np.errstate(invalid="ignore", divide="ignore"):
                T = np.where(both, (dr * a + dl * b) / (dl + dr), np.where(has_l, a, b))
            none = ~has_l & ~has_r
            T = np.where(none, np.where(is_c, self.mean_C[p][cidx], self.mean_V[p][vidx]), T)
            T = np.where(is_p, NEUTRAL[p], T)
            out[p] = T
        return out, self._fallbacks(vis, is_c, is_v, has_l, has_r, left, right)

    def _fallbacks(self, vis, is_c, is_v, has_l, has_r, left, right) -> list:
        used = set()
        fb = []
        for side_ok, side in ((has_l, left), (has_r, right)):
            for n in np.nonzero((is_c | is_v) & side_ok)[0]:
                key = (vis[n], vis[side[n]])
                holes = self._holes_C if is_c[n] else self._holes_V
                if key in holes and key not in used:
                    used.add(key)
                    role = "C" if is_c[n] else "V"
                    fb.append({"kind": "hole", "role": role, "viseme": key[0],
                               "context": key[1], "used": holes[key],
                               "message": f"P({key[0]}|{key[1]}) not in the database: used "
                                          f"{holes[key]}"})
        for n in np.nonzero((is_c | is_v) & ~has_l & ~has_r)[0]:
            if (vis[n], None) not in used:
                used.add((vis[n], None))
                fb.append({"kind": "no context", "viseme": vis[n],
                           "message": f"{vis[n]} has no "
                                      f"{'vowel' if is_c[n] else 'consonant'} context: used its "
                                      f"mean over the database"})
        return fb


def pattern_targets(visemes, db, params=PARAMETERS):
    """Equation 1 for one chain: ``({param: targets}, fallbacks)``. Build a
    :class:`PatternModel` once when calling this for many chains."""
    return PatternModel(db, params).targets(visemes)
