"""The second virtual speaker (pipeline/demo/virtual_speaker_b.py) through ``snakemake all``: what
the workflow recovers of a speaker unlike the demo (EST files with MOCHA coil names, no rest
trials, no video, its own jaw coefficients and lip geometry, more head motion).

Recovery figures: jaw coefficients within 10 %, the database's targets within 0.02 RMSE of the
truth per parameter after the normalisation's affine map, D within 0.1 and I within 0.05 for
the visemes the fit flags identifiable, LLipR > 0.5 on labiodentals and < 0.1 elsewhere.
"""

import json
import math

import numpy as np
import pytest
import yaml

from test_hardening import copy_project, snakemake

pytestmark = pytest.mark.slow

EMA = ("LJawH", "LipH", "TongueTipH", "TongueBackH", "LLipR")


@pytest.fixture(scope="module")
def vsb_run(tmp_path_factory):
    from pipeline.demo.virtual_speaker_b import write_speaker

    proj = copy_project(tmp_path_factory.mktemp("vsb"))
    write_speaker(proj / "vsbraw")
    (proj / "vsb.yaml").write_text(yaml.safe_dump({
        "raw": "vsbraw", "demo": {"enabled": False},
        "fit": {"starts": 4, "random_search_iterations": 100}}))
    snakemake(proj, "--configfile=vsb.yaml", "all", timeout=3600)
    return proj


def test_reference_angle_from_the_session(vsb_run):
    from pipeline.demo.virtual_speaker_b import GEOMETRY

    ref = json.loads((vsb_run / "derived/vsb/reference.json").read_text())
    assert ref["method"] == "session_median" and len(ref["sweeps"]) == 135
    nx, ny = GEOMETRY.nose_mm  # nose -> incisor at the head-fixed pose
    assert ref["angle_deg"] == pytest.approx(math.degrees(math.atan2(-ny, -nx)), abs=0.3)


def test_jaw_coefficients_within_10_percent(vsb_run):
    from pipeline.demo.virtual_speaker_b import CALIBRATION

    cal = json.loads((vsb_run / "derived/vsb/calibration.json").read_text())
    for k, true in CALIBRATION.items():
        assert cal["source"][k] == "estimate"
        assert abs(cal["values"][k] - true) <= 0.10 * true, (k, cal["values"][k], true)


def test_targets_after_the_affine_map(vsb_run):
    from pipeline.reporting.demo_check import demo_check

    d = vsb_run / "derived/vsb"
    chk = demo_check(d / "pattern_db.h5", d / "models/dominance.h5",
                     vsb_run / "vsbraw/ground_truth.h5")
    for p in EMA:
        assert chk["db"][p]["n"] == 270
        assert chk["db"][p]["rmse_affine"] <= 0.02, (p, chk["db"][p])


def test_dominance_of_identifiable_visemes(vsb_run):
    from pipeline.reporting.demo_check import _read_truth
    from pipeline.inventory import VISEME_IDS

    model = json.loads((vsb_run / "derived/vsb/models/dominance.json").read_text())
    truth = _read_truth(vsb_run / "vsbraw/ground_truth.h5")
    for p in EMA:
        q = model["parameters"][p]
        ti, td = (np.asarray(a, float) for a in truth["dominance"][p])
        n_id = 0
        for k, v in enumerate(VISEME_IDS):
            if q["identifiable"][v]:
                assert abs(q["D"][v] - td[k]) <= 0.1, (p, v, q["D"][v], td[k])
                n_id += 1
            if q["I_identifiable"][v]:
                assert abs(q["I"][v] - ti[k]) <= 0.05, (p, v, q["I"][v], ti[k])
        assert n_id >= 10, p


def test_llipr_on_labiodentals_only(vsb_run):
    from pipeline.inventory import CONSONANT_IDS
    from pipeline.patterndb import load_pattern_db

    db = load_pattern_db(vsb_run / "derived/vsb/pattern_db.h5")
    f = CONSONANT_IDS.index("f")
    assert np.nanmin(db.P_CV["LLipR"][f]) > 0.5
    assert np.nanmax(np.delete(db.P_CV["LLipR"], f, axis=0)) < 0.1
    assert np.nanmax(db.P_VC["LLipR"]) < 0.1


def test_no_video_no_lipw_and_the_report(vsb_run):
    html = (vsb_run / "reports/index.html").read_text()
    assert 'id="setup-vsb"' in html and "session_median" in html
    assert "Sweeps' mean head angle against it" in html
    assert "LipW source: none (135 sweeps)" in html
    assert '<td class="warn"' not in html  # no "ok, no LipW" cell: video: none is no fault
    assert not (vsb_run / "logs/fetch_face_model.log").exists()  # no face model fetched
