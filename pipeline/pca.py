"""The seed's future work (section 5): PCA of the coil data and lip width vs lip protrusion.

- :func:`pca` reduces the articulator coil coordinates (head frame, mm) to principal
  components; :func:`component_parameter_correlation` says how each component relates to the
  six motion parameters, i.e. whether the seed's parameter set spans the coil data.
- :func:`width_protrusion_correlation` tests the seed's assumption of a negative correlation
  between lip spreading and protrusion: video lip width (px, wider = spread) against the
  articulograph's upper and lower lip x (mm, larger = protruded). Negative r supports it.

Pure functions on arrays; the report gathers the samples.
"""

from __future__ import annotations

import numpy as np

#: Coils whose x and y enter the PCA (the references are fixed by head correction).
ARTICULATOR_ROLES = ("upper_lip", "lower_lip", "jaw", "tongue_tip", "tongue_blade",
                     "tongue_dorsum")


def coil_features(pos_mm, roles, valid=None, use_roles=ARTICULATOR_ROLES):
    """``(X, names)``: per sample the x and y of each articulator coil present, mm.

    pos_mm: (n, coils, 2); roles: one per coil; valid: (n, coils) bool. Rows with any
    invalid or NaN entry are NaN (dropped later by :func:`pca`).
    """
    pos_mm = np.asarray(pos_mm, float)
    cols, names = [], []
    for r in use_roles:
        if r not in roles:
            continue
        c = list(roles).index(r)
        xy = pos_mm[:, c, :].copy()
        if valid is not None:
            xy[~np.asarray(valid)[:, c]] = np.nan
        cols += [xy[:, 0], xy[:, 1]]
        names += [f"{r}_x", f"{r}_y"]
    X = np.column_stack(cols) if cols else np.empty((pos_mm.shape[0], 0))
    return X, names


def pca(X, n_components: int | None = None) -> dict:
    """Covariance PCA (all features in mm, so not standardised) of the finite rows of ``X``.

    Returns ``mean`` (f,), ``components`` (k, f) unit rows, ``explained_variance`` (k,) mm^2,
    ``explained_ratio`` (k,), ``scores`` (n, k) with NaN for dropped rows, ``n_used``.
    """
    X = np.asarray(X, float)
    ok = np.isfinite(X).all(axis=1)
    n, f = X.shape
    if ok.sum() < max(2, f) or f == 0:
        raise ValueError(f"PCA needs at least {max(2, f)} complete samples, got {int(ok.sum())}")
    Xo = X[ok]
    mean = Xo.mean(axis=0)
    _, s, vt = np.linalg.svd(Xo - mean, full_matrices=False)
    var = s ** 2 / (len(Xo) - 1)
    k = len(var) if n_components is None else min(n_components, len(var))
    # sign convention: the largest loading of each component is positive (stable across runs)
    signs = np.sign(vt[np.arange(len(vt)), np.argmax(np.abs(vt), axis=1)])
    vt = vt * signs[:, None]
    scores = np.full((n, k), np.nan)
    scores[ok] = (Xo - mean) @ vt[:k].T
    return {"mean": mean, "components": vt[:k], "explained_variance": var[:k],
            "explained_ratio": var[:k] / var.sum(), "scores": scores, "n_used": int(ok.sum())}


def pearson(a, b) -> tuple[float, int]:
    """Pearson r of the pairs where both are finite, and how many pairs that was."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    n = int(ok.sum())
    if n < 3:
        return float("nan"), n
    x, y = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
    den = np.sqrt((x * x).sum() * (y * y).sum())
    return (float((x * y).sum() / den) if den > 0 else float("nan")), n


def component_parameter_correlation(scores, params: dict) -> tuple[np.ndarray, list[str]]:
    """``(r, names)``: r[k, j] = Pearson r of component k with parameter j (finite pairs)."""
    names = list(params)
    scores = np.asarray(scores, float)
    r = np.full((scores.shape[1], len(names)), np.nan)
    for j, p in enumerate(names):
        for k in range(scores.shape[1]):
            r[k, j] = pearson(scores[:, k], params[p])[0]
    return r, names


def components_for(ratio, fraction: float = 0.95) -> int:
    """How many components explain at least ``fraction`` of the variance."""
    c = np.cumsum(np.asarray(ratio, float))
    return int(np.searchsorted(c, fraction - 1e-12) + 1)


def width_protrusion_correlation(width_px, upper_lip_x_mm, lower_lip_x_mm) -> dict:
    """r of lip width with upper-lip x, lower-lip x and their mean (protrusion), with n.

    The seed assumed spreading (wide lips) goes with retraction: r < 0 supports it.
    """
    ul = np.asarray(upper_lip_x_mm, float)
    ll = np.asarray(lower_lip_x_mm, float)
    out = {}
    for name, x in (("upper_lip_x", ul), ("lower_lip_x", ll), ("mean_lip_x", (ul + ll) / 2)):
        r, n = pearson(width_px, x)
        out[name] = {"r": r, "n": n}
    return out
