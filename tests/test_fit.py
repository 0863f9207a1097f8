"""The dominance fit against a database made from a known model, model files, fit steps."""

import json
import subprocess
import sys

import numpy as np
import pytest

from pipeline.fit import (NC, NV, db_from_model, fit_least_squares, fit_random_search,
                          load_model, merge_models, model_from_fits, predict, problem_from_db,
                          residuals_and_jacobian, save_model, seed_start, sse)
from pipeline.inventory import PARAM_RANGE, PARAMETERS, VISEME_IDS
from pipeline.patterndb import save_pattern_db

NOISE = 0.01
SCHWA = VISEME_IDS.index("schwa")


def truth(seed=11):
    """I and D per parameter; in TongueTipH every consonant and schwa share one ideal, so
    schwa's D cannot show in any target there (its ideal equals all its contexts')."""
    rng = np.random.default_rng(seed)
    I = {p: rng.uniform(*PARAM_RANGE[p], NV) for p in PARAMETERS}
    D = {p: rng.uniform(0.2, 1.0, NV) for p in PARAMETERS}
    I["TongueTipH"][:NC] = 0.4
    I["TongueTipH"][SCHWA] = 0.4
    return I, D


@pytest.fixture(scope="module")
def truth_db():
    I, D = truth()
    present = np.ones((9, 15), bool)
    present[4, 7] = False  # one hole, as in a real corpus
    return I, D, db_from_model(I, D, noise=NOISE, seed=3, present=present)


@pytest.fixture(scope="module")
def fits(truth_db):
    _, _, db = truth_db
    return {p: fit_least_squares(problem_from_db(db, p), starts=4, seed=7) for p in PARAMETERS}


def test_jacobian_matches_finite_differences(truth_db):
    I, D, db = truth_db
    prob = problem_from_db(db, "LipH")
    x = np.concatenate([I["LipH"], np.clip(D["LipH"], 0.05, 0.95)])
    _, J = residuals_and_jacobian(prob, x)
    h = 1e-6
    Jn = np.column_stack([(residuals_and_jacobian(prob, x + h * e)[0]
                           - residuals_and_jacobian(prob, x - h * e)[0]) / (2 * h)
                          for e in np.eye(2 * NV)])
    assert np.abs(J - Jn).max() < 1e-7


def test_problem_layout(truth_db):
    _, _, db = truth_db
    prob = problem_from_db(db, "LJawH")
    assert prob.n == 2 * 134
    assert set(prob.pos) == {4, 5}
    assert np.all(prob.chains[:, 0::2] < NC) and np.all(prob.chains[:, 1::2] >= NC)


def test_fit_reaches_noise_floor_and_truth(truth_db, fits):
    I, D, db = truth_db
    non_identifiable = {}
    for p in PARAMETERS:
        prob = problem_from_db(db, p)
        floor = float(sse(prob, I[p], D[p]))
        f = fits[p]
        assert f.sse <= 1.05 * floor, p
        ident = f.identifiable
        assert np.all(np.abs(f.D - D[p])[ident] <= 0.1), p
        assert np.all(np.abs(f.I - I[p])[f.I_identifiable] <= 0.05), p
        non_identifiable[p] = [VISEME_IDS[i] for i in np.nonzero(~ident)[0]]
    # the designed case is found; with one ideal for all consonants the vowels' D are only
    # weakly determined there, elsewhere (nearly) everything is identifiable
    assert "schwa" in non_identifiable["TongueTipH"]
    assert all(len(v) <= 1 for p, v in non_identifiable.items() if p != "TongueTipH"), \
        non_identifiable


def test_seed_start_and_random_search(truth_db, fits):
    _, _, db = truth_db
    prob = problem_from_db(db, "LipW")
    x0 = seed_start(prob, "LipW")
    assert np.all(x0[NV:] == 1.0)
    tv = prob.chains[np.arange(prob.n), prob.pos]
    assert x0[3] == pytest.approx(prob.y[tv == 3].mean())
    start = float(sse(prob, x0[:NV], x0[NV:]))
    rs = fit_random_search(prob, seconds=None, iterations=300, seed=1)
    assert rs.sse < 0.5 * start
    assert rs.sse >= fits["LipW"].sse * 0.999
    assert rs.method == "random_search" and rs.info["iterations"] == 300
    again = fit_random_search(prob, seconds=None, iterations=300, seed=1)
    assert again.sse == rs.sse  # seeded and iteration-bounded: reproducible


def test_unobserved_viseme_gets_class_values(truth_db):
    I, D, _ = truth_db
    present = np.ones((9, 15), bool)
    present[:, 2] = False  # no /i/ at all
    db = db_from_model(I, D, noise=0.0, present=present)
    f = fit_least_squares(problem_from_db(db, "LipW"), starts=2)
    v = NC + 2
    assert not f.observed[v] and not f.identifiable[v]
    others = [NC + k for k in range(15) if k != 2]
    assert f.D[v] == pytest.approx(np.median(f.D[others]))
    assert f.sse < 1e-8


def test_model_file_roundtrip_and_merge(tmp_path, truth_db, fits):
    _, _, db = truth_db
    meta = {"db_sha256": "abc", "code_version": "t"}
    paths = []
    for p in ("LipW", "LipH"):
        path = tmp_path / f"{p}.h5"
        save_model(path, model_from_fits([fits[p]], meta))
        paths.append(path)
    m = load_model(paths[0])
    assert m.params == ("LipW",)
    assert np.allclose(m.I["LipW"], fits["LipW"].I) and np.allclose(m.D["LipW"], fits["LipW"].D)
    assert m.fits["LipW"]["sse"] == pytest.approx(fits["LipW"].sse)
    merged = merge_models(paths)
    assert merged.params == ("LipW", "LipH")
    save_model(tmp_path / "m.h5", merged, json_path=tmp_path / "m.json")
    mj = load_model(tmp_path / "m.json")
    assert np.allclose(mj.D["LipH"], fits["LipH"].D)
    assert np.array_equal(mj.identifiable["LipH"], fits["LipH"].identifiable)
    doc = json.loads((tmp_path / "m.json").read_text())
    assert set(doc["parameters"]["LipW"]["I"]) == set(VISEME_IDS)
    save_model(tmp_path / "other.h5", model_from_fits([fits["LJawH"]], {"db_sha256": "zzz"}))
    from pipeline.errors import InputError
    with pytest.raises(InputError, match="db_sha256"):
        merge_models([paths[0], tmp_path / "other.h5"])


def test_fit_and_evaluate_steps(tmp_path, truth_db):
    _, _, db = truth_db
    dbp = tmp_path / "pattern_db.h5"
    save_pattern_db(dbp, db)
    opts = json.dumps({"starts": 2, "random_search_seconds": 0.3, "seed": 7, "eval_starts": 1})
    py = [sys.executable, "-m", "pipeline"]
    lsq, seeds = [], []
    for p in PARAMETERS:
        a, b = tmp_path / f"fit/{p}.lsq.h5", tmp_path / f"fit/{p}.seed.h5"
        subprocess.run(py + ["fit-dominance", "--db", str(dbp), "--param", p, "--out", str(a),
                             "--seed-out", str(b), "--options", opts], check=True,
                       capture_output=True)
        lsq.append(str(a))
        seeds.append(str(b))
    for inputs, out in ((lsq, "dominance"), (seeds, "dominance_seed")):
        subprocess.run(py + ["merge-dominance", "--inputs", *inputs, "--out",
                             str(tmp_path / f"{out}.h5"), "--json", str(tmp_path / f"{out}.json")],
                       check=True, capture_output=True)
    m = load_model(tmp_path / "dominance.h5")
    assert m.params == PARAMETERS and m.meta["method"] == "least_squares"
    s = load_model(tmp_path / "dominance_seed.json")
    assert s.meta["method"] == "random_search"
    r = subprocess.run(py + ["evaluate", "--db", str(dbp),
                             "--model", str(tmp_path / "dominance.h5"),
                             "--seed-model", str(tmp_path / "dominance_seed.h5"),
                             "--out", str(tmp_path / "ev.csv"), "--json", str(tmp_path / "ev.json"),
                             "--plot", str(tmp_path / "ev.png"), "--threads", "2",
                             "--options", opts], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rows = json.loads((tmp_path / "ev.json").read_text())["rows"]
    get = {(x["param"], x["scheme"], x["model"]): x for x in rows}
    for p in PARAMETERS:
        # on data from a dominance model the refitted dominance model beats the others
        assert get[(p, "kfold", "dominance")]["rmse"] < 2.5 * NOISE
        assert get[(p, "kfold", "dominance")]["rmse"] < get[(p, "kfold", "pattern")]["rmse"]
        assert get[(p, "kfold", "pattern")]["rmse"] < get[(p, "kfold", "baseline")]["rmse"]
        assert get[(p, "lovo", "baseline")]["n"] == 268
    assert (tmp_path / "ev.png").stat().st_size > 1000
    assert (tmp_path / "ev.csv").read_text().startswith("param,scheme,model,rmse")

    # the workflow's way: the held-out refits in their own step (beside the fits), then the
    # evaluation adds the seed and fitted rows: the same table
    r = subprocess.run(py + ["cross-validate", "--db", str(dbp), "--out", str(tmp_path / "cv.json"),
                             "--threads", "2", "--options", opts], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    args = ["evaluate", "--db", str(dbp), "--model", str(tmp_path / "dominance.h5"),
            "--seed-model", str(tmp_path / "dominance_seed.h5"), "--out", str(tmp_path / "ev2.csv"),
            "--json", str(tmp_path / "ev2.json"), "--plot", str(tmp_path / "ev2.png"),
            "--options", opts]
    r = subprocess.run(py + args + ["--cv", str(tmp_path / "cv.json")], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "ev2.json").read_text())["rows"] == rows
    assert (tmp_path / "ev2.csv").read_text() == (tmp_path / "ev.csv").read_text()
    # a cross-validation of another database or other folds is refused, not mixed in
    other = dict(json.loads(opts), eval_folds=4)
    r = subprocess.run(py + args[:-1] + [json.dumps(other), "--cv", str(tmp_path / "cv.json")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "config asks for" in r.stderr


def test_fit_step_bad_param(tmp_path, truth_db):
    _, _, db = truth_db
    save_pattern_db(tmp_path / "db.h5", db)
    r = subprocess.run([sys.executable, "-m", "pipeline", "fit-dominance", "--db",
                        str(tmp_path / "db.h5"), "--param", "Nose", "--out", str(tmp_path / "a.h5"),
                        "--seed-out", str(tmp_path / "b.h5")], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_predict_batched(truth_db):
    I, D, db = truth_db
    prob = problem_from_db(db, "LLipR")
    one = predict(prob, I["LLipR"], D["LLipR"])
    two = predict(prob, np.vstack([I["LLipR"]] * 2), np.vstack([D["LLipR"]] * 2))
    assert np.allclose(two[1], one)


def test_virtual_speaker_truth():
    """The virtual speaker's own model (pipeline.demo.simulate), noise SD 0.01: the fit reaches the
    noise floor and the truth wherever the data determine it; in LLipR (every D = 1, ideals 0
    except f) the consonants' D cannot show (their ideal equals every context's)."""
    from pipeline.demo.simulate import ground_truth_model

    gt = ground_truth_model()
    I = {p: gt[p]["I"] for p in PARAMETERS}
    D = {p: gt[p]["D"] for p in PARAMETERS}
    db = db_from_model(I, D, noise=NOISE, seed=5)
    for p in PARAMETERS:
        prob = problem_from_db(db, p)
        f = fit_least_squares(prob, starts=3, seed=7)
        assert f.sse <= 1.05 * float(sse(prob, I[p], D[p])), p
        assert np.all(np.abs(f.D - D[p])[f.identifiable] <= 0.1), p
        assert np.all(np.abs(f.I - I[p])[f.I_identifiable] <= 0.05), p
        if p == "LLipR":
            flagged = {VISEME_IDS[i] for i in np.nonzero(~f.identifiable)[0]}
            assert {"p", "t", "k", "s", "sh", "ch", "x", "l"} <= flagged
        else:
            assert f.identifiable.sum() >= 18, p


def test_evaluation_folds():
    from pipeline.evaluate import kfold_masks, lovo_masks, without

    present = np.ones((9, 15), bool)
    present[0, 0] = False
    folds = kfold_masks(present, 5, seed=1)
    assert len(folds) == 5
    total = np.sum(folds, axis=0)
    assert np.array_equal(total, present.astype(int))  # every pattern held out exactly once
    assert [f.sum() for f in folds] == [27, 27, 27, 27, 26]
    assert np.array_equal(kfold_masks(present, 5, seed=1)[2], folds[2])
    lovo = lovo_masks(present)
    assert len(lovo) == 15 and lovo[0].sum() == 8 and np.all(lovo[3][:, 3])
    I, D = truth()
    db = db_from_model(I, D)
    tr = without(db, lovo[3])
    assert not tr.present[:, 3].any() and np.isnan(tr.P_CV["LipW"][:, 3]).all()
    assert db.present.all()  # the original is untouched


@pytest.mark.parametrize("abort", [None, 1, 3])
def test_alternating_fast_path_equals_general_equation_2(abort):
    """Pattern chains alternate two visemes; predict's fast path gives equation 2's targets of
    the general path (batched too) to rounding."""
    from pipeline import fit as F
    from pipeline.inventory import CONSONANT_IDS, VOWEL_IDS

    rng = np.random.default_rng(3)
    nc, nv = len(CONSONANT_IDS), len(VOWEL_IDS)
    c, v = np.repeat(np.arange(nc), nv), np.tile(np.arange(nv), nc)
    chains = np.empty((2 * c.size, 8), int)
    chains[:, 0::2] = np.concatenate([c, c])[:, None]
    chains[:, 1::2] = nc + np.concatenate([v, v])[:, None]
    pos = np.concatenate([np.full(c.size, 4), np.full(c.size, 5)])
    prob = F.Problem("LipH", chains, pos, rng.random(pos.size), abort)
    assert prob.alternating
    I, D = rng.random((5, 24)), rng.uniform(1e-3, 1.0, (5, 24))
    fast = F.predict(prob, I, D)
    prob.alternating = False
    np.testing.assert_allclose(fast, F.predict(prob, I, D), rtol=0, atol=1e-12)
    # a chain that does not alternate takes the general path
    other = chains.copy()
    other[0, 2] = 1
    assert not F.Problem("LipH", other, pos, prob.y, abort).alternating
