"""Labelled real utterances through ``snakemake all --config raw=...`` (the shared
``real_run`` of tests/helpers/real_run.py): MOCHA fsew0_001 (.lab, MOCHA labels) and Haskins
F01 (ARPAbet phones in the mview file, head correction ``method: none``) each give a token
table from the workflow itself; EMU 0020 (``method: none``) has no phone labels in the shared
copy, so its sweep goes through head correction and parameters and the report says it has no
labels. With one utterance each, the chain fit is reported as underdetermined and the
evaluation as not possible, and the run completes. An edited phone-set file re-segments."""

import csv
import json
import os

import pytest

pytestmark = [pytest.mark.real, pytest.mark.slow]


def _tokens(proj, spk):
    with open(proj / "derived" / spk / "tokens.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _ok(path):
    from pipeline.sweep import read_status

    st = read_status(path)
    assert st["status"] == "ok", (path, st.get("reason"))


def test_mocha_tokens(real_run):
    rows = _tokens(real_run, "mocha_fsew0")
    assert [r["phone"] for r in rows][:4] == ["dh", "i", "s", "w"]
    assert len(rows) == 14  # every labelled phone but sil, breath
    assert {r["viseme"] for r in rows} >= {"th", "ih", "w", "schwa", "i", "r", "ah"}
    first = rows[0]
    assert first["right_vowel"] == "ih" and first["left_vowel"] == ""
    assert float(first["LJawH"]) == float(first["LJawH"])  # a number, not NaN
    assert "pause th ih s w" in first["chain"]


def test_haskins_tokens_from_the_workflow(real_run):
    d = real_run / "derived" / "haskins_f01"
    sw = "F01_B01_S01_R01_N"
    for stage in ("headcorrect", "segments", "parameters", "targets"):
        _ok(d / stage / f"{sw}.h5")
    rows = _tokens(real_run, "haskins_f01")
    phones = [r["phone"] for r in rows]
    assert phones[:4] == ["DH", "AH0", "B", "ER1"]
    vis = [r["viseme"] for r in rows]
    assert vis[:4] == ["th", "schwa", "p", "er"]
    # CH is an affricate: two tokens (t, sh), each half the phone
    i = phones.index("CH")
    assert vis[i:i + 2] == ["t", "sh"] and phones[i + 1] == "CH"
    assert len(rows) == 28  # 27 phones between the two pauses, CH split in two
    assert all(r["utterance"] == sw for r in rows)
    # the lip-corner coil gives LipW: its targets are measured, not missing
    assert sum(r["LipW"] not in ("", "nan") for r in rows) >= 20
    db = json.loads((d / "token_db.json").read_text())
    assert db["n_tokens"] == 28 and db["sweeps"][0]["status"] == "ok"
    assert db["phones"] == "en_arpabet"


def test_emu_without_labels(real_run):
    """The shared EMU copy has the coil tracks and DBconfig but no bundle annotation (no
    _annot.json): no phone labels, so no tokens; everything that needs no labels is made."""
    d = real_run / "derived" / "emu_0020"
    _ok(d / "headcorrect" / "prosody_0020.h5")
    _ok(d / "parameters" / "prosody_0020.h5")
    assert _tokens(real_run, "emu_0020") == []
    db = json.loads((d / "token_db.json").read_text())
    assert db["n_tokens"] == 0 and db["sweeps"][0]["status"] == "rejected"
    assert "no labels" in db["sweeps"][0]["reason"]
    html = (real_run / "reports" / "index.html").read_text()
    sec = html[html.index('id="spk-emu_0020"'):html.index('id="spk-haskins_f01"')]
    assert "No tokens. 1 of 1 labelled-utterance sweeps have no phone labels" in sec


@pytest.mark.parametrize("spk", ["mocha_fsew0", "haskins_f01"])
def test_one_utterance_is_underdetermined(real_run, spk):
    fit = json.loads((real_run / "derived" / spk / "models" / "token_dominance.json")
                     .read_text())
    assert fit["determined"] is False and "1 utterance" in fit["reason"]
    ev = json.loads((real_run / "derived" / spk / "utterance_eval.json").read_text())
    assert "at least 2" in ev["reason"]
    html = (real_run / "reports" / "index.html").read_text()
    assert "Underdetermined" in html and "Labelled utterances" in html


def test_an_edited_phone_set_resegments(real_run):
    """The session's phone-set file is an input of the segmenting job: editing it re-runs
    that speaker's sweeps (and what follows), no other speaker's."""
    from test_hardening import snakemake

    f = real_run / "realraw" / "emu_0020" / "phones.yaml"
    text, st = f.read_text(), f.stat()
    try:
        # an edit, not a touch: Snakemake keeps the checksum of small inputs and re-runs a job
        # only when a newer input's content changed
        f.write_text(text + "\n# an edit\n")
        out = snakemake(real_run, "-n", "--configfile=real.yaml", "all").stdout
    finally:
        f.write_text(text)
        os.utime(f, (st.st_atime, st.st_mtime))
    assert "speaker=emu_0020, sweep=prosody_0020" in out
    assert "speaker=mocha_fsew0" not in out and "speaker=haskins_f01" not in out
