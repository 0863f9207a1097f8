"""Every real recording in ../shared/data/real/ema/ through ``snakemake all``, one speaker each.

The run (the ``real_run`` fixture, tests/helpers/real_run.py: a session per recording as a lab
would write it, in a temporary raw folder beside copies of the files) is shared with
tests/test_tokens_real.py. Checked here: head correction (the 3D references' residual), the
parameters, LipW from Haskins' lip-corner coil and the report's set-up section per speaker.
The labels of these files are English or MOCHA phones, not CVCVCVCV patterns: their tokens
are tests/test_tokens_real.py's. Skipped when the folder is absent.
"""

import json

import pytest

from helpers.real_run import SESSIONS

pytestmark = [pytest.mark.real, pytest.mark.slow]


def _status(path):
    """The root status of a per-sweep file, with the QC of a head-corrected sweep."""
    from pipeline.sweep import read_status, read_sweep

    st = read_status(path)
    if st["status"] == "ok" and "headcorrect" in str(path):
        st = read_sweep(path)[1]
    return st


@pytest.mark.parametrize("speaker", ["haskins_f01", "emu_0020", "ag501_0023", "mocha_fsew0"])
def test_head_correction_and_parameters(real_run, speaker):
    d = real_run / "derived" / speaker
    sweep = SESSIONS[speaker][1]["sweeps"][0]["id"]
    hc = _status(d / "headcorrect" / f"{sweep}.h5")
    assert hc["status"] == "ok", hc["reason"]
    assert hc["qc"]["anatomy"]["ok"] and hc["qc"]["anatomy"]["checked"]
    par = _status(d / "parameters" / f"{sweep}.h5")
    assert par["status"] == "ok", par["reason"]
    from pipeline.sweep import read_stage_h5
    import numpy as np

    data, _ = read_stage_h5(d / "parameters" / f"{sweep}.h5")
    assert np.isfinite(data["LJawH"]).mean() > 0.9
    assert np.isfinite(data["TongueTipH"]).mean() > 0.9
    cal = json.loads((d / "calibration.json").read_text())
    assert set(cal["values"]) == {"lip_jaw", "llipr_shift_cm", "llipr_threshold_cm2",
                                  "tip_jaw", "dorsum_jaw"}


def test_ag501_rigid_3d(real_run):
    d = real_run / "derived" / "ag501_0023"
    ref = json.loads((d / "reference.json").read_text())
    assert ref["method"] == "rigid_3d" and ref["reference_roles"] == ["ear_right", "ear_left",
                                                                      "nose"]
    qc = _status(d / "headcorrect" / "0023.h5")["qc"]
    for role, r in qc["residual_per_reference_mm"].items():
        assert r["p99_mm"] <= 0.5, (role, r)


def test_haskins_lip_width_from_coil(real_run):
    from pipeline.sweep import read_stage_h5
    import numpy as np

    data, _ = read_stage_h5(real_run / "derived" / "haskins_f01" / "parameters" /
                            "F01_B01_S01_R01_N.h5")
    assert data["attrs"]["lipw_source"] == "coils"
    w = data["LipW"][np.isfinite(data["LipW"])]
    assert w.size > 200 and 20 < np.median(w) < 80  # mm: a mouth's width


def test_ndi_example_without_roles(real_run):
    d = real_run / "derived" / "ndi_example3"
    assert _status(d / "headcorrect" / "Example3.h5")["status"] == "ok"
    par = _status(d / "parameters" / "Example3.h5")
    # the example names no sensor placement: the parameters say which roles they need
    assert par["status"] == "rejected" and "expected coils" in par["reason"]


def test_report_states_each_speaker(real_run):
    html = (real_run / "reports" / "index.html").read_text()
    for spk in SESSIONS:
        assert f'id="setup-{spk}"' in html
    assert "rigid_3d" in html and "LipW source: coils" in html
    line = html[html.index("3D reference residual (p99, worst sweep):"):][:200]
    assert "ear_right" in line and "ear_left" in line and "nose" in line
    assert html.count("Calibration of equations 3b") >= 4
