"""Speaker calibration from tokens (fast: tokens built from the geometry directly)."""

import numpy as np
import pytest

from pipeline.calibration import calibrate_llipr, estimate_coefficient, speaker_calibration
from pipeline.parameters import SEED_CALIBRATION


def _tokens(k_lip=0.8, k_tip=0.7, k_dorsum=0.45, n_ctx=15, seed=0, labiodental=True):
    """C-V-C-V... tokens: at a stop closure the articulator's own part is fixed, pulled a
    little (20 %) towards the neighbouring vowel; the jaw varies with the vowel."""
    rng = np.random.default_rng(seed)
    toks = []
    cons = ["p", "t", "k"] + (["f"] if labiodental else [])
    for c in cons:
        for v in range(n_ctx):
            vj = rng.uniform(-25, -12)  # the vowel's jaw Y
            own_v = {"lip": rng.uniform(-8, 2), "tip": rng.uniform(-5, 3),
                     "dor": rng.uniform(-4, 6)}
            sweep = f"{c}-{v}"
            for rep in range(4):
                jc = 0.7 * -10 + 0.3 * vj + 0.05 * rng.standard_normal()
                own_c = {"lip": 12 if c == "p" else 0, "tip": 14 if c == "t" else 0,
                         "dor": 12 if c == "k" else 0}
                for kind, j, own, vis in (("C", jc, {a: 0.8 * own_c[a] + 0.2 * own_v[a]
                                                     for a in own_c}, c),
                                          ("V", vj, own_v, "a")):
                    lift = 3.0 if vis == "f" else 0.0
                    ul = 10 - 0.2 * own["lip"] + lift
                    ll = ul + k_lip * j + 0.8 * own["lip"] + 10 + lift
                    toks.append({"sweep": sweep, "viseme": vis, "kind": kind,
                                 "jaw_y_mm": j, "upper_lip_y_mm": ul, "lower_lip_y_mm": ll,
                                 "tongue_tip_y_mm": k_tip * j + own["tip"],
                                 "tongue_dorsum_y_mm": k_dorsum * j + own["dor"]})
    return toks


def test_coefficients_from_closures():
    toks = _tokens()
    for k, true in (("lip_jaw", 0.8), ("tip_jaw", 0.7), ("dorsum_jaw", 0.45)):
        e = estimate_coefficient(toks, k)
        assert e["value"] == pytest.approx(true, abs=0.02), (k, e)
        assert e["se"] < 0.02 and e["loo_range"][0] <= e["value"] <= e["loo_range"][1]


def test_too_few_tokens_keep_the_seed_and_say_so():
    toks = [t for t in _tokens(n_ctx=1) if t["viseme"] != "k"]
    doc = speaker_calibration(toks, "estimate")
    assert doc["source"]["dorsum_jaw"] == "seed"
    assert doc["values"]["dorsum_jaw"] == SEED_CALIBRATION["dorsum_jaw"]
    assert any("dorsum_jaw: seed value kept (0 tokens of k" in f for f in doc["flags"])


def test_session_numbers_win_and_seed_mode():
    toks = _tokens()
    doc = speaker_calibration(toks, {"lip_jaw": 1.2})
    assert doc["values"]["lip_jaw"] == 1.2 and doc["source"]["lip_jaw"] == "session"
    assert doc["source"]["tip_jaw"] == "estimate"
    seed = speaker_calibration(toks, "seed")
    assert seed["values"] == SEED_CALIBRATION and set(seed["source"].values()) == {"seed"}


def test_llipr_threshold_between_labiodentals_and_the_rest():
    toks = _tokens()
    cal = calibrate_llipr(toks)
    ll = np.array([t["lower_lip_y_mm"] for t in toks]) / 10
    ul = np.array([t["upper_lip_y_mm"] for t in toks]) / 10
    prod = (ll + cal["shift_cm"]) * ul - cal["threshold_cm2"]
    lab = np.array([t["viseme"] == "f" for t in toks])
    assert (prod[lab] > 0).all() and (prod[~lab] < 0).all() and not cal["flags"]
    assert np.percentile(ll + cal["shift_cm"], 1) == pytest.approx(0.0, abs=1e-9)
    none = calibrate_llipr(_tokens(labiodental=False))
    assert "no labiodental tokens" in none["flags"][0]
