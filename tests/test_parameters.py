"""Equations 3a-e on hand-computed values, the LLipR threshold, estimates, LipW resampling."""

import numpy as np
import pytest

from pipeline import parameters as pm
from pipeline.sweep import ROLES, Sweep


def test_each_equation_by_hand():
    # jaw -10, lower lip -15, upper lip 10, tip 5, dorsum 8 (mm)
    assert pm.ljawh_mm(-10.0) == pytest.approx(-10.0)
    assert pm.liph_mm(-15.0, 10.0, -10.0) == pytest.approx(-15 - 10 + 10.6)  # -14.4
    assert pm.llipr_cm2(-15.0, 10.0) == pytest.approx((-1.5 + 2.0) * 1.0 - 1.4)  # -0.9
    assert pm.tonguetiph_mm(5.0, -10.0) == pytest.approx(5 + 9.25)
    assert pm.tonguebackh_mm(8.0, -10.0) == pytest.approx(8 + 5.81)
    # the speaker's own constants replace the seed's
    assert pm.liph_mm(-15.0, 10.0, -10.0, lip_jaw=1.0) == pytest.approx(-15.0)
    assert pm.tonguetiph_mm(5.0, -10.0, tip_jaw=0.5) == pytest.approx(10.0)
    assert pm.llipr_cm2(-15.0, 10.0, shift_cm=3.0, threshold_cm2=1.0) == pytest.approx(0.5)


def test_llipr_threshold_separates_labiodentals():
    # labiodental: lower lip raised to the upper teeth (-3 mm), upper lip lifted (12 mm)
    lab = pm.llipr_cm2(-3.0, 12.0)
    assert lab == pytest.approx(1.7 * 1.2 - 1.4)  # 0.64 cm^2 above the threshold
    # a bilabial: lips together lower (-1 mm / 1 mm) -> product small -> below the threshold
    bil = pm.llipr_cm2(-1.0, 1.0)
    assert bil == pytest.approx(1.9 * 0.1 - 1.4)
    # an open vowel: lower lip far down
    vow = pm.llipr_cm2(-18.0, 9.0)
    assert lab > 0 > bil and vow < 0
    # exactly at the threshold: 0; the truncation maps everything below to 0
    assert pm.llipr_cm2(-6.0, 10.0) == pytest.approx(0.0)
    tr = pm.llipr_truncate([lab, bil, vow, np.nan])
    assert tr[0] == pytest.approx(lab) and tr[1] == 0 and tr[2] == 0 and np.isnan(tr[3])


def test_motion_parameters_masks_invalid_samples():
    n = 5
    y = {"jaw": np.full(n, -10.0), "upper_lip": np.full(n, 10.0), "lower_lip": np.full(n, -15.0),
         "tongue_tip": np.full(n, 5.0), "tongue_dorsum": np.full(n, 8.0)}
    valid = {r: np.ones(n, bool) for r in y}
    valid["tongue_tip"][2] = False
    y["jaw"][4] = np.nan
    tr, ok = pm.motion_parameters(y, valid, {"lip_jaw": 1.0})
    assert tr["LipH"][0] == pytest.approx(-15.0)
    assert np.isnan(tr["TongueTipH"][2]) and not ok["TongueTipH"][2]
    assert ok["TongueBackH"][2] and tr["TongueBackH"][2] == pytest.approx(13.81)
    for p in ("LJawH", "LipH", "TongueTipH", "TongueBackH"):
        assert not ok[p][4]
    assert ok["LLipR"][4]  # does not use the jaw
    # a missing coil -> that parameter all NaN
    y2 = {k: v for k, v in y.items() if k != "tongue_dorsum"}
    tr2, ok2 = pm.motion_parameters(y2, valid)
    assert np.isnan(tr2["TongueBackH"]).all() and not ok2["TongueBackH"].any()


def test_coefficient_estimates_recover_slopes():
    rng = np.random.default_rng(1)
    jaw = -10 - 8 * rng.random(400)
    lip_term = np.where(np.arange(400) % 4 == 0, 0.0, -6.0 * rng.random(400))  # closures at 0
    ll = 1.06 * jaw + 5.0 + lip_term
    ul = 1.06 * jaw + 5.0 + 0.2 + 0.0 * jaw  # closure: aperture 0.2 mm exactly when lip_term 0
    ul = np.maximum(ul, ll + 0.2)
    est = pm.estimate_lip_jaw(ll, ul, jaw, closure_tol_mm=0.05)
    assert est["slope"] == pytest.approx(1.06, abs=0.02) and est["n"] >= 50
    tip = 0.925 * jaw + 3.0 + rng.normal(0, 0.05, 400)
    assert pm.estimate_tongue_jaw(tip, jaw)["slope"] == pytest.approx(0.925, abs=0.02)
    assert pm.estimate_tongue_jaw(np.full(400, np.nan), jaw) is None


def test_resample_lipw_to_ema_time_base():
    ft = np.arange(10) / 25.0
    w = 50 + 10 * ft
    valid = np.ones(10, bool)
    valid[5] = False  # one bad frame: bridged (gap 2 periods > 1.5 -> NaN there)
    t = np.arange(0, 0.4, 0.005)
    out = pm.resample_lipw(t, ft, w, valid)
    assert out[0] == pytest.approx(50.0)
    assert out[np.searchsorted(t, 0.06)] == pytest.approx(50.6, abs=1e-9)
    assert np.isnan(out[np.searchsorted(t, 0.19)])  # across the gap
    assert np.isnan(out[-1])  # after the last frame (0.36 s)
    assert np.isnan(pm.resample_lipw(t, ft, w, np.zeros(10, bool))).all()


def _sweep(n=400, fs=200.0):
    t = np.arange(n) / fs
    pos = np.zeros((n, 8, 2))
    pos[:, 0] = (-4.0, 46.0)
    pos[:, 2, 1] = 10.0
    pos[:, 3, 1] = -15.0
    pos[:, 4, 1] = -10.0 - 3 * np.sin(2 * np.pi * 4 * t)
    pos[:, 5, 1] = 5.0
    pos[:, 7, 1] = 8.0
    return Sweep(pos, [f"c{i}" for i in range(8)], list(ROLES), fs, name="s", speaker="spk")


def test_parameters_step_compute_with_and_without_lipw():
    from pipeline.steps.parameters import compute

    sw = _sweep()
    ds, attrs = compute(sw, {"tip_jaw": 0.9}, {"data": None, "status": {"status": "missing",
                                                                      "reason": "no video"}},
                        {"kind": "pattern", "pattern": "t-a"})
    assert attrs["calibration"]["tip_jaw"] == 0.9 and attrs["calibration"]["lip_jaw"] == 1.06
    assert np.isnan(ds["LipW"]).all() and attrs["lipw_status"] == "missing"
    assert ds["LJawH"][0] == pytest.approx(-10.0)
    assert ds["TongueTipH"][0] == pytest.approx(5 + 9.0)
    assert "lip_jaw" not in attrs["estimates"]  # only for bilabial sweeps
    assert attrs["estimates"]["tip_jaw"]["slope"] == pytest.approx(0.0, abs=1e-9)  # tip fixed
    ft = np.arange(0, 2.0, 0.04)
    lw = {"data": {"frame_t_s": ft, "width_px": 60 + 0 * ft, "valid": np.ones(len(ft), bool),
                   "attrs": {"neutral_width_px": 60.0, "method": "mesh"}},
          "status": {"status": "ok"}}
    ds, attrs = compute(sw, {}, lw, {"kind": "pattern", "pattern": "p-a"})
    assert np.nanmax(np.abs(ds["LipW"] - 60)) < 1e-9 and attrs["lipw_neutral_px"] == 60.0
    assert len(ds["lipw_frame_px"]) == len(ft)
