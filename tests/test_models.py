"""Viseme chains, equation 1 (pattern selection), equation 2 (dominance) and trajectories."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.dominance import chain_targets, dominance_targets, weights, with_pause
from pipeline.errors import InputError
from pipeline.inventory import (CONSONANT_IDS, NEUTRAL, PARAM_RANGE, PARAMETERS, VISEME_IDS,
                                VOWEL_IDS)
from pipeline.patterndb import SHAPE, PatternDB
from pipeline.patternmodel import PatternModel, pattern_targets
from pipeline.phonechain import parse_phone_text, viseme_chain
from pipeline.trajectory import frame_times, hold_intervals, track

CI = {c: i for i, c in enumerate(CONSONANT_IDS)}
VI = {v: i for i, v in enumerate(VOWEL_IDS)}
VX = {v: i for i, v in enumerate(VISEME_IDS)}


def random_db(seed=0, holes=()):
    rng = np.random.default_rng(seed)
    P_CV = {p: rng.uniform(*PARAM_RANGE[p], SHAPE) for p in PARAMETERS}
    P_VC = {p: rng.uniform(*PARAM_RANGE[p], SHAPE) for p in PARAMETERS}
    present = np.ones(SHAPE, bool)
    for c, v in holes:
        present[CI[c], VI[v]] = False
        for p in PARAMETERS:
            P_CV[p][CI[c], VI[v]] = np.nan
            P_VC[p][CI[c], VI[v]] = np.nan
    return PatternDB("test", P_CV, P_VC, present)


# --- viseme chains ---------------------------------------------------------------------------

def test_viseme_chain_maps_and_times():
    ch = viseme_chain([("_", 0.1), ("m", 0.08), ("a:", 0.12), ("h", 0.04), ("aI", 0.2),
                       ("ts", 0.1), ("ʃ", 0.05), ("a_loud", 0.1)])
    assert ch.visemes == ["pause", "p", "a", "a", "ih", "t", "s", "sh", "a"]
    # /h/ has no segment: its 40 ms lie between a: and the diphthong
    assert ch.end_s[2] == pytest.approx(0.30) and ch.start_s[3] == pytest.approx(0.34)
    # diphthong and affricate split in halves
    assert ch.end_s[3] - ch.start_s[3] == pytest.approx(0.1)
    assert ch.end_s[5] - ch.start_s[5] == pytest.approx(0.05)
    assert ch.duration_s == pytest.approx(0.79)
    assert list(ch.phone_index) == [0, 1, 2, 4, 4, 5, 5, 6, 7]


def test_viseme_chain_errors():
    with pytest.raises(InputError, match="positive duration"):
        viseme_chain([("a", 0.0)])
    with pytest.raises(InputError, match="positive duration"):
        viseme_chain([("a", -0.1)])
    with pytest.raises(InputError, match="XYZ"):
        viseme_chain([("a", 0.1), ("XYZ", 0.1)], "f.pho", lines=[3, 7])
    with pytest.raises(InputError, match="line 7"):
        viseme_chain([("a", 0.1), ("XYZ", 0.1)], "f.pho", lines=[3, 7])


def test_parse_pho():
    text = "; comment\n_ 50\nm 80 0 120 50 130 ; pitch\n\na: 120\n"
    phones, lines = parse_phone_text(text, "x.pho")
    assert phones == [("_", 0.05), ("m", 0.08), ("a:", 0.12)]
    assert lines == [2, 3, 5]
    with pytest.raises(InputError, match="line 2"):
        parse_phone_text("a 10\nb\n", "x.pho")
    with pytest.raises(InputError, match="line 1"):
        parse_phone_text("a ten\n", "x.pho")
    with pytest.raises(InputError, match="at least one"):
        parse_phone_text("; nothing\n\n", "x.pho")


# --- equation 1 ------------------------------------------------------------------------------

def test_atmo_exact():
    db = random_db(1)
    T, fb = pattern_targets(["a", "t", "p", "o"], db)
    for p in PARAMETERS:
        want = 2 / 3 * db.P_CV[p][CI["t"], VI["a"]] + 1 / 3 * db.P_CV[p][CI["t"], VI["o"]]
        assert T[p][1] == pytest.approx(want, abs=1e-15)
        # p: dl = 2 from a, dr = 1 from o
        want_p = 1 / 3 * db.P_CV[p][CI["p"], VI["a"]] + 2 / 3 * db.P_CV[p][CI["p"], VI["o"]]
        assert T[p][2] == pytest.approx(want_p, abs=1e-15)
        # vowels: a has only a right consonant context (t, distance 1)
        assert T[p][0] == db.P_VC[p][CI["t"], VI["a"]]
        assert T[p][3] == db.P_VC[p][CI["p"], VI["o"]]
    assert fb == []


def test_vowel_contexts_and_pause_breaks():
    db = random_db(2)
    T, fb = pattern_targets(["s", "i", "a", "l", "pause", "u", "pause"], db)
    p = "LipW"
    # i: consonant s at distance 1 left, l at distance 2 right
    want = (2 * db.P_VC[p][CI["s"], VI["i"]] + 1 * db.P_VC[p][CI["l"], VI["i"]]) / 3
    assert T[p][1] == pytest.approx(want)
    # l: vowel a on the left only; the pause breaks the context to u
    assert T[p][3] == db.P_CV[p][CI["l"], VI["a"]]
    # pauses: neutral; u between pauses: no context -> its mean over the database
    assert T[p][4] == NEUTRAL[p] and T[p][6] == NEUTRAL[p]
    assert T[p][5] == pytest.approx(np.mean(db.P_VC[p][:, VI["u"]]))
    assert any(f["kind"] == "no context" and f["viseme"] == "u" for f in fb)


def test_hole_falls_back_to_nearest_context():
    db = random_db(3)
    # make the column of 'e' a near copy of the column of 'i' and punch the hole t-i
    for p in PARAMETERS:
        db.P_CV[p][:, VI["e"]] = db.P_CV[p][:, VI["i"]] + 0.001
        db.P_CV[p][CI["t"], VI["i"]] = np.nan
        db.P_VC[p][CI["t"], VI["i"]] = np.nan
    db.present[CI["t"], VI["i"]] = False
    T, fb = pattern_targets(["t", "i"], db)
    assert T["LipH"][0] == db.P_CV["LipH"][CI["t"], VI["e"]]
    msgs = [f for f in fb if f["kind"] == "hole"]
    assert {(f["role"], f["viseme"], f["context"]) for f in msgs} == {("C", "t", "i"),
                                                                      ("V", "i", "t")}
    assert any("nearest context e" in f["used"] for f in msgs)


def test_hole_without_any_context_uses_mean():
    db = random_db(4)
    for p in PARAMETERS:
        db.P_CV[p][:, VI["y"]] = np.nan  # no data about y at all
        db.P_VC[p][:, VI["y"]] = np.nan
    db.present[:, VI["y"]] = False
    m = PatternModel(db)
    T, fb = m.targets(["k", "y"])
    assert T["LJawH"][0] == pytest.approx(np.nanmean(db.P_CV["LJawH"][CI["k"]]))
    # the vowel itself has no data: the mean of all vowel targets
    assert T["LJawH"][1] == pytest.approx(np.nanmean(db.P_VC["LJawH"]))
    assert len(fb) == 2


def test_repeated_pattern_chain_gives_pattern():
    db = random_db(5)
    for c, v in (("p", "a"), ("sh", "oeh"), ("l", "er")):
        T, _ = pattern_targets([c, v] * 4, db)
        for p in PARAMETERS:
            assert np.allclose(T[p][0::2], db.P_CV[p][CI[c], VI[v]])
            assert np.allclose(T[p][1::2], db.P_VC[p][CI[c], VI[v]])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from(VISEME_IDS + ("pause",)), min_size=1, max_size=30),
       st.integers(0, 1000))
def test_pattern_targets_in_range(chain, seed):
    db = random_db(seed % 7, holes=[("t", "a"), ("k", "u")])
    T, _ = PatternModel(db).targets(chain)
    for p in PARAMETERS:
        lo, hi = PARAM_RANGE[p]
        assert np.all((T[p] >= lo - 1e-12) & (T[p] <= hi + 1e-12))


# --- equation 2 ------------------------------------------------------------------------------

def test_dominance_hand_computed():
    I = np.array([0.0, 1.0, 0.0])
    D = np.array([0.5, 0.5, 0.5])
    T = dominance_targets([0, 1, 2], I, D)
    # B: 0.5*1 / (0.5 + 2 * 0.25*0.5) = 2/3
    assert T[1] == pytest.approx(2 / 3)
    # A: weights 0.5 (self), 0.25*0.5 (B), 0.25*0.5*0.5 (C): 0.125 / 0.6875
    assert T[0] == pytest.approx(0.125 / 0.6875)
    # abort after distance 1: C does not count
    assert dominance_targets([0, 1, 2], I, D, abort=1)[0] == pytest.approx(0.125 / 0.625)
    # a neighbour of dominance 1 shields what lies beyond it
    T = dominance_targets([0, 1, 2], np.array([0.0, 1.0, 5.0]), np.array([0.2, 1.0, 0.3]))
    assert T[0] == pytest.approx((0.4 * 1.0) / (0.2 + 0.4))
    assert T[1] == 1.0


def test_dominance_infinite_chain_weights_sum_to_one():
    D = np.array([0.3, 0.6])
    chain = np.tile([0, 1], 60)
    w = weights(chain, D)[0]
    assert w[60].sum() == pytest.approx(1.0, abs=1e-12)
    assert w[0].sum() < 1  # truncated at the chain's start: the denominator normalises


def test_dominance_padding_and_long_chain_agree():
    rng = np.random.default_rng(0)
    I, D = rng.uniform(0, 1, 24), rng.uniform(0.05, 1, 24)
    chains = rng.integers(0, 24, (5, 12))
    chains[2, 8:] = -1
    T = dominance_targets(chains, I, D)
    assert np.isnan(T[2, 8:]).all()
    assert np.allclose(T[2, :8], dominance_targets(chains[2, :8], I, D))
    long = rng.integers(0, 24, 400)
    assert np.allclose(chain_targets(long, I, D), dominance_targets(long, I, D), atol=1e-12)
    assert np.allclose(chain_targets(long, I, D, abort=4), dominance_targets(long, I, D, abort=4))
    # several parameters at once
    I2, D2 = np.vstack([I, 1 - I]), np.vstack([D, D[::-1]])
    both = chain_targets(long, I2, D2)
    assert np.allclose(both[1], dominance_targets(long, 1 - I, D[::-1]), atol=1e-12)


def test_pause_is_neutral_and_shields():
    I, D = with_pause(np.array([0.9, 0.1]), np.array([0.2, 0.3]), neutral=0.0)
    T = chain_targets([0, 2, 1], I, D)
    assert T[1] == 0.0
    assert T[0] == pytest.approx((0.2 * 0.9) / (0.2 + 0.4))  # only the pause beside it


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 40), st.sampled_from(PARAMETERS))
def test_dominance_targets_in_range_and_repeated_viseme(seed, L, param):
    rng = np.random.default_rng(seed)
    lo, hi = PARAM_RANGE[param]
    I, D = rng.uniform(lo, hi, 24), rng.uniform(0.01, 1, 24)
    T = chain_targets(rng.integers(0, 24, L), I, D)
    assert np.all((T >= lo - 1e-12) & (T <= hi + 1e-12))
    v = int(rng.integers(0, 24))
    assert np.allclose(chain_targets(np.full(L, v), I, D), I[v])


# --- trajectories ----------------------------------------------------------------------------

def test_holds_centred_sixty_percent():
    hs, he = hold_intervals([0.0, 1.0], [1.0, 1.5])
    assert np.allclose(hs, [0.2, 1.1]) and np.allclose(he, [0.8, 1.4])
    hs, he = hold_intervals([0.0, 1.0], [1.0, 1.5], hold_fraction=[1.0, 0.0])
    assert np.allclose(hs, [0.0, 1.25]) and np.allclose(he, [1.0, 1.25])


@pytest.mark.parametrize("rate", [100.0, 25.0, 200.0, 29.97])
def test_track_any_rate_c1(rate):
    start, end = np.array([0.0, 0.2, 0.35]), np.array([0.2, 0.35, 0.6])
    v = np.array([0.0, 1.0, 0.3])
    hs, he = hold_intervals(start, end)
    t = frame_times(0.6, rate)
    assert t.size == int(np.floor(0.6 * rate + 1e-9))
    y = track(t, hs, he, v)
    assert y.min() >= 0 and y.max() <= 1
    in_hold = (t >= hs[1]) & (t <= he[1])
    assert np.allclose(y[in_hold], 1.0)
    # C1: one-sided slopes agree at the hold edges (fine sampling)
    for edge in np.concatenate([hs[1:], he[:-1]]):
        e = 1e-6
        ya, yb, yc = track([edge - e, edge, edge + e], hs, he, v)
        assert abs((yb - ya) / e - (yc - yb) / e) < 1e-3
        assert abs(yc - ya) < 1e-5


def test_track_many_matches_track():
    from pipeline.trajectory import track_many

    rng = np.random.default_rng(3)
    dur = rng.uniform(0.03, 0.2, 40)
    end = np.cumsum(dur)
    start = end - dur
    hs, he = hold_intervals(start, end, 0.6)
    V = rng.uniform(0, 1, (3, 40))
    t = frame_times(end[-1] + 0.1, 100.0, t0_s=-0.05)
    Y = track_many(t, hs, he, V)
    for p in range(3):
        assert np.allclose(Y[p], track(t, hs, he, V[p]))


def test_lengthened_transitions_keep_every_target_at_the_phone_middle():
    from pipeline.trajectory import lengthen_transitions

    # short phones: 50 ms /f/ between two 60 ms neighbours, a long rest after
    start = np.array([0.0, 0.06, 0.11, 0.17])
    end = np.array([0.06, 0.11, 0.17, 0.5])
    v = np.array([0.0, 1.0, 0.0, 0.0])
    hs, he = hold_intervals(start, end)
    ls, le = lengthen_transitions(hs, he, v, 0.08, keep_fraction=0.3)
    # the transitions grow (here capped by the holds), the flat one is untouched
    assert np.all(ls[1:] - le[:-1] >= hs[1:] - he[:-1] - 1e-12)
    assert ls[1] - le[0] > hs[1] - he[0] and ls[3] - le[2] == pytest.approx(hs[3] - he[2])
    # each hold keeps at least its central 30 %
    mid, half = 0.5 * (hs + he), 0.15 * (he - hs)
    assert np.all(ls <= mid - half + 1e-12) and np.all(le >= mid + half - 1e-12)
    t = np.linspace(0, 0.5, 5001)
    y = track(t, ls, le, v)
    assert np.allclose(track(0.5 * (start + end), ls, le, v), v)
    assert y.min() >= 0 and y.max() <= 1
    # an already long transition is left alone; a large hold gives the whole shortfall
    ls, le = lengthen_transitions([0.0, 1.0], [0.9, 2.0], [0.0, 1.0], 0.08)
    assert np.allclose(ls, [0.0, 1.0]) and np.allclose(le, [0.9, 2.0])
    ls, le = lengthen_transitions([0.0, 1.0], [0.99, 2.0], [0.0, 1.0], 0.08)
    assert ls[1] - le[0] == pytest.approx(0.08) and le[0] == pytest.approx(0.955)
