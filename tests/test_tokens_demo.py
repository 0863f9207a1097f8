"""The virtual speaker reading German sentences through ``snakemake all``: the dominance model
fitted to the utterance chains recovers the truth, and its held-out target error is at the
noise floor of the measured targets.

60 utterances (the 30 hand-written prompts and 30 generated ones, 2024 tokens): with the
5-fold evaluation every viseme of the corpus then has at least 3 training tokens in every
fold (the rarest, /9/, has 5 tokens). With the 30 hand-written prompts alone /9/ and /o/ have
one training token in some folds, and a held-out token predicted from one noisy token alone
misses by sqrt(2) x the noise, which is no measure of the model."""

import csv
import json

import numpy as np
import pytest
import yaml

from pipeline.inventory import VISEME_IDS

pytestmark = pytest.mark.slow

EMA = ("LJawH", "LipH", "TongueTipH", "TongueBackH", "LLipR")
UTTERANCES = 60
#: the fewest training tokens of any viseme in any fold of the held-out evaluation
MIN_TRAINING_TOKENS = 3


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from test_hardening import copy_project, snakemake

    proj = copy_project(tmp_path_factory.mktemp("tokens_demo"))
    cfg = proj / "sentences.yaml"
    cfg.write_text(yaml.safe_dump({
        "demo": {"enabled": True, "folder": "raw/demo", "video": False, "corpus": "sentences",
                 "utterances": UTTERANCES, "seed": 11},
        "lipwidth": {"enabled": False},
        "fit": {"starts": 2, "random_search_seconds": 3600, "random_search_iterations": 50}}))
    snakemake(proj, f"--configfile={cfg}", "all", timeout=1500)
    return proj


def _truth(proj):
    from pipeline.demo.simulate import load_ground_truth

    return load_ground_truth(next((proj / "raw" / "demo").rglob("ground_truth.h5")))


def test_chain_fit_recovers_the_truth(run):
    gt = _truth(run)
    fit = json.loads((run / "derived" / "demo" / "models" / "token_dominance.json").read_text())
    assert fit["determined"] and fit["unmeasured"] == ["LipW"]
    for p in EMA:
        r = fit["parameters"][p]
        I = np.array([r["I"][v] for v in VISEME_IDS])
        D = np.array([r["D"][v] for v in VISEME_IDS])
        It, Dt = np.asarray(gt["dominance"][p]["I"]), np.asarray(gt["dominance"][p]["D"])
        idd = np.array([r["identifiable"][v] for v in VISEME_IDS])
        idi = np.array([r["I_identifiable"][v] for v in VISEME_IDS])
        assert idd.sum() >= 18, p
        assert np.abs(D - Dt)[idd].max() <= 0.1, p
        assert idi.sum() >= 8, p
        if p == "LLipR":  # the labiodentals' retraction, the one viseme LLipR is about
            assert idi[VISEME_IDS.index("f")]
        assert np.abs(I - It)[idi].max() <= 0.05, p


def _tokens(proj):
    with open(proj / "derived" / "demo" / "tokens.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _noise_floor(proj, gt):
    """RMSE of the measured token targets against the true ones, per parameter."""
    rows = _tokens(proj)
    err = {p: [] for p in EMA}
    for r in rows:
        tok = gt["sweeps"][r["utterance"]]["tokens"]
        vis = [v.decode() if isinstance(v, bytes) else str(v) for v in tok["viseme"]]
        k = int(np.argmin(np.abs(np.asarray(tok["start_s"]) - float(r["start_s"]))))
        assert vis[k] == r["viseme"] and abs(tok["start_s"][k] - float(r["start_s"])) < 2e-3
        for p in EMA:
            err[p].append(float(r[p]) - float(tok[f"target_{p}"][k]))
    return {p: float(np.sqrt(np.mean(np.square(e)))) for p, e in err.items()}


def test_held_out_targets_at_the_noise_floor(run):
    gt = _truth(run)
    floor = _noise_floor(run, gt)
    ev = json.loads((run / "derived" / "demo" / "utterance_eval.json").read_text())
    assert ev["k"] == 5 and ev["n_utterances"] == UTTERANCES
    # what makes the held-out error a measure of the model: every viseme's ideal is learned
    # from several tokens in every fold
    toks = [(r["utterance"], r["viseme"]) for r in _tokens(run)]
    held = [set(f) for f in ev["folds"]]
    assert sorted(u for f in held for u in f) == sorted({u for u, _ in toks})
    for v in {v for _, v in toks}:
        n_train = [sum(1 for u, w in toks if w == v and u not in f) for f in held]
        assert min(n_train) >= MIN_TRAINING_TOKENS, (v, n_train)
    rows = {(r["model"], r["param"]): r for r in ev["rows"]}
    for p in EMA:
        dom = rows[("dominance", p)]["target_rmse"]
        assert dom <= 1.1 * floor[p], (p, dom, floor[p])
        # the context-free and pattern models are far above it (but for LLipR, all D = 1)
        if p != "LLipR":
            assert rows[("means", p)]["target_rmse"] > 3 * dom
            assert rows[("pattern", p)]["track_r"] < rows[("dominance", p)]["track_r"]
    html = (run / "reports" / "index.html").read_text()
    assert "Evaluation by utterance" in html and "mm RMS (r = " in html
