"""Every real recording in ../shared/data/real/ema/ through ``snakemake all``, one speaker each.

The test writes a session per recording (as a lab would: format, channel roles, reference
method, ``video: none``) into a temporary raw folder beside copies of the files, runs the
workflow on it and checks head correction (the 3D references' residual), the parameters,
LipW from Haskins' lip-corner coil and the report's set-up section per speaker. The labels
of these files are English or MOCHA phones, not CVCVCVCV patterns: the chain is checked up to
the per-sweep parameters. Skipped when the folder is absent.
"""

import json
import shutil

import pytest
import yaml

from test_hardening import copy_project, snakemake

pytestmark = [pytest.mark.real, pytest.mark.slow]

AG501_ROLES = {1: "ear_right", 2: "ear_left", 3: "nose", 4: "jaw", 5: "tongue_dorsum",
               6: "tongue_blade", 7: "tongue_tip", 8: "upper_lip", 9: "lower_lip"}

#: speaker -> (folder under ema/, session document without 'speaker')
SESSIONS = {
    "haskins_f01": ("haskins_mview", {
        "format": "mview", "channels": {}, "video": "none",
        "reference": {"method": "none", "frame": "Haskins IEEE corpus: already head-corrected "
                      "(occlusal plane, x anterior, z superior)"},
        "sweeps": [{"id": "F01_B01_S01_R01_N", "kind": "other",
                    "file": "F01_B01_S01_R01_N.mat"}]}),
    "emu_0020": ("emu_ssff", {
        "format": "ssff", "channels": {}, "video": "none",
        "reference": {"method": "none", "frame": "EMU demo database: already head-corrected"},
        "sweeps": [{"id": "prosody_0020", "kind": "other",
                    "file": "dfgspp_mo1_prosody_0020"}]}),
    "ag501_0023": ("ag501_ema2wav", {
        "format": "pos", "channels": AG501_ROLES, "video": "none",
        "reference": {"method": "rigid_3d", "sensors": ["ear_right", "ear_left", "nose"]},
        "sweeps": [{"id": "0023", "kind": "other", "file": "0023.pos"}]}),
    "mocha_fsew0": ("mocha_fsew0", {
        "format": "est", "channels": {}, "video": "none",
        "sweeps": [{"id": "fsew0_001", "kind": "other", "file": "fsew0_001.ema",
                    "labels": "fsew0_001.lab"}]}),
    "ndi_example3": ("ndi_wave", {
        "format": "ndi_tsv", "channels": {}, "video": "none",
        "reference": {"method": "none", "frame": "unknown: the example documents no sensor "
                      "placement"},
        "sweeps": [{"id": "Example3", "kind": "other", "file": "Example3.tsv"}]}),
}


def write_sessions(real_dir, raw):
    """Copies of the real files (the session may not point outside its folder) and one
    session.yaml per speaker."""
    for spk, (sub, doc) in SESSIONS.items():
        src = real_dir / "ema" / sub
        if not src.is_dir():
            pytest.skip(f"{src} not present")
        dst = raw / spk
        shutil.copytree(src, dst)
        (dst / "session.yaml").write_text(yaml.safe_dump({"speaker": spk, **doc},
                                                         sort_keys=False))
    return raw


@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    from conftest import REAL

    if not REAL.is_dir():
        pytest.skip(f"real recordings not found at {REAL}")
    proj = copy_project(tmp_path_factory.mktemp("proj"))
    raw = write_sessions(REAL, proj / "realraw")
    (proj / "real.yaml").write_text(yaml.safe_dump({
        "raw": "realraw", "demo": {"enabled": False},
        "fit": {"starts": 2, "random_search_iterations": 50}}))
    snakemake(proj, "--configfile=real.yaml", "all", timeout=1200)
    return proj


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
    assert "3D reference residual (p99, worst sweep): ear_left" in html
    assert html.count("Calibration of equations 3b") >= 4
