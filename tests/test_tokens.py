"""Phone sets, token contexts, the token pattern database, the chain fit and the evaluation by
utterance, on small made-up data."""

import numpy as np
import pytest

from pipeline import tokenfit as tf
from pipeline.errors import ConfigError, InputError
from pipeline.phonesets import builtin_names, load_phoneset
from pipeline.tokens import (build_token_db, chain_contexts, predict_patterns, token_columns,
                             viseme_means)


def test_builtin_phone_sets():
    assert set(builtin_names()) >= {"de_sampa", "en_arpabet", "en_mocha"}
    de = load_phoneset("de_sampa")
    assert len(de.consonants) == 9 and len(de.vowels) == 15
    assert de.lookup("aI") == ["a", "ih"] and de.lookup("ts") == ["t", "s"]
    assert de.lookup("h") == [] and de.lookup("?") == [] and de.lookup("a:") == ["a"]
    en = load_phoneset("en_arpabet")
    assert en.lookup("AH0") == ["schwa"] and en.lookup("AH1") == ["ah"]
    assert en.lookup("ah2") == ["ah"] and en.lookup("IY1") == ["i"] and en.lookup("ER0") == ["er"]
    assert en.lookup("EY1") == ["e", "ih"] and en.lookup("JH") == ["t", "sh"]
    assert en.lookup("HH") == [] and en.lookup("sp") == ["pause"] and en.lookup("DCL") == ["t"]
    assert en.lookup("DH") == ["th"] and en.lookup("W") == ["w"] and en.lookup("R") == ["r"]
    assert en.lookup("XYZ") is None
    with pytest.raises(InputError, match="phone set 'en_arpabet'"):
        en.to_visemes("XYZ", "f.lab", "segment 3")
    mo = load_phoneset("en_mocha")
    assert mo.visemes == en.visemes  # one English viseme set for both label sets
    assert [mo.lookup(x) for x in ("ii", "iy", "i", "@", "@@", "breath", "ou")] == [
        ["i"], ["i"], ["ih"], ["schwa"], ["er"], ["pause"], ["schwa", "uh"]]
    # every label of each English set maps to visemes of the set
    for ps in (en, mo):
        for vis in ps.table.values():
            assert all(v in ps.visemes or v == "pause" for v in vis)


def test_custom_phone_set_file(tmp_path):
    (tmp_path / "mine.yaml").write_text(
        "name: mine\nconsonants: {p: {phones: [p, b]}}\nvowels: {a: {phones: [a]}}\n"
        "split: {ai: [a, a]}\npauses: [sil]\n")
    ps = load_phoneset("mine.yaml", tmp_path)
    assert ps.consonants == ("p",) and ps.lookup("ai") == ["a", "a"]
    (tmp_path / "bad.yaml").write_text("consonants: {p: {phones: [p]}}\nvowels: {a: {}}\n"
                                       "split: {x: [p, q]}\n")
    with pytest.raises(ConfigError, match="split.x"):
        load_phoneset("bad.yaml", tmp_path)
    with pytest.raises(ConfigError, match="expected one of"):
        load_phoneset("klingon")


def _table(labels):
    ps = load_phoneset("en_arpabet")
    from pipeline.segments import map_visemes

    segs = [(0.1 * i, 0.1 * (i + 1), lab) for i, lab in enumerate(labels)]
    return map_visemes(segs, "t", lenient=True, phoneset=ps)


def test_contexts_of_consonants_and_vowels():
    # sp DH AH0 B ER1 sp HH IY1 XX S sp
    tab = _table(["sp", "DH", "AH0", "B", "ER1", "sp", "HH", "IY1", "XX", "S", "sp"])
    rows = [i for i, k in enumerate(tab["kind"]) if k != "pause"]
    cols, chain = token_columns(tab, rows)
    assert chain["chain_viseme"] == ["pause", "th", "schwa", "p", "er", "pause", "i", "s",
                                     "pause"]
    # transparent HH and unknown XX are rows without a token
    tok = dict(zip([tab["phone"][r] for r in rows], cols["token"]))
    assert tok["HH"] == -1 and tok["XX"] == -1 and tok["DH"] == 0 and tok["S"] == 5
    i = rows.index(3)  # B: between AH0 and ER1
    assert cols["left_vowel"][i] == "schwa" and cols["right_vowel"][i] == "er"
    assert cols["dist_left"][i] == 1 and cols["dist_right"][i] == 1
    i = rows.index(1)  # DH: after a pause, the vowel to its right only
    assert cols["left_vowel"][i] == "" and cols["right_vowel"][i] == "schwa"
    i = rows.index(7)  # IY1: the pause stops the left search (HH is transparent)
    assert cols["left_consonant"][i] == "" and cols["right_consonant"][i] == "s"
    c = chain_contexts(["C", "C", "V", "pause", "V", "C"])
    assert c["left"].tolist() == [-1, -1, 1, -1, -1, 4]
    assert c["right"].tolist() == [2, 2, -1, -1, 5, -1]


def _utt(chain, values, param="LJawH"):
    kinds = ["pause" if v == "pause" else ("V" if v in ("a", "i") else "C") for v in chain]
    tab = {"kind": kinds, "viseme": chain, "start_s": np.arange(len(chain)) * 0.1,
           "end_s": np.arange(1, len(chain) + 1) * 0.1, "phone": chain}
    rows = [i for i, k in enumerate(kinds) if k != "pause"]
    cols, ch = token_columns(tab, rows)
    t = {"pos": cols["chain_pos"], "viseme": [chain[r] for r in rows],
         "role": [kinds[r] for r in rows], f"value_{param}": np.asarray(values, float)}
    for k in ("left_vowel", "right_vowel", "left_consonant", "right_consonant", "dist_left",
              "dist_right"):
        t[k] = cols[k]
    return {"utterance": "u", "chain": chain, "kind": kinds, "tokens": t}


class _PS:
    consonants = ("p", "t")
    vowels = ("a", "i")
    name = "test"
    visemes = consonants + vowels


def test_token_db_weights_contexts_as_equation_1():
    # p between a (distance 1) and i (distance 2): weight 2/3 to P(p|a), 1/3 to P(p|i)
    u1 = _utt(["pause", "a", "p", "t", "i", "pause"], [0.5, 0.9, 0.7, 0.2])
    u2 = _utt(["pause", "p", "i", "pause"], [0.6, 0.3])
    db = build_token_db([u1, u2], _PS, params=("LJawH",))
    cv = db["P_CV"]["LJawH"]
    # P(p|a): the p of u1 alone (weight 2/3); P(p|i): p of u1 (1/3) and p of u2 (1)
    assert cv["count"][0, 0] == 1 and cv["weight"][0, 0] == pytest.approx(2 / 3)
    assert cv["median"][0, 0] == pytest.approx(0.9)
    assert cv["count"][0, 1] == 2 and cv["weight"][0, 1] == pytest.approx(4 / 3)
    assert cv["median"][0, 1] == pytest.approx(0.6)  # the heavier token is the median
    assert cv["count"][1, 0] == 1 and cv["count"][1, 1] == 1  # t: a at 2, i at 1
    vc = db["P_VC"]["LJawH"]
    assert vc["count"][0, 0] == 1 and np.isnan(vc["median"][1, 0])  # hole: no a next to t
    means = viseme_means([u1, u2], ("LJawH",))
    pred = predict_patterns(u1["chain"], u1["kind"], db, means, ("LJawH",))["LJawH"]
    assert pred[0] == 0.0 and pred[-1] == 0.0  # pauses neutral
    # p: (dr P(p|a) + dl P(p|i)) / (dl + dr) with dl = 1, dr = 2
    assert pred[2] == pytest.approx((2 * 0.9 + 1 * 0.6) / 3)


def _assert_matches_finite_differences(prob, x, J, columns, h=1e-6):
    """Columns of the Jacobian J against central differences of the prediction."""
    V = len(x) // 2
    for j in columns:
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        num = (tf.predict(prob, xp[:V], xp[V:]) - tf.predict(prob, xm[:V], xm[V:])) / (2 * h)
        assert np.abs(num - J[:, j]).max() < 1e-7


def test_chain_jacobian_and_recurrence_are_exact():
    ps = load_phoneset("en_arpabet")
    rng = np.random.default_rng(4)
    V = len(ps.visemes)
    I, D = {"LJawH": rng.uniform(0, 1, V)}, {"LJawH": rng.uniform(0.05, 1, V)}
    utts = tf.synthetic_utterances(12, ps.consonants, ps.vowels, I, D, seed=1,
                                   params=("LJawH",))
    for abort in (None, 3):
        prob = tf.chain_problem(utts, ps.visemes, "LJawH", abort)
        x = np.concatenate([I["LJawH"], D["LJawH"]])
        r, J = tf.residuals_and_jacobian(prob, x)
        if abort is None:
            assert np.abs(r).max() < 1e-12  # the windows reach the pauses: exact equation 2
        _assert_matches_finite_differences(prob, x, J, rng.choice(2 * V, 12, replace=False))


def _known_jaw_model(rng_seed, n_utterances, corpus_seed):
    """English visemes with a random LJawH model (I in 0.1-0.9, D in 0.1-1) and a corpus of
    utterances made from it with noise SD 0.005."""
    ps = load_phoneset("en_arpabet")
    rng = np.random.default_rng(rng_seed)
    V = len(ps.visemes)
    I, D = {"LJawH": rng.uniform(0.1, 0.9, V)}, {"LJawH": rng.uniform(0.1, 1, V)}
    utts = tf.synthetic_utterances(n_utterances, ps.consonants, ps.vowels, I, D, noise=0.005,
                                   seed=corpus_seed, params=("LJawH",))
    return ps, rng, V, I, D, utts


def test_chain_jacobian_with_missing_targets_and_the_reference_solver():
    ps, rng, V, I, D, utts = _known_jaw_model(7, 30, 8)
    for u in utts[::3]:  # tokens without a target still weigh on their neighbours
        u["tokens"]["value_LJawH"][::4] = np.nan
    prob = tf.chain_problem(utts, ps.visemes, "LJawH")
    assert not prob.all_tokens
    x = np.concatenate([I["LJawH"], D["LJawH"]])
    r, J = tf.residuals_and_jacobian(prob, x)
    _assert_matches_finite_differences(prob, x, J, rng.choice(2 * V, 8, replace=False))
    ours, ref = tf.fit_chains(prob), tf.fit_chains(prob, options={"solver": "trf"})
    assert ours.sse <= ref.sse * (1 + 1e-6)
    assert np.abs(ours.D - ref.D)[ours.identifiable].max() < 1e-3
    assert np.abs(ours.I - ref.I)[ours.I_identifiable].max() < 1e-3


def test_chain_fit_recovers_a_known_model_and_says_when_underdetermined():
    ps, rng, V, I, D, utts = _known_jaw_model(5, 80, 2)
    f = tf.fits_from_json(tf.fits_to_json(tf.fit_all(utts, ps.visemes, ("LJawH",))))["LJawH"]
    assert f.determined and f.identifiable.sum() >= 20
    assert np.abs(f.D - D["LJawH"])[f.identifiable].max() < 0.1
    assert np.abs(f.I - I["LJawH"])[f.I_identifiable].max() < 0.05
    one = tf.fit_chains(tf.chain_problem(utts[:1], ps.visemes, "LJawH"))
    assert not one.determined and "1 utterance" in one.reason
    none = tf.fit_chains(tf.chain_problem([], ps.visemes, "LJawH"))
    assert not none.determined and not none.identifiable.any()


def test_evaluation_by_utterance_on_a_known_model():
    from pipeline.uttereval import evaluate_utterances, folds, literature_lines

    ps = load_phoneset("en_arpabet")
    rng = np.random.default_rng(6)
    V = len(ps.visemes)
    params = ("LJawH", "TongueTipH")
    I = {p: rng.uniform(0.1, 0.9, V) for p in params}
    D = {p: rng.uniform(0.2, 1, V) for p in params}
    utts = tf.synthetic_utterances(20, ps.consonants, ps.vowels, I, D, noise=0.01, seed=3,
                                   mean_tokens=20, params=params)
    for u in utts:  # raw values (mm) for the physical errors
        t = u["tokens"]
        for p in params:
            t[f"raw_{p}"] = 10 * t[f"value_{p}"]
    norm = {"parameters": {p: {"usable": True, "raw_at": {"0": 0.0, "1": 10.0},
                               "units": "mm"} for p in params}}
    tracks = {}
    for u in utts:
        tt = np.arange(0, len(u["chain"]) * 0.1, 0.005)
        tr = {"t_s": tt}
        for p in params:
            fit = tf.ChainFit(p, ps.visemes, I[p], D[p], 0, 0, 0, 0, 0, None, None, None,
                              None, None, True)
            from pipeline.uttereval import trajectory

            tr[p] = trajectory(u, tf.predict_chain(u["chain"], ps.visemes, fit), tt)
            tr[f"raw_{p}"] = 10 * tr[p]
        tracks[u["utterance"]] = tr
    assert sorted(np.concatenate(folds(20, 5)).tolist()) == list(range(20))
    doc = evaluate_utterances(utts, tracks, norm, ps, k=4, params=params)
    rows = {(r["model"], r["param"]): r for r in doc["rows"]}
    for p in params:
        dom, means = rows[("dominance", p)], rows[("means", p)]
        assert dom["target_rmse"] < 0.02 and dom["target_rmse"] < means["target_rmse"] / 3
        assert dom["track_rmse"] < 0.02 and dom["track_r"] > 0.99
        assert dom["track_rmse_phys"] == pytest.approx(10 * dom["track_rmse"], rel=1e-6)
    assert "mm RMS (r = " in literature_lines(doc)[0]
    # every utterance held out once
    assert len(doc["folds"]) == 4
    assert sorted(sum(doc["folds"], [])) == sorted(str(u["utterance"]) for u in utts)
    assert "at least 2" in evaluate_utterances(utts[:1], tracks, norm, ps)["reason"]
