"""The dominance model (seed 2.4, equation 2; docs/MODELS.md).

Per motion parameter each viseme v has an ideal position ``I[v]`` and a dominance
``D[v]`` in [0, 1], equal to the left and to the right. For the viseme at position n of a chain

    w_n     = D_n
    w_{n±k} = (1 - D_n)/2 * prod_{j=1..k-1} (1 - D_{n±j}) * D_{n±k}
    T_n     = sum_m w_m I_m / sum_m w_m

so a viseme of dominance 1 keeps its ideal and shields its neighbours from what lies beyond.
The denominator normalises truncated chains (chain ends, or the optional abort distance).

Chains are integer arrays of viseme indices into ``I`` and ``D`` (``inventory.VISEME_IDS``
order); ``-1`` is padding (ragged chains). Pauses can be given as an extra index whose ideal is
the neutral position and whose dominance is 1 (see :func:`with_pause`).
"""

from __future__ import annotations

import numpy as np

PAD = -1


def with_pause(I, D, neutral: float = 0.0, pause_dominance: float = 1.0):
    """Append the pause pseudo-viseme (index ``len(I)``): ideal ``neutral``, dominance 1."""
    return (np.append(np.asarray(I, float), neutral), np.append(np.asarray(D, float),
                                                                pause_dominance))


def weights(chains, D, abort: int | None = None) -> np.ndarray:
    """Weights ``w[c, n, m]`` of position m in the target of position n (unnormalised).

    chains: (n_chains, L) int, viseme indices, ``-1`` padding. D: (n_visemes,) in [0, 1].
    abort: maximum distance |m - n| that still contributes (None: the whole chain).
    """
    chains = np.atleast_2d(np.asarray(chains))
    D = np.asarray(D, dtype=float)
    pad = chains < 0
    d = np.where(pad, 0.0, D[np.where(pad, 0, chains)])  # (N, L); padding has no weight
    q = 1.0 - d
    N, L = d.shape
    w = np.zeros((N, L, L))
    idx = np.arange(L)
    w[:, idx, idx] = d
    share = 0.5 * q  # (1 - D_n) / 2, per n
    kmax = L - 1 if abort is None else min(int(abort), L - 1)
    # run[:, n] = prod_{j=1..k-1} (1 - D_{n+j}) for the current k (right), same to the left
    run_r = np.ones((N, L))
    run_l = np.ones((N, L))
    for k in range(1, kmax + 1):
        n_r = idx[: L - k]  # positions that have a neighbour k to the right
        if k > 1:
            run_r[:, n_r] *= q[:, n_r + k - 1]
            run_l[:, n_r + k] *= q[:, n_r + 1]
        w[:, n_r, n_r + k] = share[:, n_r] * run_r[:, n_r] * d[:, n_r + k]
        w[:, n_r + k, n_r] = share[:, n_r + k] * run_l[:, n_r + k] * d[:, n_r]
    return w


def dominance_targets(chains, I, D, abort: int | None = None) -> np.ndarray:
    """Targets ``T[c, n]`` of every position of every chain (equation 2); NaN at padding.

    chains: (n_chains, L) or (L,) int viseme indices. I, D: (n_visemes,).
    """
    chains_in = np.asarray(chains)
    chains2 = np.atleast_2d(chains_in)
    I = np.asarray(I, dtype=float)
    w = weights(chains2, D, abort)
    pad = chains2 < 0
    ideal = np.where(pad, 0.0, I[np.where(pad, 0, chains2)])
    num = np.einsum("cnm,cm->cn", w, ideal)
    den = w.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        T = num / den
    # a chain where every weight is 0 (all D = 0) has no defined target: take the plain mean
    bad = (den <= 0) & ~pad
    if bad.any():
        cnt = np.maximum((~pad).sum(axis=1, keepdims=True), 1)
        mean = (ideal.sum(axis=1, keepdims=True) / cnt).repeat(chains2.shape[1], axis=1)
        T[bad] = mean[bad]
    T[pad] = np.nan
    return T[0] if chains_in.ndim == 1 else T


def _suffix_recurrence(a, b, tol):
    """x_n = a_n + b_n x_{n+1} (x beyond the end = 0) for all n, by recursive doubling:
    log2(L) vector steps instead of a loop over the chain. a: (..., L), b: (P, L) with a's
    trailing shape. Stops once every remaining product of b is below ``tol``."""
    A = a.copy()
    B = b.copy()
    L = b.shape[-1]
    s = 1
    while s < L:
        if B.max(initial=0.0) < tol:
            break
        A[..., :L - s] += B[:, :L - s] * A[..., s:]
        B[:, :L - s] *= B[:, s:]
        B[:, L - s:] = 0.0
        s *= 2
    return A


def chain_targets(chain, I, D, abort: int | None = None, tol: float = 1e-12) -> np.ndarray:
    """Equation 2 for one long chain, without the (L, L) weight matrix of :func:`weights`.

    chain: (L,) int viseme indices (no padding). I, D: (n_visemes,) or (n_params, n_visemes)
    to do several parameters at once. Returns (L,) or (n_params, L).

    Without an abort distance the sums over each side obey a first-order recurrence
    (R_n = D_{n+1} I_{n+1} + (1 - D_{n+1}) R_{n+1}), solved by recursive doubling in
    O(L log L) vector work; it stops when every product of (1 - D) left is below ``tol``
    (what remains could change a target by at most ``tol`` times the largest ideal). With an
    abort distance the contributions are summed distance by distance up to it.
    """
    chain = np.asarray(chain, dtype=int)
    I = np.asarray(I, dtype=float)
    D = np.asarray(D, dtype=float)
    one = I.ndim == 1
    I2, D2 = np.atleast_2d(I), np.atleast_2d(D)
    L = chain.size
    if L == 0:
        return np.zeros(0) if one else np.zeros((I2.shape[0], 0))
    d = D2[:, chain]
    ideal = I2[:, chain]
    q = 1.0 - d
    share = 0.5 * q
    if abort is None:
        # a[0] numerator terms D I, a[1] denominator terms D; right side then left side
        di = np.stack([d * ideal, d])
        a = np.zeros_like(di)
        a[..., :-1] = di[..., 1:]
        b = np.zeros_like(q)
        b[:, :-1] = q[:, 1:]
        right = _suffix_recurrence(a, b, tol)
        a = np.zeros_like(di)
        a[..., :-1] = di[..., ::-1][..., 1:]
        b = np.zeros_like(q)
        b[:, :-1] = q[:, ::-1][:, 1:]
        left = _suffix_recurrence(a, b, tol)[..., ::-1]
        num = d * ideal + share * (right[0] + left[0])
        den = d + share * (right[1] + left[1])
    else:
        num = d * ideal
        den = d.copy()
        run_r = np.ones_like(d)
        run_l = np.ones_like(d)
        for k in range(1, min(int(abort), L - 1) + 1):
            n = L - k  # positions with a neighbour k to the right: [0, n); to the left: [k, L)
            if k > 1:
                run_r[:, :n] *= q[:, k - 1:L - 1]
                run_l[:, k:] *= q[:, 1:n + 1]
            w = share[:, :n] * run_r[:, :n] * d[:, k:]
            num[:, :n] += w * ideal[:, k:]
            den[:, :n] += w
            w = share[:, k:] * run_l[:, k:] * d[:, :n]
            num[:, k:] += w * ideal[:, :n]
            den[:, k:] += w
    with np.errstate(invalid="ignore", divide="ignore"):
        T = np.where(den > 0, num / np.where(den > 0, den, 1.0), ideal)
    return T[0] if one else T
