"""Fitting the dominance model to the pattern database (seed 4.2; docs/MODELS.md).

Per parameter the unknowns are x = (I_1..I_24, D_1..D_24) in ``inventory.VISEME_IDS`` order;
the data are the measured targets of the database: the consonant and the vowel of syllable
``db.syllable`` of every pattern chain [C, V] * 4. The criterion is the sum of squared
differences between equation 2's targets for the same chains and the measured ones (SSE).

Two methods, same result type (:class:`FitResult`):

- :func:`fit_least_squares`: bounded non-linear least squares (scipy's trust-region
  reflective) with an exact Jacobian, from the seed's start (D = 1, I = each viseme's mean
  measured target) and ``starts - 1`` seeded random starts; the best is kept.
- :func:`fit_random_search`: the seed's own method, the baseline. From the same start, random
  variations of I and D are kept when the error falls; the step shrinks with the error. A
  budget in seconds and/or iterations stops it.

The Jacobian: a target is ``T = sum_m W_m I_m`` with normalised weights W, so dT/dI_v is the
weight sum of v's positions; dT/dD_v comes from a complex-step evaluation (D_v + ih at all of
v's positions; the weights are polynomials in D, so imag(T)/h is exact to rounding). Each
pattern chain holds two visemes, so one Jacobian costs two complex evaluations of 270 targets.

Identifiability: from the Jacobian J at the solution, the profile standard error of each
unknown (``sqrt((J^T J)^-1_jj)`` times the residual RMS, at least ``sigma_floor``). D_v is
flagged identifiable when three standard errors stay below ``d_tolerance`` (0.1), I_v when
they stay below ``i_tolerance`` (0.05); directions of J^T J below ``rcond`` are unidentified.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pipeline.inventory import CONSONANT_IDS, PARAM_RANGE, VISEME_IDS, VOWEL_IDS

NV = len(VISEME_IDS)
NC = len(CONSONANT_IDS)
D_MIN = 1e-3  # D = 0 for every viseme of a chain leaves its targets undefined
CHAIN_LENGTH = 8
#: scipy.optimize.least_squares settings of the fit (trust-region reflective)
LEAST_SQUARES = {"x_scale": 1.0, "ftol": 1e-10, "xtol": 1e-10, "gtol": 1e-10, "max_nfev": 200,
                 "tr_solver": "exact"}
#: identifiability: residual SD floor, and 3 standard errors at most this for D and I
SIGMA_FLOOR = 0.01
D_TOLERANCE = 0.1
I_TOLERANCE = 0.05


@dataclass
class Problem:
    """The fit's data for one parameter: each target row r is position ``pos[r]`` of chain
    ``chains[r]`` (viseme indices) with measured value ``y[r]``."""

    param: str
    chains: np.ndarray  # (R, L) int
    pos: np.ndarray  # (R,) int
    y: np.ndarray  # (R,)
    abort: int | None = None

    def __post_init__(self):
        self.chains = np.asarray(self.chains, int)
        self.pos = np.asarray(self.pos, int)
        self.y = np.asarray(self.y, float)
        R, L = self.chains.shape
        # distinct visemes of each row's chain ("slots") and where they sit
        slots = [sorted(set(row.tolist())) for row in self.chains]
        S = max(len(s) for s in slots) if slots else 1
        self.slot_vis = np.full((R, S), -1, int)
        for r, s in enumerate(slots):
            self.slot_vis[r, :len(s)] = s
        self.slot_mask = (self.chains[None, :, :] == self.slot_vis.T[:, :, None]) & \
                         (self.slot_vis.T[:, :, None] >= 0)  # (S, R, L)
        self.groups = []
        for n in np.unique(self.pos):
            rows = np.nonzero(self.pos == n)[0]
            contiguous = rows.size and rows[-1] - rows[0] + 1 == rows.size
            self.groups.append((int(n), slice(int(rows[0]), int(rows[-1]) + 1)
                                if contiguous else rows))
        self.observed = np.zeros(NV, bool)
        self.observed[np.unique(self.chains)] = True
        # every pattern chain [C, V] * 4 alternates two visemes: equation 2 then needs only the
        # two dominances per row (the fast path of predict)
        self.alternating = bool(R and L > 1 and S == 2 and
                                (self.chains[:, 0::2] == self.slot_vis[:, :1]).all() and
                                (self.chains[:, 1::2] == self.slot_vis[:, 1:2]).all())

    @property
    def n(self) -> int:
        return self.y.size


def problem_from_db(db, param: str, patterns_mask=None, abort: int | None = None) -> Problem:
    """The pattern chains and measured targets of ``db`` for ``param`` (optionally only the
    patterns where ``patterns_mask[c, v]`` is True)."""
    c, v, role, y = db.targets(param)
    if patterns_mask is not None:
        keep = np.asarray(patterns_mask, bool)[c, v]
        c, v, role, y = c[keep], v[keep], role[keep], y[keep]
    chains = np.empty((c.size, CHAIN_LENGTH), int)
    chains[:, 0::2] = c[:, None]
    chains[:, 1::2] = NC + v[:, None]
    pos = 2 * (int(db.syllable) - 1) + role
    return Problem(param, chains, pos, y, abort)


def _weights(prob: Problem, d: np.ndarray) -> np.ndarray:
    """Normalised weights W (..., R, L) of equation 2 for the rows' target positions.

    d: (..., R, L) dominance per chain position (real or complex)."""
    L = prob.chains.shape[1]
    W = np.zeros(d.shape, dtype=d.dtype)
    ab = L if prob.abort is None else int(prob.abort)
    for n, rows in prob.groups:  # rows: a slice when the group is contiguous (no copies)
        dg = d[..., rows, :]
        Wg = W[..., rows, :] if isinstance(rows, slice) else np.zeros(dg.shape, d.dtype)
        dn = dg[..., n]
        Wg[..., n] = dn
        share = 0.5 * (1.0 - dn)
        run = share
        for m in range(n + 1, min(L, n + ab + 1)):
            if m > n + 1:
                run = run * (1.0 - dg[..., m - 1])
            Wg[..., m] = run * dg[..., m]
        run = share
        for m in range(n - 1, max(-1, n - ab - 1), -1):
            if m < n - 1:
                run = run * (1.0 - dg[..., m + 1])
            Wg[..., m] = run * dg[..., m]
        if not isinstance(rows, slice):
            W[..., rows, :] = Wg
    W /= W.sum(axis=-1, keepdims=True)
    return W


def _alternating_weights(prob: Problem, da: np.ndarray, db_: np.ndarray):
    """Equation 2's weight sums ``(wa, wb)`` (..., R) of the two visemes of alternating chains
    (a at even positions, b at odd) from their dominances (real or complex)."""
    L = prob.chains.shape[1]
    ab = L if prob.abort is None else int(prob.abort)
    dt = np.result_type(da, db_)
    shape = np.broadcast_shapes(da.shape, db_.shape)
    da, db_ = np.broadcast_to(da, shape), np.broadcast_to(db_, shape)
    wa = np.zeros(shape, dt)
    wb = np.zeros(shape, dt)
    for n, rows in prob.groups:
        dA, dB = da[..., rows], db_[..., rows]
        sa = np.zeros(dA.shape, dt)
        sb = np.zeros(dA.shape, dt)
        dn = dA if n % 2 == 0 else dB
        (sa if n % 2 == 0 else sb)[...] += dn
        share = 0.5 * (1.0 - dn)
        for step in (1, -1):
            run = share
            stop = min(L, n + ab + 1) if step == 1 else max(-1, n - ab - 1)
            for m in range(n + step, stop, step):
                if m != n + step:
                    run = run * (1.0 - (dA if (m - step) % 2 == 0 else dB))
                if m % 2 == 0:
                    sa += run * dA
                else:
                    sb += run * dB
        wa[..., rows] = sa
        wb[..., rows] = sb
    return wa, wb


def _predict_alternating(prob: Problem, I: np.ndarray, D: np.ndarray) -> np.ndarray:
    """:func:`predict` for chains that alternate two visemes a (even positions) and b (odd):
    the same sums as equation 2, on (..., R) arrays instead of (..., R, L). About six times
    faster; the seed's random search spends its time here."""
    a, b = prob.slot_vis[:, 0], prob.slot_vis[:, 1]
    wa, wb = _alternating_weights(prob, D[..., a], D[..., b])
    return (wa * I[..., a] + wb * I[..., b]) / (wa + wb)


def predict(prob: Problem, I, D) -> np.ndarray:
    """Equation 2 targets (R,) of the problem's rows; I, D (24,) or batched (B, 24)."""
    I = np.asarray(I, float)
    D = np.asarray(D, float)
    if prob.alternating:
        return _predict_alternating(prob, I, D)
    d = D[..., prob.chains]
    W = _weights(prob, d)
    return (W * I[..., prob.chains]).sum(axis=-1)


def sse(prob: Problem, I, D) -> np.ndarray:
    r = predict(prob, I, D) - prob.y
    return (r * r).sum(axis=-1)


def residuals_and_jacobian(prob: Problem, x: np.ndarray):
    """Residuals (R,) and Jacobian (R, 48) at x = (I, D)."""
    I, D = x[:NV], x[NV:]
    h = 1e-30
    d = D[prob.chains]  # (R, L)
    dz = d[None, :, :] + 1j * h * prob.slot_mask  # (S, R, L)
    W = _weights(prob, dz)
    ideal = I[prob.chains]
    Tz = (W * ideal).sum(axis=-1)  # (S, R)
    T = Tz[0].real
    R = prob.n
    J = np.zeros((R, 2 * NV))
    rows = np.arange(R)
    Wr = W[0].real
    for s in range(prob.slot_vis.shape[1]):
        vis = prob.slot_vis[:, s]
        ok = vis >= 0
        wsum = (Wr * prob.slot_mask[s]).sum(axis=-1)
        # (row, viseme) pairs are distinct within one slot: plain fancy indexing suffices
        J[rows[ok], vis[ok]] += wsum[ok]
        J[rows[ok], NV + vis[ok]] += Tz[s].imag[ok] / h
    return T - prob.y, J


@dataclass
class FitResult:
    param: str
    I: np.ndarray  # (24,)
    D: np.ndarray  # (24,)
    sse: float
    rmse: float
    n_targets: int
    method: str  # "least_squares" or "random_search"
    starts: int
    time_s: float
    start_sse: list = field(default_factory=list)  # final SSE of each start
    identifiable: np.ndarray | None = None  # (24,) bool, for D
    I_identifiable: np.ndarray | None = None
    D_se: np.ndarray | None = None
    I_se: np.ndarray | None = None
    observed: np.ndarray | None = None  # (24,) bool: viseme occurs in the data
    info: dict = field(default_factory=dict)


def ideal_bounds(param: str, margin: float = 0.25):
    """Bounds of the ideals: the parameter's range widened by ``margin`` of its span each
    side (ideals are fictitious positions and may lie beyond what is reached)."""
    lo, hi = PARAM_RANGE[param]
    span = hi - lo
    return lo - margin * span, hi + margin * span


def seed_start(prob: Problem, param: str) -> np.ndarray:
    """The seed's start: D = 1, I = each viseme's mean measured target (a viseme without data:
    the mean target of its class, consonants or vowels)."""
    lo, hi = PARAM_RANGE[param]
    I = np.full(NV, 0.5 * (lo + hi))
    tv = prob.chains[np.arange(prob.n), prob.pos]
    for v in np.unique(tv):
        I[v] = prob.y[tv == v].mean()
    for cls in (slice(0, NC), slice(NC, NV)):
        seen = np.isin(np.arange(NV)[cls], tv)
        if seen.any():
            I[cls][~seen] = I[cls][seen].mean()
    return np.concatenate([I, np.ones(NV)])


def _fill_unobserved(x: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Visemes without data take their class's mean ideal and median dominance."""
    x = x.copy()
    for cls in (slice(0, NC), slice(NC, NV)):
        seen = observed[cls]
        if seen.any() and not seen.all():
            I, D = x[:NV][cls], x[NV:][cls]
            I[~seen] = I[seen].mean()
            D[~seen] = np.median(D[seen])
            x[:NV][cls], x[NV:][cls] = I, D
    return x


def _bounds(param, margin, d_min=D_MIN):
    ilo, ihi = ideal_bounds(param, margin)
    lb = np.concatenate([np.full(NV, ilo), np.full(NV, d_min)])
    ub = np.concatenate([np.full(NV, ihi), np.ones(NV)])
    return lb, ub


def identifiability(prob: Problem, x, rmse: float, sigma_floor: float = 0.01,
                    d_tolerance: float = 0.1, i_tolerance: float = 0.05, rcond: float = 1e-9):
    """Profile standard errors of I and D at ``x`` and identifiable flags (see module doc)."""
    _, J = residuals_and_jacobian(prob, x)
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    keep = s > rcond * max(s.max(initial=0.0), 1e-300)
    var = (Vt[keep].T ** 2 / s[keep] ** 2).sum(axis=1)
    null = (Vt[~keep].T ** 2).sum(axis=1) > 1e-8  # a share in a flat direction
    sigma = max(float(rmse), sigma_floor)
    se = np.where(null, np.inf, sigma * np.sqrt(var))
    I_se, D_se = se[:NV], se[NV:]
    obs = prob.observed
    return (obs & (3 * D_se <= d_tolerance), obs & (3 * I_se <= i_tolerance), D_se, I_se)


def _finish(prob, x, method, starts, t0, start_sse, opts, info=None) -> FitResult:
    I, D = x[:NV].copy(), x[NV:].copy()
    s = float(sse(prob, I, D))
    rmse = float(np.sqrt(s / max(prob.n, 1)))
    ident, iident, D_se, I_se = identifiability(
        prob, x, rmse, SIGMA_FLOOR, D_TOLERANCE, I_TOLERANCE)
    return FitResult(prob.param, I, D, s, rmse, prob.n, method, starts, time.perf_counter() - t0,
                     [float(v) for v in start_sse], ident, iident, D_se, I_se,
                     prob.observed.copy(), info or {})


def fit_least_squares(prob: Problem, starts: int = 8, seed: int = 7, margin: float = 0.25,
                      options: dict | None = None) -> FitResult:
    """Bounded least squares from the seed's start and ``starts - 1`` random starts."""
    from scipy.optimize import least_squares

    opts = dict(options or {})
    t0 = time.perf_counter()
    lb, ub = _bounds(prob.param, margin, D_MIN)
    rng = np.random.default_rng(seed)
    x0s = [np.clip(seed_start(prob, prob.param), lb, ub)]
    lo, hi = PARAM_RANGE[prob.param]
    for _ in range(max(int(starts), 1) - 1):
        x0s.append(np.concatenate([rng.uniform(lo, hi, NV), rng.uniform(0.05, 1.0, NV)]))
    # only the unknowns of visemes that occur in the data can move
    free = np.concatenate([prob.observed, prob.observed])
    cache = {}

    def full(z, base):
        x = base.copy()
        x[free] = z
        return x

    def fun(z, base):
        key = z.tobytes()
        if key not in cache:
            cache.clear()
            r, J = residuals_and_jacobian(prob, full(z, base))
            cache[key] = (r, J[:, free])
        return cache[key][0]

    def jac(z, base):
        fun(z, base)
        return cache[z.tobytes()][1]

    best, best_sse, start_sse, nfev = x0s[0], np.inf, [], 0
    for x0 in x0s:
        x0 = np.clip(x0, lb, ub)
        if prob.n == 0 or not free.any():
            start_sse.append(float(sse(prob, x0[:NV], x0[NV:])) if prob.n else 0.0)
            best = x0
            continue
        r = least_squares(fun, x0[free], jac=jac, bounds=(lb[free], ub[free]), method="trf",
                          args=(x0,), **LEAST_SQUARES)
        s = 2.0 * r.cost
        start_sse.append(s)
        nfev += r.nfev
        if s < best_sse:
            best, best_sse = full(r.x, x0), s
    best = _fill_unobserved(best, prob.observed)
    return _finish(prob, best, "least_squares", len(x0s), t0, start_sse, opts,
                   {"nfev": int(nfev), "ideal_bounds": list(ideal_bounds(prob.param, margin)),
                    "d_min": float(lb[NV])})


def fit_random_search(prob: Problem, seconds: float | None = 30.0,
                      iterations: int | None = None, seed: int = 7, margin: float = 0.25,
                      step0: float = 0.1, batch: int = 32, options: dict | None = None
                      ) -> FitResult:
    """The seed's random search (the baseline), from the seed's start.

    Each iteration draws ``batch`` variations of the current model (a random subset of the
    unknowns moved by normal steps of ``step`` times their bound span, clipped to the
    bounds) and keeps the best one if it lowers the SSE. ``step = step0 * sqrt(SSE/SSE_0)``:
    the variation shrinks with the error. Stops after ``seconds`` or ``iterations``.
    """
    opts = dict(options or {})
    if seconds is None and iterations is None:
        raise ValueError("random search needs a time or an iteration budget")
    t0 = time.perf_counter()
    lb, ub = _bounds(prob.param, margin, D_MIN)
    span = ub - lb
    rng = np.random.default_rng(seed)
    x = np.clip(seed_start(prob, prob.param), lb, ub)
    free = np.concatenate([prob.observed, prob.observed])  # unseen visemes cannot matter
    idx_free = np.nonzero(free)[0]
    if idx_free.size == 0 or prob.n == 0:
        return _finish(prob, x, "random_search", 1, t0, [0.0], opts, {"iterations": 0,
                       "accepted": 0, "batch": batch, "step0": step0, "evaluations": 0,
                       "budget_s": seconds, "budget_iterations": iterations})
    cur = float(sse(prob, x[:NV], x[NV:]))
    sse0 = max(cur, 1e-300)
    it = accepted = 0
    while True:
        if iterations is not None and it >= iterations:
            break
        if seconds is not None and time.perf_counter() - t0 >= seconds:
            break
        it += 1
        step = step0 * np.sqrt(cur / sse0)
        # each variation moves 1..4 unknowns chosen at random (the k smallest of random keys)
        k = rng.integers(1, 5, size=(batch, 1))
        keys = rng.random((batch, idx_free.size))
        move = np.argsort(np.argsort(keys, axis=1), axis=1) < k
        X = np.repeat(x[None, :], batch, axis=0)
        X[:, idx_free] += np.where(move, step * span[idx_free]
                                   * rng.standard_normal((batch, idx_free.size)), 0.0)
        np.clip(X, lb, ub, out=X)
        s = sse(prob, X[:, :NV], X[:, NV:])
        b = int(np.argmin(s))
        if s[b] < cur:
            x, cur = X[b], float(s[b])
            accepted += 1
    x = _fill_unobserved(x, prob.observed)
    return _finish(prob, x, "random_search", 1, t0, [cur], opts,
                   {"iterations": it, "accepted": accepted, "batch": batch, "step0": step0,
                    "evaluations": it * batch, "budget_s": seconds,
                    "budget_iterations": iterations})


def db_from_model(I: dict, D: dict, noise: float = 0.0, seed: int = 0, syllable: int = 3,
                  present=None, speaker: str = "model"):
    """A :class:`PatternDB` whose targets are equation 2's for the pattern chains of the model
    ``I[param], D[param]`` (24,) plus normal noise of SD ``noise`` (normalised units).

    For tests, benchmarks and checks of the fit against a known truth."""
    from pipeline.patterndb import SHAPE, PatternDB

    rng = np.random.default_rng(seed)
    present = np.ones(SHAPE, bool) if present is None else np.asarray(present, bool)
    ci, vi = np.meshgrid(np.arange(NC), np.arange(len(VOWEL_IDS)), indexing="ij")
    chains = np.empty(SHAPE + (CHAIN_LENGTH,), int)
    chains[..., 0::2] = ci[..., None]
    chains[..., 1::2] = NC + vi[..., None]
    n = 2 * (syllable - 1)
    P_CV, P_VC = {}, {}
    for p in I:
        prob = Problem(p, chains.reshape(-1, CHAIN_LENGTH), np.full(ci.size, n), np.zeros(ci.size))
        tc = predict(prob, I[p], D[p]).reshape(SHAPE)
        prob.pos[:] = n + 1
        prob.groups = [(n + 1, slice(0, ci.size))]
        tv = predict(prob, I[p], D[p]).reshape(SHAPE)
        P_CV[p] = np.where(present, tc + noise * rng.standard_normal(SHAPE), np.nan)
        P_VC[p] = np.where(present, tv + noise * rng.standard_normal(SHAPE), np.nan)
    holes = {f"{CONSONANT_IDS[c]}-{VOWEL_IDS[v]}": "not generated"
             for c, v in zip(*np.nonzero(~present))}
    return PatternDB(speaker=speaker, P_CV=P_CV, P_VC=P_VC, present=present,
                     syllable=syllable, holes=holes, attrs={"generated": "db_from_model"})


# ---------------------------------------------------------------------------------------------
# model files: HDF5 (one group per parameter) and JSON

MODEL_FORMAT = "massy-dominance-model"


@dataclass
class DominanceModel:
    """I and D per parameter ((24,) each, ``inventory.VISEME_IDS`` order) and the fit's facts."""

    I: dict
    D: dict
    identifiable: dict = field(default_factory=dict)
    fits: dict = field(default_factory=dict)  # param -> dict of SSE, RMSE, method, ...
    meta: dict = field(default_factory=dict)  # db_sha256, code_version, speaker, ...

    @property
    def params(self) -> tuple:
        return tuple(self.I)


def _fit_record(res: FitResult) -> dict:
    arr = lambda a: None if a is None else np.asarray(a).tolist()  # noqa: E731
    return {"param": res.param, "I": arr(res.I), "D": arr(res.D),
            "identifiable": arr(res.identifiable),
            "I_identifiable": arr(res.I_identifiable), "D_se": arr(res.D_se),
            "I_se": arr(res.I_se), "observed": arr(res.observed), "sse": res.sse,
            "rmse": res.rmse, "n_targets": res.n_targets, "method": res.method,
            "starts": res.starts, "time_s": res.time_s, "start_sse": res.start_sse,
            "info": res.info}


def model_from_fits(fits, meta: dict) -> DominanceModel:
    """A :class:`DominanceModel` from FitResults or fit records (dicts)."""
    recs = {}
    for f in fits:
        rec = _fit_record(f) if isinstance(f, FitResult) else dict(f)
        recs[rec["param"]] = rec
    from pipeline.inventory import PARAMETERS

    order = {p: i for i, p in enumerate(PARAMETERS)}
    recs = dict(sorted(recs.items(), key=lambda kv: order.get(kv[0], len(order))))
    I = {p: np.asarray(r["I"], float) for p, r in recs.items()}
    D = {p: np.asarray(r["D"], float) for p, r in recs.items()}
    ident = {p: np.asarray(r["identifiable"], bool) for p, r in recs.items()
             if r.get("identifiable") is not None}
    return DominanceModel(I, D, ident, recs, dict(meta))


def _clean_json(obj):
    """Inf and NaN -> None so that the JSON is standard."""
    if isinstance(obj, dict):
        return {k: _clean_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean_json(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def model_to_json(model: DominanceModel) -> dict:
    params = {}
    for p in model.params:
        rec = dict(model.fits.get(p, {}))
        rec.update({"I": dict(zip(VISEME_IDS, map(float, model.I[p]))),
                    "D": dict(zip(VISEME_IDS, map(float, model.D[p])))})
        for k in ("identifiable", "I_identifiable", "observed", "D_se", "I_se"):
            if rec.get(k) is not None:
                rec[k] = dict(zip(VISEME_IDS, rec[k]))
        params[p] = rec
    return _clean_json({"format": MODEL_FORMAT, "format_version": 1, "visemes": list(VISEME_IDS),
                        "meta": model.meta, "parameters": params})


def save_model(path, model: DominanceModel, json_path=None) -> None:
    """Write the model as HDF5 (``/<param>/I``, ``D``, ``identifiable``, ``D_se``, ``I_se``,
    ``observed``; attrs ``sse``, ``rmse``, ``method``, ``starts``, ``time_s``, ``info_json``;
    root attrs ``format``, ``meta_json``) and, if ``json_path``, as JSON."""
    import json

    import h5py

    from pipeline.atomic import atomic_path, write_json

    with atomic_path(path, suffix=".tmp.h5") as tmp:
        with h5py.File(tmp, "w", track_order=True) as f:
            f.attrs["format"] = MODEL_FORMAT
            f.attrs["format_version"] = 1
            f.attrs["meta_json"] = json.dumps(_clean_json(model.meta), sort_keys=True,
                                              default=str)
            f.create_dataset("visemes", data=np.array(VISEME_IDS, dtype=h5py.string_dtype()))
            for p in model.params:
                g = f.create_group(p)
                rec = model.fits.get(p, {})
                g.create_dataset("I", data=np.asarray(model.I[p], float))
                g.create_dataset("D", data=np.asarray(model.D[p], float))
                for k in ("identifiable", "I_identifiable", "observed"):
                    if rec.get(k) is not None:
                        g.create_dataset(k, data=np.asarray(rec[k], bool))
                for k in ("D_se", "I_se"):
                    if rec.get(k) is not None:
                        g.create_dataset(k, data=np.asarray(rec[k], float))
                for k in ("sse", "rmse", "n_targets", "method", "starts", "time_s"):
                    if k in rec:
                        g.attrs[k] = rec[k]
                g.attrs["start_sse_json"] = json.dumps(rec.get("start_sse", []))
                g.attrs["info_json"] = json.dumps(_clean_json(rec.get("info", {})),
                                                  sort_keys=True, default=str)
    if json_path is not None:
        write_json(json_path, model_to_json(model))


def load_model(path) -> DominanceModel:
    """Read a model file (HDF5 from :func:`save_model`, or its JSON)."""
    import json
    from pathlib import Path

    from pipeline.errors import InputError

    path = Path(path)
    if path.suffix.lower() == ".json":
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise InputError(path, "file", "a dominance model (JSON)", str(e)) from None
        if doc.get("format") != MODEL_FORMAT:
            raise InputError(path, "'format'", repr(MODEL_FORMAT), repr(doc.get("format")))
        fits = []
        for p, rec in doc["parameters"].items():
            rec = dict(rec, param=p)
            for k in ("I", "D", "identifiable", "I_identifiable", "observed", "D_se", "I_se"):
                if isinstance(rec.get(k), dict):
                    rec[k] = [rec[k][v] if rec[k][v] is not None else np.inf
                              for v in VISEME_IDS]
            fits.append(rec)
        return model_from_fits(fits, doc.get("meta", {}))
    import h5py

    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise InputError(path, "file", "a dominance model (HDF5)", str(e)) from None
    with f:
        if f.attrs.get("format") != MODEL_FORMAT:
            raise InputError(path, "attribute 'format'", repr(MODEL_FORMAT),
                             repr(f.attrs.get("format")))
        vis = tuple(v.decode() if isinstance(v, bytes) else str(v) for v in f["visemes"][()])
        if vis != VISEME_IDS:
            raise InputError(path, "visemes", "the inventory's viseme order")
        fits = []
        for p in f:
            if not isinstance(f[p], h5py.Group):
                continue
            g = f[p]
            rec = {"param": p}
            for k in g:
                rec[k] = g[k][()].tolist()
            for k, v in g.attrs.items():
                if k == "start_sse_json":
                    rec["start_sse"] = json.loads(v)
                elif k == "info_json":
                    rec["info"] = json.loads(v)
                else:
                    rec[k] = v.item() if hasattr(v, "item") else v
            fits.append(rec)
        return model_from_fits(fits, json.loads(f.attrs.get("meta_json", "{}")))


def merge_models(paths) -> DominanceModel:
    """One model from per-parameter model files (same database and method)."""
    from pipeline.errors import InputError

    fits, meta = [], None
    for path in paths:
        m = load_model(path)
        if meta is None:
            meta = dict(m.meta)
        elif m.meta.get("db_sha256") != meta.get("db_sha256"):
            raise InputError(path, "meta db_sha256", f"the database of the other inputs "
                             f"({meta.get('db_sha256')})", m.meta.get("db_sha256"))
        for p in m.params:
            if any(r["param"] == p for r in fits):
                raise InputError(path, f"parameter {p}", "each parameter in one input only",
                                 "a second fit")
            fits.append(dict(m.fits[p], param=p))
    meta = dict(meta or {})
    meta.pop("param", None)
    meta["merged_from"] = [str(p) for p in paths]
    return model_from_fits(fits, meta)
