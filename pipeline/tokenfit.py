"""The dominance model (equation 2) fitted to the tokens of real utterance chains.

Per parameter the unknowns are I and D of every viseme of the phone set that has tokens; the
data are the tokens' measured targets, each predicted by equation 2 in its own utterance's
chain. Pauses are a neutral pseudo-viseme (ideal 0, dominance 1, not fitted): a dominance of 1
keeps its own ideal and shields everything beyond it, so a token's target depends only on the
visemes up to the nearest pause on each side. The fit is bounded least squares with the same
bounds and identifiability criterion as the pattern database's (:mod:`pipeline.fit`):
Levenberg-Marquardt steps on the normal equations (:func:`box_least_squares`); scipy's
trust-region reflective is kept as the reference solver (``options={"solver": "trf"}``),
which reaches the same minimum at several times the cost.

Cost. The positions of all pause-free stretches are laid out by level (the j-th position from
each stretch's end), so every side sum of equation 2 is a first-order recurrence done level by
level in O(longest stretch) vector steps over all stretches at once. With s = (1 - D_0)/2,
P_m = prod_{0<j<m} (1 - D_j) between the token and position m, G_m and E_m the sums of
P D I and P D beyond m on its side (the same recurrences), Num = D_0 I_0 + s (G + G'),
Den = D_0 + s (E + E') (both sides) and T = Num / Den, the exact derivatives are
dT/dI_m = s P_m D_m / Den (self: D_0 / Den), dT/dD_m = s P_m ((I_m - G_m) - T (1 - E_m)) / Den
(self: (I_0 - T - (G + G' - T (E + E')) / 2) / Den); summed per viseme they are again
recurrences, with three per-viseme channels (D, I - G, 1 - E) each side, so the Jacobian
(tokens x 2V) costs O(positions x V) with no per-token window. A solver step costs one
Jacobian, J^T J (2V x 2V) and a few residual evaluations: flat per token as the corpus grows.
With an abort distance each token's target is summed over a window of at most that many
positions each side (tokens grouped by window size) instead.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pipeline.fit import D_MIN, ideal_bounds

#: the solver's settings and the identifiability test's (``fit_chains(options=...)`` may
#: override them): the solver's tolerances and evaluation budget, the solver ("box_lm" or
#: scipy's "trf", the reference), the noise floor of the standard errors and the standard
#: errors that make D and I identifiable
SOLVER = {"d_min": D_MIN, "ftol": 1e-8, "xtol": 1e-8, "gtol": 1e-8, "max_nfev": 100,
          "solver": "box_lm", "sigma_floor": 0.01, "d_tolerance": 0.1, "i_tolerance": 0.05}
from pipeline.inventory import PARAM_RANGE, PARAMETERS

PAUSE = "pause"


@dataclass
class ChainProblem:
    """Tokens of one parameter in their chains. ``vis``: flat viseme index per position of
    all chains (0..V-1 visemes, V the pause, V+1 padding between chains); ``rows``: flat
    position of each token; ``y``: its measured target (the tokens are reordered to follow
    the stretch layout, which lets the Jacobian skip a gather when every position is a
    token)."""

    param: str
    visemes: tuple
    vis: np.ndarray
    rows: np.ndarray
    y: np.ndarray
    utterance: np.ndarray  # (R,) utterance index of each token
    K: int = 1

    abort: int | None = None

    def __post_init__(self):
        V = len(self.visemes)
        self.V = V
        self.observed = np.zeros(V, bool)
        tv = self.vis[self.rows]
        self.observed[np.unique(tv[tv < V])] = True
        self._stretch_layout()
        self.buckets = self._windows() if self.abort is not None else []

    def _stretch_layout(self):
        """The pause-free stretches of the flat chain as rows of a ragged layout by level:
        level j holds the j-th position from the end of every stretch at least j + 1 long,
        stretches longest first, so each level is a contiguous block whose rows continue
        the first rows of the level below (a position's right neighbour) and of the level
        above (its left neighbour). The tokens are put in the order of their rows."""
        V = self.V
        vis = self.vis
        inner = np.nonzero(vis < V)[0]
        self.lay = np.full(vis.size, -1)
        if not inner.size:
            self.level_start = np.zeros(1, int)
            self.pos_right = self.before = self.after = self.tok = np.zeros(0, int)
            self.end_right = self.end_left = np.zeros(0, int)
            self.beyond_right = self.beyond_left = np.zeros(0, int)
            self.cols3 = np.zeros((0, 3), int)
            self.all_tokens = True
            return
        new = np.ones(inner.size, bool)
        new[1:] = inner[1:] != inner[:-1] + 1
        first = np.nonzero(new)[0]
        length = np.diff(np.append(first, inner.size))
        sid = np.cumsum(new) - 1
        from_end = first[sid] + length[sid] - 1 - np.arange(inner.size)
        order = np.argsort(-length, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        count = np.bincount(length, minlength=length.max() + 1)[::-1].cumsum()[::-1][1:]
        self.level_start = np.concatenate([[0], np.cumsum(count)])
        self.lay[inner] = self.level_start[from_end] + rank[sid]
        self.pos_right = np.empty(inner.size, int)
        self.pos_right[self.lay[inner]] = inner
        # the barrier beyond each stretch, by rank (= row within a level)
        self.after = (inner[first] + length)[order]
        self.before = (inner[first] - 1)[order]
        ls = self.level_start
        # stretch ends: level 0 on the right; on the left the rows k >= count[j + 1] of
        # level j (their stretch has no level j + 1); and the barrier beyond each
        self.end_right = np.arange(ls[1])
        self.beyond_right = self.after
        above = np.append(count[1:], 0)
        self.end_left = np.concatenate([np.arange(ls[j] + above[j], ls[j + 1])
                                        for j in range(count.size)])
        self.beyond_left = self.before[np.concatenate([np.arange(above[j], count[j])
                                                       for j in range(count.size)])]
        w = vis[self.pos_right]
        self.cols3 = w[:, None] + np.array([0, V, 2 * V])[None, :]  # S's rows
        sort = np.argsort(self.lay[self.rows], kind="stable")
        self.rows, self.y, self.utterance = self.rows[sort], self.y[sort], self.utterance[sort]
        self.tok = self.lay[self.rows]
        self.all_tokens = bool(self.tok.size == inner.size)

    def _windows(self):
        """Token windows for an abort distance: each token's reach (the distance to the
        pause or chain end on each side, at most the abort distance) bounds the positions
        that can weigh on its target; tokens are grouped by their two reaches rounded up to
        powers of two, each group with its own window."""
        V = self.V
        barrier = np.nonzero(self.vis >= V)[0]
        j = np.searchsorted(barrier, self.rows)
        if self.rows.size:
            left = self.rows - barrier[np.maximum(j - 1, 0)]
            right = barrier[np.minimum(j, barrier.size - 1)] - self.rows
        else:
            left = right = np.zeros(0, int)
        sizes = []
        for reach in (left, right):
            reach = np.maximum(np.minimum(reach, int(self.abort)), 1)
            sizes.append(np.minimum(2 ** np.ceil(np.log2(reach)).astype(int),
                                    max(int(self.K), 1)))
        buckets = []
        for Kl, Kr in sorted(set(zip(sizes[0].tolist(), sizes[1].tolist()))):
            sel = np.nonzero((sizes[0] == Kl) & (sizes[1] == Kr))[0]
            offs = np.arange(-Kl, Kr + 1)
            idx = self.rows[sel][None, :] + offs[:, None]
            w = self.vis[np.clip(idx, 0, self.vis.size - 1)]
            w[(idx < 0) | (idx >= self.vis.size)] = V + 1
            buckets.append(((int(Kl), int(Kr)), sel, np.ascontiguousarray(w)))
        return buckets

    @property
    def n(self) -> int:
        return self.y.size


def chain_problem(utts: list[dict], visemes, param: str, abort: int | None = None) -> ChainProblem:
    """The problem of ``param`` from utterances (:func:`pipeline.tokens.utterances_from_targets`
    or any dicts with ``chain`` and ``tokens`` holding ``pos``, ``value_<param>``)."""
    return chain_problems(utts, visemes, (param,), abort)[param]


def chain_problems(utts: list[dict], visemes, params, abort: int | None = None) -> dict:
    """param -> :func:`chain_problem`, the utterances' chains read once for all."""
    vid = {v: i for i, v in enumerate(visemes)}
    V = len(visemes)
    parts, rows, uts = [np.array([V + 1])], [], []
    ys = {p: [] for p in params}
    off = 1
    longest = 1
    for k, u in enumerate(utts):
        ch = np.array([V if v == PAUSE else vid.get(v, V + 1) for v in u["chain"]], int)
        t = u["tokens"]
        pos = np.asarray(t["pos"], int)
        rows.append(off + pos)
        uts.append(np.full(pos.size, k))
        for p in params:
            ys[p].append(np.asarray(t[f"value_{p}"], float))
        # the longest stretch without a pause (or chain end) bounds the useful window
        brk = np.nonzero(ch >= V)[0]
        edges = np.concatenate([[-1], brk, [ch.size]])
        longest = max(longest, int(np.diff(edges).max(initial=1)))
        parts += [ch, np.array([V + 1])]
        off += ch.size + 1
    K = longest if abort is None else max(1, min(longest, int(abort)))
    cat = (lambda a, dt: np.concatenate(a).astype(dt) if a else np.zeros(0, dt))  # noqa: E731
    vis, rows, uts = np.concatenate(parts), cat(rows, int), cat(uts, int)
    inside = vis[rows] < V
    out = {}
    for p in params:
        y = cat(ys[p], float)
        ok = np.isfinite(y) & inside
        out[p] = ChainProblem(p, tuple(visemes), vis, rows[ok], y[ok], uts[ok], K, abort)
    return out


def _extended(I, D):
    """Ideals, dominances and (1 - D) with the pause (V: 0, 1, 0) and padding (V+1: no
    weight, and it stops the products) appended."""
    return (np.concatenate([I, [0.0, 0.0]]), np.concatenate([D, [1.0, 0.0]]),
            np.concatenate([1.0 - D, [0.0, 0.0]]))


def predict(prob: ChainProblem, I, D) -> np.ndarray:
    """Equation 2 targets (R,) of the problem's tokens."""
    I, D = np.asarray(I, float), np.asarray(D, float)
    if prob.abort is not None:
        return _evaluate(prob, I, D, False)[0]
    return _sweep(prob, I, D, False)[0]


def _neighbours(prob, right: bool):
    """(rows, their neighbour's rows) per level of the stretch layout, the far side first:
    each position's neighbour towards the ``right`` (or left) end of its stretch."""
    ls = prob.level_start
    out = []
    if right:
        for j in range(1, ls.size - 1):
            c = ls[j + 1] - ls[j]
            out.append((slice(ls[j], ls[j] + c), slice(ls[j - 1], ls[j - 1] + c)))
    else:
        for j in range(ls.size - 3, -1, -1):
            c = ls[j + 2] - ls[j + 1]
            out.append((slice(ls[j], ls[j] + c), slice(ls[j + 1], ls[j + 1] + c)))
    return out


def _sums(prob, d, q, I, right: bool, ext):
    """Each position's sums over one side beyond it, G_n = D_m I_m + (1 - D_m) G_m and
    E_n = D_m + (1 - D_m) E_m with m its neighbour on that side; at a stretch's end m is
    the pause (D 1, I 0) or nothing (chain end, unknown label)."""
    Ie, De, _ = ext
    ends = prob.end_right if right else prob.end_left
    b = prob.vis[prob.beyond_right if right else prob.beyond_left]
    g = np.zeros(d.size)
    e = np.zeros(d.size)
    e[ends] = De[b]
    g[ends] = De[b] * Ie[b]
    for n, m in _neighbours(prob, right):
        g[n] = d[m] * I[m] + q[m] * g[m]
        e[n] = d[m] + q[m] * e[m]
    return g, e


def _vector_sums(prob, q, x, right: bool, S):
    """Per viseme v and position n the sums over the positions m beyond n on one side of
    P_nm = prod_{n<j<m} (1 - D_j) times x_m (3 channels: D_m, I_m - G_m, 1 - E_m),
    restricted to vis_m = v, into ``S`` (3, V, rows: a position's sums are a column, so
    each level is a contiguous block of every row of S); B_n = x_m e_{vis_m} +
    (1 - D_m) B_m."""
    N = q.size
    S[:, :, prob.end_right if right else prob.end_left] = 0.0
    flat = S.reshape(-1)
    idx = prob.cols3
    for n, m in _neighbours(prob, right):
        np.multiply(S[:, :, m], q[m], out=S[:, :, n])
        flat[idx[m] * N + np.arange(n.start, n.stop)[:, None]] += x[m]
    return S


def _sweep(prob, I, D, jac: bool):
    """Targets (R,) and, with ``jac``, the exact Jacobian (R, 2V; a transposed view of a
    (2V, R) array) of the whole problem, from the sums over each side of every position of
    the stretch layout (no windows, so no abort distance)."""
    V = prob.V
    ext = _extended(I, D)
    Ie, De, Qe = ext
    n = prob.tok
    if not n.size:
        return np.zeros(0), (np.zeros((0, 2 * V)) if jac else None)
    w = prob.vis[prob.pos_right]
    d, q, iv = De[w], Qe[w], Ie[w]
    gr, er = _sums(prob, d, q, iv, True, ext)
    gl, el = _sums(prob, d, q, iv, False, ext)
    G, E = (gr + gl)[n], (er + el)[n]
    d0, I0 = d[n], iv[n]
    s = 0.5 * q[n]
    den = d0 + s * E
    T = (d0 * I0 + s * G) / den
    if not jac:
        return T, None
    # work arrays kept on the problem: the solver asks for many Jacobians of one size
    if getattr(prob, "_work", None) is None:
        prob._work = (np.empty((3, V, q.size)), np.empty((3, V, q.size)))
    B = _vector_sums(prob, q, np.stack([d, iv - gr, 1.0 - er], axis=1), True, prob._work[0])
    B += _vector_sums(prob, q, np.stack([d, iv - gl, 1.0 - el], axis=1), False,
                      prob._work[1])
    if not prob.all_tokens:
        B = B[:, :, n]
    inv = 1.0 / den
    sinv = s * inv
    Jt = np.empty((2 * V, n.size))
    np.multiply(B[0], sinv, out=Jt[:V])
    np.multiply(B[2], T, out=Jt[V:])
    np.subtract(B[1], Jt[V:], out=Jt[V:])
    Jt[V:] *= sinv
    r = np.arange(n.size)
    vt = w[n]
    Jt[vt, r] += d0 * inv
    Jt[V + vt, r] += (I0 - T - 0.5 * (G - T * E)) * inv
    return T, Jt.T


def _evaluate(prob, I, D, jac: bool):
    """Targets (R,) and, with ``jac``, the Jacobian (R, 2V), bucket by bucket."""
    I, D = np.asarray(I, float), np.asarray(D, float)
    ext = _extended(I, D)
    T = np.empty(prob.n)
    J = np.empty((prob.n, 2 * prob.V)) if jac else None
    for K, sel, w in prob.buckets:
        t, j = _evaluate_window(ext, w, K, prob.V, jac)
        T[sel] = t
        if jac:
            J[sel] = j
    return T, J


def _evaluate_window(ext, w, KK, V: int, jac: bool):
    """One bucket's targets and Jacobian. Window arrays are offset-major (Kl+Kr+1, R): row Kl
    is the token itself, Kl+k the k-th position to its right, Kl-k to its left (contiguous
    rows make the per-offset recurrences fast). With u_k = I_k - T and H_k the sum of
    P D u beyond offset k (H_k = D_{k+1} u_{k+1} + (1 - D_{k+1}) H_{k+1}):
    dT/dD_k = s P_k (u_k - H_k) / Den."""
    Ie, De, Qe = ext
    K, Kr = KK
    d, q, Iw = De[w], Qe[w], Ie[w]
    d0, I0 = d[K], Iw[K]
    s = 0.5 * (1.0 - d0)
    rd, rq, rI = d[K + 1:], q[K + 1:], Iw[K + 1:]
    ld, lq, lI = d[K - 1::-1], q[K - 1::-1], Iw[K - 1::-1]
    Pr = np.empty_like(rd)
    Pl = np.empty_like(ld)
    Pr[0] = 1.0
    Pl[0] = 1.0
    if Kr > 1:
        np.cumprod(rq[:-1], axis=0, out=Pr[1:])
    if K > 1:
        np.cumprod(lq[:-1], axis=0, out=Pl[1:])
    Prd, Pld = Pr * rd, Pl * ld
    den = d0 + s * (Prd.sum(0) + Pld.sum(0))
    T = (d0 * I0 + s * (np.einsum("kr,kr->r", Prd, rI) + np.einsum("kr,kr->r", Pld, lI))) / den
    if not jac:
        return T, None
    R = T.size
    inv = 1.0 / den
    sinv = s * inv
    dI = np.empty((K + Kr + 1, R))
    dD = np.empty((K + Kr + 1, R))
    dI[K] = d0 * inv
    dI[K + 1:] = Prd * sinv
    dI[K - 1::-1] = Pld * sinv
    ur, ul = rI - T, lI - T
    dD[K] = (I0 - T - 0.5 * (np.einsum("kr,kr->r", Prd, ur) +
                             np.einsum("kr,kr->r", Pld, ul))) * inv
    for (dd, qq, P, uu, out) in ((rd, rq, Pr, ur, dD[K + 1:]), (ld, lq, Pl, ul, dD[K - 1::-1])):
        H = np.zeros(R)
        du = dd * uu
        for k in range(dd.shape[0] - 1, -1, -1):
            out[k] = P[k] * (uu[k] - H) * sinv
            H = du[k] + qq[k] * H
    # sum the positions' derivatives onto the visemes (pauses and padding are not unknowns)
    ok = w < V
    r = np.broadcast_to(np.arange(R)[None, :], w.shape)[ok]
    base = r * (2 * V) + w[ok]
    J = np.bincount(np.concatenate([base, base + V]),
                    np.concatenate([dI[ok], dD[ok]]), minlength=R * 2 * V)
    return T, J.reshape(R, 2 * V)


def residuals_and_jacobian(prob: ChainProblem, x):
    """Residuals (R,) and their Jacobian (R, 2V: I then D of every viseme) at ``x``."""
    V = prob.V
    ev = _sweep if prob.abort is None else _evaluate
    T, J = ev(prob, np.asarray(x[:V], float), np.asarray(x[V:], float), True)
    return T - prob.y, J


@dataclass
class ChainFit:
    param: str
    visemes: tuple
    I: np.ndarray
    D: np.ndarray
    sse: float
    rmse: float
    n_tokens: int
    n_utterances: int
    time_s: float
    observed: np.ndarray
    identifiable: np.ndarray
    I_identifiable: np.ndarray
    D_se: np.ndarray
    I_se: np.ndarray
    determined: bool
    reason: str = ""
    info: dict = field(default_factory=dict)


def box_least_squares(fun, fun_jac, x0, lb, ub, ftol=1e-8, xtol=1e-8, gtol=1e-8,
                      max_nfev=100):
    """min ||fun(x)||^2 subject to lb <= x <= ub, by Levenberg-Marquardt steps on the normal
    equations (J^T J: unknowns x unknowns, so a step costs one pass over the tokens however
    many there are) restricted to the unknowns not held at a bound by the gradient, the step
    projected onto the box. ``fun_jac(x)`` -> (residuals, Jacobian). Stops when an accepted
    step lowers the cost by less than ``ftol`` of it, moves x by less than
    ``xtol`` (1 + |x|), or the projected gradient is below ``gtol``; or after ``max_nfev``
    residual evaluations. Returns x, the cost (half the SSE), the evaluation counts, the
    Jacobian at x and the reason it stopped."""
    x = np.clip(np.asarray(x0, float), lb, ub)
    r, J = fun_jac(x)
    nfev = njev = 1
    sse = float(r @ r)
    lam = 1e-3
    status = "max_nfev"
    while nfev < max_nfev:
        g = J.T @ r
        H = J.T @ J
        # held: at a bound with the gradient pushing outwards
        held = ((x <= lb) & (g > 0)) | ((x >= ub) & (g < 0))
        if np.abs(np.where(held, 0.0, g)).max(initial=0.0) <= gtol:
            status = "gtol"
            break
        f = ~held
        Hf, gf = H[np.ix_(f, f)], g[f]
        scale = np.maximum(np.diag(Hf), 1e-12 * max(float(np.diag(Hf).max()), 1e-300))
        while nfev < max_nfev:
            try:
                c = np.linalg.cholesky(Hf + lam * np.diag(scale))
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            step = np.zeros_like(x)
            step[f] = -np.linalg.solve(c.T, np.linalg.solve(c, gf))
            xn = np.clip(x + step, lb, ub)
            rn = fun(xn)
            nfev += 1
            sn = float(rn @ rn)
            if sn < sse:
                break
            lam *= 4.0
        else:
            break
        if sn >= sse:
            break
        dx = float(np.linalg.norm(xn - x))
        small_f = sse - sn <= ftol * sse
        small_x = dx <= xtol * (xtol + float(np.linalg.norm(x)))
        x, sse = xn, sn
        lam = max(lam / 3.0, 1e-12)
        r, J = fun_jac(x)
        njev += 1
        if small_f or small_x:
            status = "ftol" if small_f else "xtol"
            break
    return x, 0.5 * sse, nfev, njev, J, status


def start(prob: ChainProblem, d0: float = 1.0) -> np.ndarray:
    """The seed's start: I = each viseme's mean token target (unobserved: the mean of all),
    D = ``d0``."""
    V = prob.V
    tv = prob.vis[prob.rows]
    lo, hi = PARAM_RANGE[prob.param]
    I = np.full(V, float(np.mean(prob.y)) if prob.n else 0.5 * (lo + hi))
    if prob.n:
        s = np.bincount(tv, prob.y, minlength=V)
        c = np.bincount(tv, minlength=V)
        I = np.where(c > 0, s / np.maximum(c, 1), I)
    return np.concatenate([I, np.full(V, d0)])


def identifiability(prob: ChainProblem, x, rmse, sigma_floor=0.01, d_tolerance=0.1,
                    i_tolerance=0.05, rcond=1e-9, J_free=None):
    """As :func:`pipeline.fit.identifiability`, from this problem's Jacobian at ``x``
    (``J_free``: its columns of the observed visemes' I and D, when the solver has it)."""
    V = prob.V
    free = np.concatenate([prob.observed, prob.observed])
    se = np.full(2 * V, np.inf)
    if prob.n and free.any():
        # J^T J (unknowns x unknowns) instead of an SVD of J (tokens x unknowns): the same
        # singular directions, at a cost independent of the corpus size
        Jf = J_free if J_free is not None else residuals_and_jacobian(prob, x)[1][:, free]
        lam, Vt = np.linalg.eigh(Jf.T @ Jf)
        s = np.sqrt(np.clip(lam, 0.0, None))
        Vt = Vt.T
        keep = s > rcond * max(s.max(initial=0.0), 1e-300)
        var = (Vt[keep].T ** 2 / s[keep] ** 2).sum(axis=1)
        null = (Vt[~keep].T ** 2).sum(axis=1) > 1e-8
        sigma = max(float(rmse), sigma_floor)
        se[free] = np.where(null, np.inf, sigma * np.sqrt(var))
    I_se, D_se = se[:V], se[V:]
    obs = prob.observed
    return obs & (3 * D_se <= d_tolerance), obs & (3 * I_se <= i_tolerance), D_se, I_se


def fit_chains(prob: ChainProblem, starts: int = 1, margin: float = 0.25,
               options: dict | None = None) -> ChainFit:
    """Bounded least squares of I and D of the observed visemes (start D = 1 and, with
    ``starts`` > 1, D = 0.5, 0.25, ...; the best SSE is kept). Visemes without tokens keep the
    start (their class cannot be told here) and are flagged unobserved.

    ``determined`` is False (with the reason) when the data cannot fix the unknowns: fewer
    than two utterances, or fewer tokens than free unknowns."""
    opts = {**SOLVER, **(options or {})}
    t0, c0 = time.perf_counter(), time.process_time()
    V = prob.V
    ilo, ihi = ideal_bounds(prob.param, margin)
    d_min = float(opts["d_min"])
    lb = np.concatenate([np.full(V, ilo), np.full(V, d_min)])
    ub = np.concatenate([np.full(V, ihi), np.ones(V)])
    free = np.concatenate([prob.observed, prob.observed])
    n_utt = int(np.unique(prob.utterance).size)
    reasons = []
    if n_utt < 2:
        reasons.append(f"{n_utt} utterance{'s' if n_utt != 1 else ''} (at least 2 needed)")
    if prob.n < int(free.sum()):
        reasons.append(f"{prob.n} tokens for {int(free.sum())} unknowns")
    best, best_sse, nfev, start_sse = np.clip(start(prob), lb, ub), np.inf, 0, []
    best_J = None
    if prob.n and free.any():
        for k in range(max(1, int(starts))):
            x0 = np.clip(start(prob, 1.0 / 2 ** k), lb, ub)

            def full(z, x0=x0):
                x = x0.copy()
                x[free] = z
                return x

            # residuals alone for trial steps; the Jacobian only at accepted ones
            def f(z):
                x = full(z)
                return predict(prob, x[:V], x[V:]) - prob.y

            def fj(z):
                r, J = residuals_and_jacobian(prob, full(z))
                return r, (J if free.all() else J[:, free])

            if opts["solver"] == "trf":
                from scipy.optimize import least_squares

                r = least_squares(f, x0[free], jac=lambda z: fj(z)[1],
                                  bounds=(lb[free], ub[free]), method="trf", ftol=opts["ftol"],
                                  xtol=opts["xtol"], gtol=opts["gtol"],
                                  max_nfev=opts["max_nfev"], x_scale=1.0, tr_solver="lsmr")
                z, cost, n_f, J = r.x, r.cost, r.nfev, None
            else:
                z, cost, n_f, _, J, _ = box_least_squares(
                    f, fj, x0[free], lb[free], ub[free], opts["ftol"], opts["xtol"],
                    opts["gtol"], opts["max_nfev"])
            nfev += n_f
            s = 2.0 * cost
            start_sse.append(float(s))
            if s < best_sse:
                best = x0.copy()
                best[free] = z
                best_sse = s
                best_J = J
    I, D = best[:V].copy(), best[V:].copy()
    T = predict(prob, I, D) if prob.n else np.zeros(0)
    sse = float(((T - prob.y) ** 2).sum())
    rmse = float(np.sqrt(sse / max(prob.n, 1)))
    ident, iident, D_se, I_se = identifiability(
        prob, best, rmse, opts["sigma_floor"], opts["d_tolerance"], opts["i_tolerance"],
        J_free=best_J)
    prob._work = None  # the Jacobian's work arrays (tokens x 3V each side) are not kept
    if not prob.n:
        reasons.append("no tokens with a finite target")
    return ChainFit(prob.param, prob.visemes, I, D, sse, rmse, prob.n, n_utt,
                    time.perf_counter() - t0, prob.observed.copy(), ident, iident, D_se, I_se,
                    not reasons, "; ".join(reasons),
                    {"nfev": int(nfev), "window": int(prob.K), "start_sse": start_sse,
                     "cpu_s": time.process_time() - c0, "solver": opts["solver"],
                     "ideal_bounds": [ilo, ihi], "d_min": d_min})


_PROBLEMS: dict = {}  # the problems fit_all's forked workers inherit (not pickled to them)


def _fit_one(args):
    param, starts, options = args
    return fit_chains(_PROBLEMS[param], starts, options=options)


def fit_all(utts: list[dict], visemes, params=PARAMETERS, starts: int = 1,
            abort: int | None = None, processes: int = 1, options: dict | None = None) -> dict:
    """param -> :class:`ChainFit`, the parameters fitted in ``processes`` worker processes."""
    global _PROBLEMS
    _PROBLEMS = chain_problems(utts, tuple(visemes), tuple(params), abort)
    jobs = [(p, starts, options) for p in params]
    try:
        if processes > 1 and len(jobs) > 1:
            import multiprocessing as mp

            with mp.get_context("fork").Pool(min(processes, len(jobs))) as pool:
                fits = pool.map(_fit_one, jobs, chunksize=1)
        else:
            fits = [_fit_one(j) for j in jobs]
    finally:
        _PROBLEMS = {}
    return {f.param: f for f in fits}


def predict_chain(chain: list, visemes, fit: ChainFit) -> np.ndarray:
    """Equation 2 targets of every position of one chain (pauses: 0, the neutral)."""
    from pipeline.dominance import chain_targets, with_pause

    vid = {v: i for i, v in enumerate(visemes)}
    V = len(visemes)
    idx = np.array([V if v == PAUSE else vid[v] for v in chain], int)
    I, D = with_pause(fit.I, fit.D, 0.0, 1.0)
    return chain_targets(idx, I, D)


def fits_to_json(fits: dict, meta: dict | None = None) -> dict:
    def num(x):
        return None if not np.isfinite(x) else float(x)

    out = {"format": "massy-token-dominance", "meta": dict(meta or {}), "parameters": {}}
    for p, f in fits.items():
        vis = list(f.visemes)
        out["parameters"][p] = {
            "I": {v: num(x) for v, x in zip(vis, f.I)},
            "D": {v: num(x) for v, x in zip(vis, f.D)},
            "D_se": {v: num(x) for v, x in zip(vis, f.D_se)},
            "I_se": {v: num(x) for v, x in zip(vis, f.I_se)},
            "observed": {v: bool(x) for v, x in zip(vis, f.observed)},
            "identifiable": {v: bool(x) for v, x in zip(vis, f.identifiable)},
            "I_identifiable": {v: bool(x) for v, x in zip(vis, f.I_identifiable)},
            "sse": f.sse, "rmse": f.rmse, "n_tokens": f.n_tokens,
            "n_utterances": f.n_utterances, "time_s": f.time_s, "determined": f.determined,
            "reason": f.reason, "info": f.info}
    return out


def fits_from_json(doc: dict) -> dict:
    out = {}
    for p, r in doc["parameters"].items():
        vis = tuple(r["I"])
        arr = (lambda k, dt=float: np.array([np.inf if r[k][v] is None else r[k][v]  # noqa: E731
                                             for v in vis], dtype=dt))
        out[p] = ChainFit(p, vis, arr("I"), arr("D"), r["sse"], r["rmse"], r["n_tokens"],
                          r["n_utterances"], r["time_s"], arr("observed", bool),
                          arr("identifiable", bool), arr("I_identifiable", bool), arr("D_se"),
                          arr("I_se"), r["determined"], r["reason"], r.get("info", {}))
    return out


def synthetic_utterances(n_utterances: int, consonants, vowels, I: dict, D: dict,
                         noise: float = 0.0, seed: int = 0, mean_tokens: int = 40,
                         phrase_tokens: int = 12, params=PARAMETERS) -> list[dict]:
    """Utterances of random CV-like chains with pauses, their tokens' targets from equation 2
    of a known model (``I[param]``, ``D[param]`` in ``consonants + vowels`` order) plus normal
    noise of SD ``noise``: a corpus of known truth for tests and benchmarks."""
    rng = np.random.default_rng(seed)
    visemes = tuple(consonants) + tuple(vowels)
    nc = len(consonants)
    utts = []
    for k in range(n_utterances):
        n = max(2, int(rng.poisson(mean_tokens)))
        chain, kinds = [PAUSE], ["pause"]
        run = 0
        for _ in range(n):
            if run >= phrase_tokens and rng.random() < 0.3:
                chain.append(PAUSE)
                kinds.append("pause")
                run = 0
            # mostly alternating, with consonant clusters and vowel hiatus now and then
            want_c = (kinds[-1] != "C") if rng.random() < 0.8 else (kinds[-1] == "C")
            v = int(rng.integers(0, nc)) if want_c else nc + int(rng.integers(0, len(vowels)))
            chain.append(visemes[v])
            kinds.append("C" if v < nc else "V")
            run += 1
        chain.append(PAUSE)
        kinds.append("pause")
        pos = np.array([i for i, kd in enumerate(kinds) if kd != "pause"], int)
        t = {"pos": pos, "viseme": [chain[i] for i in pos], "role": [kinds[i] for i in pos]}
        from pipeline.tokens import chain_contexts

        ctx = chain_contexts(kinds)
        for side in ("left", "right"):
            m = ctx[side][pos]
            other = [chain[j] if j >= 0 else "" for j in m]
            t[f"{side}_vowel"] = [o if k == "C" else "" for o, k in zip(other, t["role"])]
            t[f"{side}_consonant"] = [o if k == "V" else "" for o, k in zip(other, t["role"])]
            t[f"dist_{side}"] = ctx[f"dist_{side}"][pos]
        start = np.arange(len(chain)) * 0.1  # 100 ms per viseme
        t["start_s"], t["end_s"] = start[pos], start[pos] + 0.1
        for p in params:
            fit = ChainFit(p, visemes, np.asarray(I[p], float), np.asarray(D[p], float), 0, 0,
                           0, 0, 0, np.ones(len(visemes), bool), None, None, None, None, True)
            T = predict_chain(chain, visemes, fit)[pos]
            t[f"value_{p}"] = T + noise * rng.standard_normal(T.size)
            t[f"true_{p}"] = T
        utts.append({"utterance": f"u{k:04d}", "chain": chain, "kind": kinds, "tokens": t,
                     "start_s": start, "end_s": start + 0.1})
    return utts
