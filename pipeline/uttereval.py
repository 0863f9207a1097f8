"""Evaluation by utterance: k-fold over utterances, targets and whole trajectories against the
measured parameter tracks (docs/TOKENS.md).

Folds: the utterances are shuffled (seeded) and dealt into k folds; every model is rebuilt
from the training utterances' tokens only. For each held-out utterance each model predicts
the targets of its chain from the labels alone (the visemes and their order), and the
trajectory from those targets and the labelled durations (holds of ``hold_fraction`` of each
viseme's interval and the C1 transitions of :mod:`pipeline.trajectory`; pauses at the
neutral 0). Models: ``means`` (each viseme's mean training target), ``pattern`` (equation 1
on the token database), ``dominance`` (equation 2, fitted to the training chains).

Measures per parameter: RMSE of the token targets and of the trajectory over the utterance's
speech span (first token's start to last token's end, where the measured track is valid), in
normalised units and in physical units (the predicted values turned back to raw units with
the corpus normalisation: mm, cm^2 for LLipR, px for LipW), and Pearson's r of the trajectory
samples pooled over the held-out utterances.
"""

from __future__ import annotations

import numpy as np

from pipeline.inventory import PARAMETERS

MODELS = ("means", "pattern", "dominance")
MM_PARAMS = ("LJawH", "LipH", "TongueTipH", "TongueBackH")


def folds(n: int, k: int, seed: int = 7) -> list[np.ndarray]:
    """Utterance indices of each of ``min(k, n)`` folds (seeded shuffle)."""
    order = np.random.default_rng(seed).permutation(n)
    k = max(1, min(int(k), n))
    return [np.sort(order[i::k]) for i in range(k)]


def _train(train: list[dict], phoneset, starts: int, processes: int, params, fit_options):
    from pipeline.tokenfit import fit_all
    from pipeline.tokens import build_token_db, viseme_means

    return {"means": viseme_means(train, params), "db": build_token_db(train, phoneset, params),
            "fits": fit_all(train, phoneset.visemes, params, starts=starts,
                            processes=processes, options=fit_options)}


def _chain_predictions(u: dict, models: dict, phoneset, params) -> dict:
    """model -> param -> (L,) targets of every position of the utterance's chain."""
    from pipeline.tokenfit import predict_chain
    from pipeline.tokens import predict_means, predict_patterns

    chain, kinds = u["chain"], u["kind"]
    # visemes the phone set does not hold cannot occur: chains hold only C, V and pauses
    out = {"means": predict_means(chain, kinds, models["means"], params),
           "pattern": predict_patterns(chain, kinds, models["db"], models["means"], params),
           "dominance": {p: predict_chain(chain, phoneset.visemes, models["fits"][p])
                         for p in params}}
    return out


def trajectory(u: dict, values: np.ndarray, t_s: np.ndarray, hold_fraction: float = 0.6):
    """The hold-and-transition track of one chain's targets ``values`` (L,) at ``t_s``."""
    from pipeline.trajectory import hold_intervals, track

    hs, he = hold_intervals(u["start_s"], u["end_s"], hold_fraction)
    return track(t_s, hs, he, values)


def _span(u: dict, t_s: np.ndarray) -> np.ndarray:
    t = u["tokens"]
    if not len(t["start_s"]):
        return np.zeros(t_s.shape, bool)
    return (t_s >= float(np.min(t["start_s"]))) & (t_s <= float(np.max(t["end_s"])))


def evaluate_utterances(utts: list[dict], tracks: dict, norm: dict, phoneset, k: int = 5,
                        seed: int = 7, starts: int = 1, processes: int = 1,
                        hold_fraction: float = 0.6, params=PARAMETERS,
                        fit_options: dict | None = None, keep_examples: int = 3) -> dict:
    """The k-fold evaluation. ``tracks``: utterance -> ``{"t_s", "<param>": normalised track}``
    (utterances without tracks are evaluated on targets only). Returns a JSON-able dict with
    ``rows`` (per model and parameter), ``literature`` (the four mm parameters' mean RMSE and
    r per model), ``examples`` (a few held-out utterances' measured and predicted tracks) and
    ``folds`` (the held-out utterances of each fold)."""
    from pipeline.normalise import denormalise

    n = len(utts)
    doc = {"n_utterances": n, "n_tokens": int(sum(len(u["tokens"]["viseme"]) for u in utts)),
           "k": 0, "seed": seed, "hold_fraction": hold_fraction, "models": list(MODELS),
           "rows": [], "examples": [], "literature": {}, "folds": []}
    if n < 2:
        doc["reason"] = (f"{n} utterance{'s' if n != 1 else ''}: a held-out evaluation needs "
                         f"at least 2")
        return doc
    fl = folds(n, k, seed)
    doc["k"] = len(fl)
    doc["folds"] = [[str(utts[i]["utterance"]) for i in f] for f in fl]
    acc = {(m, p): {"tgt_n": [], "tgt_p": [], "tgt_raw_n": [], "tgt_raw_p": [],
                    "trk_n": [], "trk_p": [], "trk_raw_n": [], "trk_raw_p": []}
           for m in MODELS for p in params}
    examples = []
    for test in fl:
        tset = set(test.tolist())
        train = [u for i, u in enumerate(utts) if i not in tset]
        models = _train(train, phoneset, starts, processes, params, fit_options)
        for i in test:
            u = utts[i]
            pred = _chain_predictions(u, models, phoneset, params)
            pos = np.asarray(u["tokens"]["pos"], int)
            tr = tracks.get(u["utterance"])
            ex = None
            if tr is not None and len(examples) < keep_examples:
                ex = {"utterance": u["utterance"], "t_s": [], "measured": {}, "predicted": {}}
            for p in params:
                meas = np.asarray(u["tokens"][f"value_{p}"], float)
                raw = np.asarray(u["tokens"][f"raw_{p}"], float)
                if p == "LLipR":
                    raw = np.maximum(raw, 0.0)  # below the labiodental threshold: truncated
                for m in MODELS:
                    v = pred[m][p][pos]
                    a = acc[(m, p)]
                    a["tgt_n"].append(meas)
                    a["tgt_p"].append(v)
                    a["tgt_raw_n"].append(raw)
                    a["tgt_raw_p"].append(np.asarray(denormalise(p, v, norm), float))
                if tr is None or p not in tr:
                    continue
                t = np.asarray(tr["t_s"], float)
                y = np.asarray(tr[p], float)
                yraw = np.asarray(tr.get(f"raw_{p}", np.full(y.shape, np.nan)), float)
                if p == "LLipR":
                    yraw = np.maximum(yraw, 0.0)
                sel = _span(u, t) & np.isfinite(y)
                if ex is not None:
                    ex["t_s"] = t[_span(u, t)].tolist()
                    ex["measured"][p] = np.where(np.isfinite(y), y, np.nan)[_span(u, t)].tolist()
                    ex["predicted"][p] = {}
                for m in MODELS:
                    trk = trajectory(u, pred[m][p], t, hold_fraction)
                    a = acc[(m, p)]
                    a["trk_n"].append(y[sel])
                    a["trk_p"].append(trk[sel])
                    a["trk_raw_n"].append(yraw[sel])
                    a["trk_raw_p"].append(np.asarray(denormalise(p, trk[sel], norm), float))
                    if ex is not None:
                        ex["predicted"][p][m] = trk[_span(u, t)].tolist()
            if ex is not None:
                examples.append(ex)
    units = {p: (norm.get("parameters", {}).get(p, {}).get("units") or "") for p in params}
    for m in MODELS:
        for p in params:
            a = {key: np.concatenate(v) if v else np.zeros(0) for key, v in acc[(m, p)].items()}
            row = {"model": m, "param": p, "units": units[p]}
            for what, name in (("tgt", "target"), ("trk", "track")):
                for sfx, meas, pred in (("", "n", "p"), ("_phys", "raw_n", "raw_p")):
                    x, y = a[f"{what}_{meas}"], a[f"{what}_{pred}"]
                    ok = np.isfinite(x) & np.isfinite(y)
                    row[f"{name}_rmse{sfx}"] = (float(np.sqrt(np.mean((x[ok] - y[ok]) ** 2)))
                                                if ok.any() else None)
                x, y = a[f"{what}_n"], a[f"{what}_p"]
                ok = np.isfinite(x) & np.isfinite(y)
                row[f"{name}_n"] = int(ok.sum())
                row[f"{name}_r"] = (float(np.corrcoef(x[ok], y[ok])[0, 1])
                                    if ok.sum() > 2 and np.std(x[ok]) > 0 and np.std(y[ok]) > 0
                                    else None)
            doc["rows"].append(row)
    for m in MODELS:
        rows = [r for r in doc["rows"] if r["model"] == m and r["param"] in MM_PARAMS]
        mm = [r["track_rmse_phys"] for r in rows if r["track_rmse_phys"] is not None]
        rr = [r["track_r"] for r in rows if r["track_r"] is not None]
        doc["literature"][m] = {"rmse_mm": float(np.mean(mm)) if mm else None,
                                "r": float(np.mean(rr)) if rr else None,
                                "params": [r["param"] for r in rows]}
    doc["examples"] = examples
    return doc


def literature_lines(doc: dict) -> list[str]:
    """The mean over the four mm parameters in the form of the literature's figures."""
    out = []
    for m, v in doc.get("literature", {}).items():
        if v.get("rmse_mm") is None:
            continue
        r = f"{v['r']:.2f}" if v.get("r") is not None else "n/a"
        out.append(f"{m}: {v['rmse_mm']:.3f} mm RMS (r = {r}), natural durations from the "
                   f"labels, mean over {', '.join(v['params'])}")
    return out


def plot_examples(doc: dict, path, params=MM_PARAMS) -> None:
    """Measured against predicted tracks of the held-out examples (a PNG, atomic)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipeline.atomic import atomic_path

    ex = doc.get("examples") or []
    ncol = max(1, len(ex))
    fig, axes = plt.subplots(len(params), ncol, figsize=(4.2 * ncol, 1.7 * len(params) + 0.6),
                             squeeze=False, sharex="col")
    colours = {"means": "#999999", "pattern": "#1f77b4", "dominance": "#d62728"}
    if not ex:
        for ax in axes.ravel():
            ax.axis("off")
        axes[0, 0].text(0.5, 0.5, doc.get("reason", "no held-out utterance with tracks"),
                        ha="center", va="center", transform=axes[0, 0].transAxes)
    for j, e in enumerate(ex):
        t = np.asarray(e["t_s"], float)
        for i, p in enumerate(params):
            ax = axes[i, j]
            if p in e["measured"]:
                ax.plot(t, np.asarray(e["measured"][p], float), color="k", lw=1.4,
                        label="measured")
                for m, y in e["predicted"].get(p, {}).items():
                    ax.plot(t, np.asarray(y, float), color=colours.get(m), lw=1.0, label=m)
            if j == 0:
                ax.set_ylabel(p, fontsize=8)
            if i == 0:
                ax.set_title(f"held out: {e['utterance']}", fontsize=9)
            ax.tick_params(labelsize=7)
        axes[-1, j].set_xlabel("t (s)", fontsize=8)
    if ex:
        axes[0, 0].legend(fontsize=6, loc="best")
    fig.tight_layout()
    with atomic_path(path, suffix=".tmp.png") as tmp:
        fig.savefig(tmp, dpi=80, format="png")
    plt.close(fig)
