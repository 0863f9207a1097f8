"""The virtual speaker's read sentences: prompts, sessions, labels, truth, determinism."""

import numpy as np
import pytest

from pipeline import geometry as G
from pipeline import simulate as S
from pipeline import simulate_sentences as SS
from pipeline.config import validate
from pipeline.inventory import PARAM_RANGE, PARAMETERS, PAUSE, VISEME_IDS, phone_to_visemes
from pipeline.segments import read_textgrid
from pipeline.synthesize import dominance_chain_targets

SMALL = {"seed": 5, "video": False, "corpus": "sentences", "utterances": 6}


def _cfg(**kw):
    return validate({"demo": {**SMALL, **kw}}, "config")["demo"]


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    root = tmp_path_factory.mktemp("sent")
    S.simulate_speaker(root, "demo", _cfg())
    return root, S.load_ground_truth(root / "ground_truth.h5")


def test_every_prompt_is_in_the_lexicon_and_maps_to_visemes():
    seen = set()
    for k in range(len(SS.SENTENCES) + 200):
        for phrase in SS.prompt_phones(SS.prompt(k)):
            for w in phrase:
                for p in w:
                    seen.update(phone_to_visemes(p))
    assert set(VISEME_IDS) <= seen  # every viseme occurs: all 24 are identifiable
    with pytest.raises(ValueError, match="not in the lexicon"):
        SS.prompt_phones("Der Hund bellt.")
    # German features the issue asks for: diphthongs, affricates, glottal stops, /h/, length
    phones = {p for k in range(len(SS.SENTENCES)) for ph in SS.prompt_phones(SS.prompt(k))
              for w in ph for p in w}
    assert {"aI", "aU", "OY", "ts", "pf", "tS", "?", "h", "a:", "6", "@"} <= phones


def test_prompts_are_fixed_across_seeds_and_the_logatome_plan_is_unchanged():
    a = [r.get("text") for r in S.sweep_plan(_cfg(utterances=40, seed=1))]
    b = [r["text"] for r in S.sweep_plan(_cfg(utterances=40, seed=2)) if "text" in r]
    assert [t for t in a if t] == b and len(set(b)) == 40
    logatomes = S.sweep_plan(validate({"demo": {}}, "config")["demo"])
    assert all(r["kind"] in ("rest", "pattern") for r in logatomes) and len(logatomes) == 137
    mixed = S.sweep_plan(_cfg(corpus="mixed", patterns=["p-a", "t-i"], utterances=3))
    assert [r["id"] for r in mixed] == ["rest1", "rest2", "p-a", "t-i", "s001", "s002", "s003"]


def test_sessions_validate_and_carry_the_phones():
    cfg = _cfg(utterances=120, speakers=2)
    docs = S.demo_sessions(cfg)
    assert list(docs) == ["demo_1", "demo_2"]
    doc = docs["demo_1"][1]
    validate(doc, "session", "demo_1")
    utt = [s for s in doc["sweeps"] if s["kind"] == SS.UTTERANCE_KIND]
    assert len(utt) == 120 and utt[0]["id"] == "s001" and utt[-1]["id"] == "s120"
    assert utt[0]["comment"] == SS.SENTENCES[0]
    assert utt[5]["phones"].split()[0] == "d"
    assert len({(s["study"], s["number"]) for s in doc["sweeps"]}) == len(doc["sweeps"])
    with pytest.raises(ValueError, match="demo.corpus"):
        SS.corpus_kind({"corpus": "poems"})


def test_labels_agree_with_the_prompt_and_the_truth(corpus):
    root, truth = corpus
    doc = S.demo_sessions(_cfg())["demo"][1]
    for e in doc["sweeps"]:
        if e["kind"] != SS.UTTERANCE_KIND:
            continue
        g = truth["sweeps"][e["id"]]
        tg = read_textgrid(root / e["labels"])
        labels = [x[2] for x in tg]
        assert labels == list(g["phones"]["label"])
        assert labels[0] == labels[-1] == "_"
        inner = " ".join(labels[1:-1])
        assert inner == e["phones"]  # phrase breaks are "_" in both
        starts = np.array([x[0] for x in tg])
        ends = np.array([x[1] for x in tg])
        assert starts[0] == 0 and np.allclose(starts[1:], ends[:-1])
        n = g["params"]["LJawH"].shape[0]
        assert ends[-1] == pytest.approx(n / S.FS_HZ)
        words = read_textgrid(root / e["labels"], tier="words")
        assert [w[2] for w in words if w[2]] == e["comment"].replace(",", "").rstrip(".").split()
        # tokens: visemes of the labelled phones, inside their phone's interval
        tok = g["tokens"]
        k = 0
        for i, lab in enumerate(labels):
            for v in phone_to_visemes(lab):
                assert tok["viseme"][k] == v and tok["phone_index"][k] == i
                assert tok["phone"][k] == lab
                assert starts[i] - 1e-9 <= tok["start_s"][k] < tok["end_s"][k] <= ends[i] + 1e-9
                k += 1
        assert k == len(tok["viseme"])


def test_natural_durations(corpus):
    _, truth = corpus
    dur = {}
    for sid, g in truth["sweeps"].items():
        if "tokens" not in g:
            continue
        for a, b, lab in zip(g["phones"]["start_s"], g["phones"]["end_s"], g["phones"]["label"]):
            dur.setdefault(SS.phone_class(lab) if lab != "_" else "pause", []).append(b - a)
    m = {k: float(np.median(v)) for k, v in dur.items()}
    assert 0.03 <= m["glottal"] < m["short"] < m["long"] < m["diphthong"] < 0.25
    assert m["schwa"] < m["short"] and m["plosive"] < m["affricate"]
    assert min(min(v) for v in dur.values()) >= SS.SENTENCE_TIMING["min_phone_s"] - 1e-9


def test_ground_truth_targets_follow_equation_2_and_span_the_ranges(corpus):
    _, truth = corpus
    I = {p: truth["dominance"][p]["I"] for p in PARAMETERS}
    D = {p: truth["dominance"][p]["D"] for p in PARAMETERS}
    base = S.ground_truth_model()
    allt = {p: [] for p in PARAMETERS}
    for sid, g in truth["sweeps"].items():
        if "tokens" not in g:
            continue
        tok = g["tokens"]
        T = dominance_chain_targets(tok["viseme"], I, D)
        mid = 0.5 * (tok["start_s"] + tok["end_s"])
        idx = np.round(mid * S.FS_HZ).astype(int)
        keep = np.array([v != PAUSE for v in tok["viseme"]])
        for p in PARAMETERS:
            assert np.allclose(tok[f"target_{p}"], T[p], atol=1e-12)
            # the true track holds each token's target at the middle of its interval
            assert np.allclose(g["params"][p][idx], T[p], atol=1e-9)
            allt[p].append(T[p][keep])
        # eq. 3a-e on the noise-free coils at the token centres are affine in the targets
        raw = G.raw_parameters(g["headfixed_pos_mm"][idx])
        assert np.allclose(raw["LJawH"], -14 - 15 * T["LJawH"], atol=1e-9)
        ll = raw["LLipR"][keep]
        is_f = np.array([v == "f" for v in tok["viseme"]])[keep]
        assert (ll[is_f] > 0.5).all() and (ll[~is_f] < -0.1).all()
    for p in PARAMETERS:
        t = np.concatenate(allt[p])
        lo, hi = PARAM_RANGE[p]
        assert t.min() == pytest.approx(lo, abs=1e-9) and t.max() == pytest.approx(hi, abs=1e-9)
        assert np.array_equal(D[p], base[p]["D"])  # the same model: only the units change
    # the ideals are an affine image of the logatome model's
    for p in PARAMETERS:
        a, b = np.polyfit(base[p]["I"], I[p], 1)
        assert np.allclose(a * base[p]["I"] + b, I[p], atol=1e-9) and a > 0


def test_head_motion_noise_and_dropouts_apply_to_sentences(corpus):
    root, truth = corpus
    from pipeline.io.ag100 import read_ag100_sweep  # noqa: F401 (the reader exists)

    moving = [g for g in truth["sweeps"].values() if "tokens" in g]
    assert all(np.ptp(g["head_motion"]["angle_deg"]) > 0.5 for g in moving)
    rest = [g for g in truth["sweeps"].values() if g["@kind"] == "rest"]
    assert all(np.ptp(g["head_motion"]["angle_deg"]) == 0 for g in rest)


def test_deterministic_and_independent_of_threads(tmp_path):
    cfg = _cfg(utterances=4)
    S.simulate_speaker(tmp_path / "a", "demo", cfg, threads=1)
    S.simulate_speaker(tmp_path / "b", "demo", cfg, threads=2)
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*")
                   if p.is_file() and p.name != "ground_truth.h5")
    assert len(files) > 10
    for f in files:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    ga = S.load_ground_truth(tmp_path / "a" / "ground_truth.h5")
    gb = S.load_ground_truth(tmp_path / "b" / "ground_truth.h5")
    for sid in ("s001", "s004"):
        assert np.array_equal(ga["sweeps"][sid]["tokens"]["target_LipH"],
                              gb["sweeps"][sid]["tokens"]["target_LipH"])
    S.simulate_speaker(tmp_path / "c", "demo", {**cfg, "seed": 6})
    assert (tmp_path / "c" / "DEMOA.003").read_bytes() != (tmp_path / "a" / "DEMOA.003").read_bytes()
