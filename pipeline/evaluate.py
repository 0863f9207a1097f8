"""Cross-validated errors of the articulation models on held-out patterns.

Per parameter, each scheme splits the database's patterns into folds; each fold's patterns
are held out, the models are built from the rest, and the held-out targets (the C and the V of
syllable ``db.syllable``) are predicted:

- ``pattern``: equation 1 on the database without the held-out patterns (a held-out pattern
  is a hole there, so its prediction is the fill: the nearest context or the viseme's mean);
- ``dominance``: equation 2 refitted by least squares on the training patterns;
- ``seed``: the seed's random-search model evaluated as fitted (on all patterns: an
  in-sample figure, for comparison only);
- ``baseline``: context-free, each viseme's mean training target.

Schemes: ``kfold`` (k folds over the patterns, seeded) and ``lovo`` (leave one vowel out: all
patterns of a vowel held out; visemes without any training data get their class mean, and
the dominance model their seed start). Errors are RMSE over all held-out targets, and per role.
"""

from __future__ import annotations

import numpy as np

from pipeline.inventory import CONSONANT_IDS, PARAMETERS, VOWEL_IDS

MODELS = ("pattern", "dominance", "seed", "baseline")


def kfold_masks(present: np.ndarray, k: int = 5, seed: int = 7) -> list:
    """Held-out masks (9 x 15 bool) of k folds over the present patterns."""
    ci, vi = np.nonzero(present)
    order = np.random.default_rng(seed).permutation(ci.size)
    masks = []
    for part in np.array_split(order, min(k, max(ci.size, 1))):
        m = np.zeros(present.shape, bool)
        m[ci[part], vi[part]] = True
        masks.append(m)
    return masks


def lovo_masks(present: np.ndarray) -> list:
    """Held-out masks leaving one vowel's patterns out (vowels with data only)."""
    out = []
    for v in range(present.shape[1]):
        if present[:, v].any():
            m = np.zeros(present.shape, bool)
            m[:, v] = present[:, v]
            out.append(m)
    return out


def without(db, held_out: np.ndarray):
    """A copy of ``db`` with the held-out patterns turned into holes."""
    import copy

    d = copy.copy(db)
    d.present = db.present & ~held_out
    d.P_CV = {p: np.where(held_out, np.nan, db.P_CV[p]) for p in db.P_CV}
    d.P_VC = {p: np.where(held_out, np.nan, db.P_VC[p]) for p in db.P_VC}
    d.holes = dict(db.holes)
    return d


def _baseline(train, param, c, v, role):
    import warnings

    CV, VC = train.P_CV[param], train.P_VC[param]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a vowel without data: mean of nothing
        mc = np.nanmean(CV, axis=1) if np.isfinite(CV).any() else np.zeros(CV.shape[0])
        mv = np.nanmean(VC, axis=0) if np.isfinite(VC).any() else np.zeros(VC.shape[1])
    mc = np.where(np.isfinite(mc), mc, np.nanmean(CV) if np.isfinite(CV).any() else 0.0)
    mv = np.where(np.isfinite(mv), mv, np.nanmean(VC) if np.isfinite(VC).any() else 0.0)
    return np.where(role == 0, mc[c], mv[v])


def _pattern(train, param, c, v, role):
    from pipeline.patternmodel import PatternModel

    pm = PatternModel(train, (param,))
    n = 2 * (int(train.syllable) - 1)
    pred = np.empty(c.size)
    for i in range(c.size):
        chain = [CONSONANT_IDS[c[i]], VOWEL_IDS[v[i]]] * 4
        T, _ = pm.targets(chain)
        pred[i] = T[param][n + role[i]]
    return pred


def _folds(db, k: int, seed: int) -> list:
    """``[(scheme, held-out mask)]`` of both schemes, in order."""
    return ([("kfold", m) for m in kfold_masks(db.present, k, seed)]
            + [("lovo", m) for m in lovo_masks(db.present)])


def fold_errors(db, param: str, held, seed_model=None, seed: int = 7, starts: int = 4,
                fit_options: dict | None = None):
    """``(role, {model: errors})`` of one held-out fold, or None when it holds no target."""
    from pipeline.fit import fit_least_squares, predict, problem_from_db

    opts = dict(fit_options or {})
    margin = float(opts.get("ideal_margin", 0.25))
    test = problem_from_db(db, param, patterns_mask=held, abort=opts.get("abort"))
    if test.n == 0:
        return None
    c, vv = test.chains[:, 0], test.chains[:, 1] - len(CONSONANT_IDS)
    role, y = test.pos - 2 * (int(db.syllable) - 1), test.y
    train = without(db, held)
    err = {"baseline": _baseline(train, param, c, vv, role) - y,
           "pattern": _pattern(train, param, c, vv, role) - y}
    fit = fit_least_squares(problem_from_db(train, param, abort=opts.get("abort")),
                            starts=starts, seed=seed, margin=margin, options=opts)
    err["dominance"] = predict(test, fit.I, fit.D) - y
    if seed_model is not None:
        err["seed"] = predict(test, *seed_model) - y
    return role, err


def _rows(param: str, scheme: str, folds: list) -> list:
    """Rows of one parameter and scheme from its folds' ``fold_errors``."""
    folds = [f for f in folds if f is not None]
    if not folds:
        return []
    role = np.concatenate([f[0] for f in folds])
    rows = []
    for m in MODELS:
        parts = [f[1][m] for f in folds if m in f[1]]
        if not parts:
            continue
        e = np.concatenate(parts)
        rmse = lambda x: float(np.sqrt(np.mean(x * x))) if x.size else float("nan")  # noqa
        rows.append({"param": param, "scheme": scheme, "model": m, "rmse": rmse(e),
                     "rmse_C": rmse(e[role == 0]), "rmse_V": rmse(e[role == 1]),
                     "n": int(e.size), "folds": len(folds), "in_sample": m == "seed"})
    return rows


def evaluate_parameter(db, param: str, seed_model=None, k: int = 5, seed: int = 7,
                       starts: int = 4, fit_options: dict | None = None) -> list:
    """Rows ``{param, scheme, model, rmse, rmse_C, rmse_V, n, folds}`` for one parameter.

    seed_model: (I, D) of the seed's random-search model for this parameter, or None.
    """
    folds = _folds(db, k, seed)
    errs = [fold_errors(db, param, held, seed_model, seed, starts, fit_options)
            for _, held in folds]
    rows = []
    for scheme in ("kfold", "lovo"):
        rows += _rows(param, scheme, [e for (sc, _), e in zip(folds, errs) if sc == scheme])
    return rows


def _fold_job(job):
    db, param, held, seed_model, seed, starts, opts = job
    return fold_errors(db, param, held, seed_model, seed, starts, opts)


def evaluate(db, seed_model=None, params=PARAMETERS, k: int = 5, seed: int = 7,
             starts: int = 4, threads: int = 1, fit_options: dict | None = None) -> list:
    """Rows of :func:`evaluate_parameter` for every parameter, the folds of all parameters
    shared out over ``threads`` processes (one fold refit is the unit: even shares).

    seed_model: a :class:`pipeline.fit.DominanceModel` or None."""
    folds = _folds(db, k, seed)
    jobs, keys = [], []
    for p in params:
        sm = (seed_model.I[p], seed_model.D[p]) if seed_model is not None \
            and p in seed_model.I else None
        for scheme, held in folds:
            jobs.append((db, p, held, sm, seed, starts, fit_options))
            keys.append((p, scheme))
    if threads <= 1 or len(jobs) == 1:
        errs = [_fold_job(j) for j in jobs]
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=threads, mp_context=mp.get_context("fork")) as ex:
            errs = list(ex.map(_fold_job, jobs, chunksize=4))
    rows = []
    for p in params:
        for scheme in ("kfold", "lovo"):
            rows += _rows(p, scheme, [e for key, e in zip(keys, errs) if key == (p, scheme)])
    return rows


def seed_rows(db, seed_model, params=PARAMETERS, k: int = 5, seed: int = 7) -> list:
    """Rows of the seed model (fitted on all patterns, so in-sample) on the same held-out
    folds as :func:`evaluate`: its predictions only, no refit. With ``evaluate(db, None)``
    this gives what ``evaluate(db, seed_model)`` gives, in two parts that can run apart (the
    workflow cross-validates while the models are still being fitted)."""
    from pipeline.fit import predict, problem_from_db

    folds = _folds(db, k, seed)
    rows = []
    for p in params:
        if p not in seed_model.I:
            continue
        errs = []
        for scheme, held in folds:
            test = problem_from_db(db, p, patterns_mask=held)
            if test.n == 0:
                errs.append((scheme, None))
                continue
            role = test.pos - 2 * (int(db.syllable) - 1)
            e = predict(test, seed_model.I[p], seed_model.D[p]) - test.y
            errs.append((scheme, (role, {"seed": e})))
        for scheme in ("kfold", "lovo"):
            rows += _rows(p, scheme, [e for sc, e in errs if sc == scheme])
    return rows


def in_table_order(rows: list, params=PARAMETERS) -> list:
    """Cross-validated rows by parameter, scheme (k-fold, leave one vowel out) and model, as
    :func:`evaluate` orders them."""
    pi = {p: i for i, p in enumerate(params)}
    si = {"kfold": 0, "lovo": 1}
    mi = {m: i for i, m in enumerate(MODELS)}
    return sorted(rows, key=lambda r: (pi.get(r["param"], len(pi)), si.get(r["scheme"], 2),
                                       mi.get(r["model"], len(mi))))


def fitted_rows(db, model, name: str, params=PARAMETERS) -> list:
    """In-sample RMSE of a fitted model file on the whole database (scheme ``fitted``)."""
    from pipeline.fit import predict, problem_from_db

    rows = []
    for p in params:
        if p not in model.I:
            continue
        prob = problem_from_db(db, p)
        if prob.n == 0:
            continue
        e = predict(prob, model.I[p], model.D[p]) - prob.y
        role = prob.pos - 2 * (int(db.syllable) - 1)
        r = lambda x: float(np.sqrt(np.mean(x * x))) if x.size else float("nan")  # noqa: E731
        rows.append({"param": p, "scheme": "fitted", "model": name, "rmse": r(e),
                     "rmse_C": r(e[role == 0]), "rmse_V": r(e[role == 1]), "n": int(e.size),
                     "folds": 0, "in_sample": True})
    return rows


def plot(rows: list, path) -> None:
    """Grouped bars: RMSE per parameter and model, one panel per scheme."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipeline.atomic import atomic_path

    schemes = [s for s in ("kfold", "lovo", "fitted") if any(r["scheme"] == s for r in rows)]
    # no rows (a corpus without patterns, e.g. only read sentences): one empty panel
    fig, axes = plt.subplots(max(len(schemes), 1), 1, figsize=(9, 3.2 * max(len(schemes), 1)),
                             squeeze=False)
    if not schemes:
        axes[0, 0].axis("off")
        axes[0, 0].text(0.5, 0.5, "no patterns to evaluate", ha="center", va="center")
    for ax, s in zip(axes[:, 0], schemes):
        models = [m for m in dict.fromkeys(r["model"] for r in rows if r["scheme"] == s)]
        w = 0.8 / max(len(models), 1)
        for j, m in enumerate(models):
            vals = [next((r["rmse"] for r in rows if r["scheme"] == s and r["model"] == m
                          and r["param"] == p), np.nan) for p in PARAMETERS]
            in_sample = s != "fitted" and any(r["in_sample"] for r in rows
                                              if r["scheme"] == s and r["model"] == m)
            ax.bar(np.arange(len(PARAMETERS)) + (j - (len(models) - 1) / 2) * w, vals, w,
                   label=m + (" (as fitted, in-sample)" if in_sample else ""),
                   hatch="//" if in_sample else None)
        top = max((r["rmse"] for r in rows if r["scheme"] == s and np.isfinite(r["rmse"])),
                  default=1.0)
        ax.set_ylim(0, 1.3 * top)  # room for the legend above the bars
        ax.set_xticks(np.arange(len(PARAMETERS)), PARAMETERS)
        ax.set_ylabel("RMSE (normalised)")
        title = {"kfold": "held-out patterns (k-fold)", "lovo": "leave one vowel out",
                 "fitted": "in-sample (fitted model files)"}[s]
        ax.set_title(title)
        ax.legend(fontsize=8, ncol=len(models))
    fig.tight_layout()
    with atomic_path(path, suffix=".tmp.png") as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
