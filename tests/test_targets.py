"""Minimum-motion target frames: holds, plateaus, masked samples, LipW extremes, real MOCHA."""

import json

import numpy as np
import pytest

from pipeline import targets as tg
from pipeline.errors import DataError
from pipeline.trajectory import hold_intervals, track

FS = 200.0


def _hold_track(values, bounds, t):
    hs, he = hold_intervals(bounds[:-1], bounds[1:], 0.6)
    return track(t, hs, he, values), hs, he


def test_target_inside_the_hold_with_the_hold_value():
    t = np.arange(0, 1.2, 1 / FS)
    bounds = np.array([0.0, 0.3, 0.45, 0.65, 0.8, 1.2])
    vals = np.array([0.0, 5.0, -3.0, 4.0, 0.0])
    x, hs, he = _hold_track(vals, bounds, t)
    rng = np.random.default_rng(0)
    xn = x + rng.normal(0, 0.02, len(t))
    for k in (1, 2, 3):
        tt, vv = tg.min_motion_target(t, xn, bounds[k], bounds[k + 1], 0.02)
        assert hs[k] - 1e-9 <= tt <= he[k] + 1e-9
        assert vv == pytest.approx(vals[k], abs=0.03)


def test_flat_stretch_gives_its_centre_and_ties_prefer_the_middle():
    t = np.arange(0, 1.0, 1 / FS)
    x = np.where(t < 0.5, 2 * t, 1.0)  # a ramp, then flat from 0.5 s
    tt, vv = tg.min_motion_target(t, x, 0.3, 0.9, 0.0)
    assert tt == pytest.approx(0.7, abs=0.011) and vv == pytest.approx(1.0)
    # everything flat: the middle of the segment
    tt, vv = tg.min_motion_target(t, np.ones_like(t), 0.2, 0.6, 0.02)
    assert tt == pytest.approx(0.4, abs=0.011)
    assert tg._longest_run_centre(np.array([1, 1, 0, 0, 1, 1], bool), prefer=5) == 4


def test_masked_samples_are_not_candidates():
    t = np.arange(0, 1.0, 1 / FS)
    x = (t - 0.5) ** 2  # minimum motion at 0.5 s
    x[(t > 0.45) & (t < 0.55)] = np.nan  # ... but masked there
    tt, vv = tg.min_motion_target(t, x, 0.3, 0.7, 0.02)
    assert np.isfinite(vv) and not (0.45 < tt < 0.55)
    assert abs(tt - 0.5) < 0.08
    tt, vv = tg.min_motion_target(t, np.full_like(t, np.nan), 0.3, 0.7)
    assert np.isnan(tt) and np.isnan(vv)


def _params_and_table():
    t = np.arange(0, 1.2, 1 / FS)
    bounds = np.array([0.0, 0.3, 0.45, 0.65, 0.8, 1.2])
    params = {"t_s": t}
    for p, vals in {"LJawH": [0, -2, -10, -2, 0], "LipH": [0, 3, -2, 3, 0],
                    "LLipR": [-1, -0.5, -1.2, -0.5, -1], "TongueTipH": [0, 1, 2, 1, 0],
                    "TongueBackH": [0, 4, 1, 4, 0]}.items():
        params[p], _, _ = _hold_track(np.array(vals, float), bounds, t)
    table = {"start_s": bounds[:-1], "end_s": bounds[1:], "phone": ["_", "m", "a", "m", "_"],
             "viseme": ["pause", "p", "a", "p", "pause"], "kind": ["pause", "C", "V", "C", "pause"],
             "syllable": np.array([0, 3, 3, 4, 0])}
    return params, table


def test_pick_targets_rows_flags_and_lipw():
    params, table = _params_and_table()
    rows = tg.target_rows(table, "pattern", 3)
    assert rows == [1, 2]
    params["TongueBackH"][(params["t_s"] >= 0.3) & (params["t_s"] <= 0.45)] = np.nan
    ft = np.arange(0, 1.2, 0.04)
    w = 60 + np.where((ft > 0.3) & (ft < 0.45), -12, 0) + np.where((ft > 0.45) & (ft < 0.65), 8, 0)
    params.update(lipw_frame_t_s=ft, lipw_frame_px=w.astype(float))
    out = tg.pick_targets(params, table, rows, 0.02, lipw_neutral_px=60.0)
    assert out["role"] == ["C", "V"] and out["viseme"] == ["p", "a"]
    assert out["value_LJawH"] == pytest.approx([-2, -10], abs=1e-6)
    assert out["value_LipH"] == pytest.approx([3, -2], abs=1e-6)
    assert np.isnan(out["value_TongueBackH"][0]) and "no_valid:TongueBackH" in out["flags"][0]
    assert out["value_LipW"] == pytest.approx([48, 68])
    assert 0.3 <= out["time_LipW"][0] <= 0.45
    assert out["flags"][1] == ""
    # every row of an 'all' table (not pauses)
    assert tg.target_rows(table, "all") == [1, 2, 3]
    # nothing valid in a target segment -> DataError naming the segment
    for p in ("LJawH", "LipH", "LLipR", "TongueTipH", "TongueBackH"):
        params[p][(params["t_s"] >= 0.45) & (params["t_s"] <= 0.65)] = np.nan
    with pytest.raises(DataError, match="segment 3 .'a'"):
        tg.pick_targets(params, table, rows, 0.02, source="seg.h5")


def test_targets_step_rejects_and_passes_on(tmp_path):
    from pipeline.cli import main
    from pipeline.sweep import read_stage_h5, read_status, write_rejected, write_stage_h5

    params, table = _params_and_table()
    write_stage_h5(tmp_path / "p.h5", "parameters", params, attrs={"lipw_status": "missing"},
                   name="s1", speaker="spk")
    write_stage_h5(tmp_path / "s.h5", "segments", table,
                   attrs={"pattern": "p-a", "mode": "pattern", "source": "labels"},
                   name="s1", speaker="spk", info={"pattern": "p-a"})
    args = ["targets", "--parameters", str(tmp_path / "p.h5"), "--segments",
            str(tmp_path / "s.h5"), "--out", str(tmp_path / "t.h5"),
            "--options", json.dumps({"syllable": 3, "velocity_smoothing_s": 0.02})]
    assert main(args) == 0
    data, st = read_stage_h5(tmp_path / "t.h5")
    assert st["status"] == "ok" and data["attrs"]["pattern"] == "p-a"
    assert data["role"] == ["C", "V"] and np.allclose(data["value_LJawH"], [-2, -10], atol=1e-6)
    # syllable 2 does not exist in this table -> rejected
    args[-1] = json.dumps({"syllable": 2})
    assert main(args) == 0
    st = read_status(tmp_path / "t.h5")
    assert st["status"] == "rejected" and "syllable 2" in st["reason"]
    # an upstream rejection is passed on with the pattern
    write_rejected(tmp_path / "s.h5", "segments", "segments: bad labels", name="s1",
                   info={"pattern": "p-a"})
    args[-1] = "{}"
    assert main(args) == 0
    st = read_status(tmp_path / "t.h5")
    assert st["reason"] == "segments: bad labels" and st["info"]["pattern"] == "p-a"


@pytest.mark.real
def test_real_mocha_targets_for_every_labelled_segment(real_dir):
    est = pytest.importorskip("pipeline.io.est")
    from pipeline import segments as sg
    from pipeline.steps.parameters import compute

    d = real_dir / "ema" / "mocha_fsew0"
    sweep = est.read_est_sweep(d / "fsew0_001.ema", name="fsew0_001", speaker="fsew0")
    ds, attrs = compute(sweep, {}, None, {"kind": "other"})
    for p in ("LJawH", "LipH", "LLipR", "TongueTipH", "TongueBackH"):
        assert np.isfinite(ds[p]).mean() > 0.99, p
    t = sweep.t_s
    segs = sg.read_lab(d / "fsew0_001.lab")
    from pipeline.phonesets import load_phoneset

    table, _ = sg.labelled_segments(segs, "fsew0_001.lab", t[0], t[-1] + 1 / sweep.fs_hz, "all",
                                    None, load_phoneset("en_mocha"))
    rows = tg.target_rows(table, "all")
    out = tg.pick_targets(ds, table, rows, 0.02)
    assert len(rows) == 14 and len(out["role"]) == 14  # every segment but sil and breath
    for p in ("LJawH", "LipH", "LLipR", "TongueTipH", "TongueBackH"):
        v, tt = out[f"value_{p}"], out[f"time_{p}"]
        assert np.isfinite(v).all(), p
        assert np.all((tt >= out["seg_start_s"]) & (tt <= out["seg_end_s"])), p
    # "breath" is a pause of the MOCHA set; every other label maps to a viseme
    assert "?" not in out["viseme"] and out["phone"][0] == "dh" and out["viseme"][0] == "th"
