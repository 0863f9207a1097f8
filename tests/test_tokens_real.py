"""Labelled real utterances through ``snakemake all --config raw=...``: MOCHA fsew0_001 (.lab,
MOCHA labels), Haskins F01 (ARPAbet phones in the mview file) and EMU 0020 (no phone labels
in the shared copy) each give a token table; with one utterance each, the chain fit is
reported as underdetermined and the evaluation as not possible, and the run completes."""

import csv
import json
import shutil

import pytest
import yaml

pytestmark = [pytest.mark.real, pytest.mark.slow]


def _raw(real_dir, dst):
    ema = real_dir / "ema"
    need = [ema / "mocha_fsew0" / "fsew0_001.ema", ema / "haskins_mview" / "F01_B01_S01_R01_N.mat",
            ema / "emu_ssff" / "dfgspp_mo1_prosody_0020.jaw"]
    for f in need:
        if not f.is_file():
            pytest.skip(f"{f} not present")
    # sessions name files inside their own folder: the recordings are copied to the test's
    # temporary folder (never into the project)
    m = dst / "fsew0"
    m.mkdir(parents=True)
    for ext in ("ema", "lab"):
        shutil.copy(ema / "mocha_fsew0" / f"fsew0_001.{ext}", m)
    (m / "session.yaml").write_text(yaml.safe_dump({
        "speaker": "fsew0", "format": "est", "channels": {}, "phones": "en_mocha",
        "sweeps": [{"id": "fsew0_001", "kind": "other", "file": "fsew0_001.ema",
                    "labels": "fsew0_001.lab"}]}))
    h = dst / "F01"
    h.mkdir()
    shutil.copy(ema / "haskins_mview" / "F01_B01_S01_R01_N.mat", h)
    (h / "session.yaml").write_text(yaml.safe_dump({
        "speaker": "F01", "format": "mview", "channels": {}, "phones": "en_arpabet",
        "sweeps": [{"id": "F01_B01_S01_R01_N", "kind": "other",
                    "file": "F01_B01_S01_R01_N.mat"}]}))
    e = dst / "mo1"
    e.mkdir()
    for f in (ema / "emu_ssff").glob("dfgspp_mo1_prosody_0020.*"):
        if f.suffix != ".wav":
            shutil.copy(f, e)
    (e / "session.yaml").write_text(yaml.safe_dump({
        "speaker": "mo1", "format": "ssff", "channels": {}, "phones": "de_sampa",
        "sweeps": [{"id": "0020", "kind": "other", "file": "dfgspp_mo1_prosody_0020"}]}))
    return dst


@pytest.fixture(scope="module")
def run(tmp_path_factory, request):
    from conftest import REAL
    from test_hardening import copy_project, snakemake

    if not REAL.is_dir():
        pytest.skip(f"real recordings not found at {REAL}")
    base = tmp_path_factory.mktemp("tokens_real")
    raw = _raw(REAL, base / "raw")
    proj = copy_project(base / "proj")
    cfg = proj / "real.yaml"
    cfg.write_text(yaml.safe_dump({"raw": str(raw), "demo": {"enabled": False},
                                   "lipwidth": {"enabled": False},
                                   "fit": {"random_search_seconds": 1,
                                           "random_search_iterations": 50, "starts": 1}}))
    snakemake(proj, f"--configfile={cfg}", "all", timeout=1200)
    return proj


def _tokens(proj, spk):
    with open(proj / "derived" / spk / "tokens.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_mocha_tokens(run):
    rows = _tokens(run, "fsew0")
    assert [r["phone"] for r in rows][:4] == ["dh", "i", "s", "w"]
    assert len(rows) == 14  # every labelled phone but sil, breath
    assert {r["viseme"] for r in rows} >= {"th", "ih", "w", "schwa", "i", "r", "ah"}
    first = rows[0]
    assert first["right_vowel"] == "ih" and first["left_vowel"] == ""
    assert float(first["LJawH"]) == float(first["LJawH"])  # a number, not NaN
    assert "pause th ih s w" in first["chain"]


def _haskins_rows(run, tmp_path):
    """The Haskins tokens from the workflow; when its head correction rejects the sweep (the
    file has no nose or incisor coil: the corpus is distributed head-corrected), from the
    same steps run on the ingested sweep, and the workflow must have recorded the reason."""
    from pipeline.cli import main

    rows = _tokens(run, "F01")
    if rows:
        return rows
    db = json.loads((run / "derived" / "F01" / "token_db.json").read_text())
    assert db["sweeps"][0]["status"] == "rejected"
    assert "upper_incisor" in db["sweeps"][0]["reason"]
    d = run / "derived" / "F01"
    sess = str(run.parent / "raw" / "F01" / "session.yaml")
    ing = str(d / "ingest" / "F01_B01_S01_R01_N.h5")
    out = tmp_path / "F01"
    sw = "F01_B01_S01_R01_N"
    assert main(["segment", "--session", sess, "--sweep", sw, "--sweep-file", ing,
                 "--ingested", ing, "--out", str(out / "seg.h5"), "--then", "parameters",
                 "--session", sess, "--sweep", sw, "--sweep-file", ing, "--lipwidth",
                 str(d / "lipwidth" / f"{sw}.h5"), "--out", str(out / "par.h5"),
                 "--then", "targets", "--parameters", str(out / "par.h5"), "--segments",
                 str(out / "seg.h5"), "--out", str(out / "tgt.h5")]) == 0
    assert main(["tokens", "--speaker", "F01", "--session", sess, "--targets",
                 str(out / "tgt.h5"), "--normalisation", str(d / "normalisation.json"),
                 "--csv", str(out / "tokens.csv"), "--out", str(out / "token_db.json")]) == 0
    with open(out / "tokens.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_haskins_tokens(run, tmp_path):
    rows = _haskins_rows(run, tmp_path)
    phones = [r["phone"] for r in rows]
    assert phones[:4] == ["DH", "AH0", "B", "ER1"]
    vis = [r["viseme"] for r in rows]
    assert vis[:4] == ["th", "schwa", "p", "er"]
    # CH is an affricate: two tokens (t, sh), each half the phone
    i = phones.index("CH")
    assert vis[i:i + 2] == ["t", "sh"] and phones[i + 1] == "CH"
    assert len(rows) == 28  # 27 phones between the two pauses, CH split in two


def test_emu_without_labels_gives_an_empty_table_with_the_reason(run, tmp_path):
    from pipeline.cli import main
    from pipeline.sweep import read_status

    assert _tokens(run, "mo1") == []
    db = json.loads((run / "derived" / "mo1" / "token_db.json").read_text())
    assert db["n_tokens"] == 0 and db["sweeps"][0]["status"] == "rejected"
    assert db["sweeps"][0]["reason"]
    # the shared copy has no phone labels (no _annot.json): segmenting says so
    ing = str(run / "derived" / "mo1" / "ingest" / "0020.h5")
    sess = str(run.parent / "raw" / "mo1" / "session.yaml")
    out = tmp_path / "seg.h5"
    assert main(["segment", "--session", sess, "--sweep", "0020", "--sweep-file", ing,
                 "--ingested", ing, "--out", str(out)]) == 0
    assert "no labels" in read_status(out)["reason"]


@pytest.mark.parametrize("spk", ["fsew0"])
def test_one_utterance_is_underdetermined(run, spk):
    fit = json.loads((run / "derived" / spk / "models" / "token_dominance.json").read_text())
    assert fit["determined"] is False and "1 utterance" in fit["reason"]
    ev = json.loads((run / "derived" / spk / "utterance_eval.json").read_text())
    assert "at least 2" in ev["reason"]
    html = (run / "reports" / "index.html").read_text()
    assert "Underdetermined" in html and "Labelled utterances" in html
