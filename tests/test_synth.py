"""Synthesis from phone chains: library functions and the ``synthesize`` step."""

import json
import subprocess
import sys

import numpy as np
import pytest

from pipeline.fit import DominanceModel, db_from_model
from pipeline.inventory import NEUTRAL, PARAM_RANGE, PARAMETERS, VISEME_IDS
from pipeline.patterndb import save_pattern_db
from pipeline.patternmodel import PatternModel
from pipeline.phonechain import viseme_chain
from pipeline.synthesize import dominance_chain_targets, synthesize

PHO = """; MBROLA test input
_ 100
m 80 0 120 100 125
a: 120 50 130
t 70
h 40
m 60
aI 150
ts 90 ; affricate
_ 100
"""


def model(seed=0):
    rng = np.random.default_rng(seed)
    I = {p: rng.uniform(*PARAM_RANGE[p], len(VISEME_IDS)) for p in PARAMETERS}
    D = {p: rng.uniform(0.2, 1.0, len(VISEME_IDS)) for p in PARAMETERS}
    return DominanceModel(I, D)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("synth")
    m = model()
    db = db_from_model(m.I, m.D, noise=0.005, seed=1)
    save_pattern_db(d / "pattern_db.h5", db)
    from pipeline.fit import fit_least_squares, model_from_fits, problem_from_db, save_model
    fits = [fit_least_squares(problem_from_db(db, p), starts=1) for p in PARAMETERS]
    save_model(d / "dominance.h5", model_from_fits(fits, {"db_sha256": "x"}))
    (d / "in.pho").write_text(PHO)
    (d / "norm.json").write_text("{}")
    return d


def run(files, *args, stdin=None):
    return subprocess.run([sys.executable, "-m", "pipeline", "synthesize", "--db",
                           str(files / "pattern_db.h5"), *args], input=stdin,
                          capture_output=True, text=True)


def test_dominance_synthesis_holds_targets():
    m = model(1)
    ch = viseme_chain([("_", 0.1), ("m", 0.1), ("a", 0.2), ("_", 0.1)])
    syn = synthesize(ch, "dominance", dominance=m, rate_hz=1000)
    T = dominance_chain_targets(ch.visemes, m.I, m.D)
    for p in PARAMETERS:
        y = syn.tracks[p]
        # the vowel's hold: 60 % of [0.2, 0.4) centred = [0.24, 0.36]
        mid = (syn.t_s >= 0.241) & (syn.t_s <= 0.359)
        assert np.allclose(y[mid], np.clip(T[p][2], *PARAM_RANGE[p]))
        assert y[0] == NEUTRAL[p] and T[p][0] == NEUTRAL[p]
    assert syn.t_s.size == 500


def test_repeated_viseme_gives_ideal_and_pattern():
    m = model(2)
    v = VISEME_IDS.index("u")
    T = dominance_chain_targets(["u"] * 7, m.I, m.D)
    for p in PARAMETERS:
        assert np.allclose(T[p], m.I[p][v])
    db = db_from_model(m.I, m.D)
    pm = PatternModel(db)
    T, fb = pm.targets(["f", "oe"] * 5)
    assert np.allclose(T["LLipR"][0::2], db.P_CV["LLipR"][3, 6]) and fb == []


def test_per_parameter_hold_fraction_and_25fps():
    m = model(3)
    ch = viseme_chain([("p", 0.2), ("a", 0.2)])
    hold = {p: 0.6 for p in PARAMETERS}
    hold["LipH"] = 1.0
    syn = synthesize(ch, "dominance", dominance=m, rate_hz=25, hold_fraction=hold)
    assert syn.t_s.size == 10 and np.allclose(np.diff(syn.t_s), 0.04)
    T = syn.targets["LipH"]
    assert np.allclose(syn.tracks["LipH"][:5], T[0])  # held over the whole phone


def test_cli_pattern_csv_and_json(files):
    out, js = files / "tr.csv", files / "tr.json"
    r = run(files, "--model", "pattern", "--input", str(files / "in.pho"), "--rate", "100",
            "--normalisation", str(files / "norm.json"), "--out", str(out), "--json", str(js))
    assert r.returncode == 0, r.stderr
    lines = out.read_text().splitlines()
    assert lines[0] == "t_s,LipW,LJawH,LipH,TongueTipH,TongueBackH,LLipR"
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (81, 7)  # 0.81 s at 100 Hz
    doc = json.loads(js.read_text())
    assert [v["viseme"] for v in doc["visemes"]] == ["pause", "p", "a", "t", "p", "a", "ih",
                                                     "t", "s", "pause"]
    assert doc["units"] == "normalised" and doc["normalisation"]["sha256"]
    for p in PARAMETERS:
        lo, hi = PARAM_RANGE[p]
        assert data[:, 1 + PARAMETERS.index(p)].min() >= lo
        assert data[:, 1 + PARAMETERS.index(p)].max() <= hi


def test_cli_dominance_tsv_stdin(files):
    out = files / "tr.tsv"
    r = run(files, "--model", "dominance", "--dominance", str(files / "dominance.h5"),
            "--input", "-", "--rate", "25", "--out", str(out),
            stdin="_ 100\nS 120\nu: 200\n? 30\nl 80\n")
    assert r.returncode == 0, r.stderr
    lines = out.read_text().splitlines()
    assert lines[0].split("\t")[0] == "t_s" and len(lines) == 1 + 13


@pytest.mark.parametrize("text,match", [
    ("a 100\nXYZ 50\n", "line 2"),
    ("a 0\n", "positive duration"),
    ("a -20\n", "positive duration"),
    ("; nothing\n", "at least one"),
    ("a\n", "line 1"),
])
def test_cli_errors_exit_2_one_line(files, text, match):
    r = run(files, "--model", "pattern", "--input", "-", "--out", str(files / "bad.csv"),
            stdin=text)
    assert r.returncode == 2
    assert match in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_cli_dominance_needs_model(files):
    r = run(files, "--model", "dominance", "--input", str(files / "in.pho"),
            "--out", str(files / "x.csv"))
    assert r.returncode == 2 and "--dominance" in r.stderr


def test_cli_reads_mbrola_notations_with_both_models(files, tmp_path):
    """(position,Hz) pitch points, CRLF line ends, a flush line and a breath symbol: what
    voices' own test files hold (these are written here, in those notations)."""
    pho = tmp_path / "voice.pho"
    pho.write_bytes(b"; test phrase\r\n_ 100\r\nm 80 (0,110) (50,115)\r\na 160 (20,120)\r\n"
                    b"#\r\nbr 120\r\nS 90 (50,118)\r\nu: 150\r\n_ 100\r\n")
    for m in ("pattern", "dominance"):
        out = tmp_path / f"{m}.csv"
        r = run(files, "--model", m, "--dominance", str(files / "dominance.h5"), "--input",
                str(pho), "--out", str(out))
        assert r.returncode == 0, r.stderr
        assert len(out.read_text().splitlines()) == 1 + 80  # 0.8 s at 100 Hz and the header


def test_cli_refuses_a_phone_of_1e9_ms(files, tmp_path):
    pho = tmp_path / "long.pho"
    pho.write_text("_ 50\na 1e9\n_ 50\n")
    t0 = __import__("time").perf_counter()
    r = run(files, "--model", "pattern", "--input", str(pho), "--out", str(tmp_path / "o.csv"))
    assert r.returncode == 2 and "long.pho: line 2: expected a positive duration of at most" \
        in r.stderr
    assert __import__("time").perf_counter() - t0 < 30
