"""Every real recording in ../shared/data/real/ema/ reads with the right shape, rate, duration
and plausible coordinates (skipped when the folder is absent)."""

import json

import numpy as np
import pytest

from pipeline.io.est import read_est_sweep
from pipeline.io.mview import read_mview_sweep
from pipeline.io.ndi import read_ndi_sweep
from pipeline.io.pos import read_pos_sweep
from pipeline.io.ssff import read_ssff_sweep

pytestmark = pytest.mark.real


def _ema(real_dir, sub):
    d = real_dir / "ema" / sub
    if not d.is_dir():
        pytest.skip(f"{d} not present")
    return d


def _median(s, role):
    c = s.coil(role)
    return np.nanmedian(np.where(s.valid[:, s.index(role), None], c, np.nan), axis=0)


def test_mocha_headerless(real_dir):
    s = read_est_sweep(_ema(real_dir, "mocha_fsew0") / "fsew0_001.ema")
    assert s.n_coils == 9 and s.fs_hz == 500.0 and s.n_samples == 966
    assert s.duration_s == pytest.approx(1.932)
    assert set(s.roles) >= {"nose", "upper_incisor", "jaw", "upper_lip", "lower_lip",
                            "tongue_tip", "tongue_blade", "tongue_dorsum", "velum"}
    assert s.valid.all()
    assert np.abs(_median(s, "upper_incisor")).max() < 2.0  # already incisor-relative
    ul, ll, tt = _median(s, "upper_lip"), _median(s, "lower_lip"), _median(s, "tongue_tip")
    assert ul[0] > 0 and ll[0] > 0 and tt[0] < 0          # x anterior after the flip
    assert ul[1] > ll[1] and _median(s, "nose")[1] > 30   # nose root well above the incisor
    assert np.nanmax(np.abs(s.pos_mm)) < 120


def test_ag501_pos(real_dir):
    d = _ema(real_dir, "ag501_ema2wav")
    alloc = json.loads((d / "config.json").read_text())["channel_allocation"]
    cmap = {int(ch): {"nose": "nose", "ulip": "upper_lip", "llip": "lower_lip", "chin": "chin",
                      "ttip": "tongue_tip", "lear": "ear_left", "rear": "ear_right"}.get(nm,
                                                                                         "other")
            for nm, ch in alloc.items()}
    s = read_pos_sweep(d / "0023.pos", cmap)
    assert s.n_coils == 16 and s.fs_hz == 250.0 and s.n_samples == 896
    assert s.duration_s == pytest.approx(3.584)
    assert s.attrs["pos_header"]["version"] == "003"
    assert s.attrs["unused_channels"] == list(range(10, 17))
    assert s.valid[:, :9].all() and not s.valid[:, 9:].any()
    assert _median(s, "upper_lip")[1] > _median(s, "lower_lip")[1]
    assert _median(s, "upper_lip")[0] > _median(s, "tongue_tip")[0]   # lips in front
    assert _median(s, "ear_left")[0] < -80                            # ears far behind
    assert np.abs(s.pos_mm[s.valid]).max() < 200


def test_ndi_wave(real_dir):
    s = read_ndi_sweep(_ema(real_dir, "ndi_wave") / "Example3.tsv")
    assert s.n_coils == 15 and s.fs_hz == 100.0 and s.n_samples == 100
    assert s.duration_s == pytest.approx(1.0)
    # sensors 1, 8, 9, 10, 13, 14, 15, 16 carry data; the others are empty fields throughout
    assert s.valid.sum(axis=0).tolist() == [100] + [0] * 6 + [100] * 3 + [0] * 2 + [100] * 3
    assert np.abs(s.pos_mm[s.valid]).max() < 300


def test_haskins_mview(real_dir):
    s = read_mview_sweep(_ema(real_dir, "haskins_mview") / "F01_B01_S01_R01_N.mat")
    assert s.coil_names == ["TR", "TB", "TT", "UL", "LL", "ML", "JAW", "JAWL"]
    assert s.fs_hz == 100.0 and s.n_samples == 262 and s.duration_s == pytest.approx(2.62)
    assert _median(s, "upper_lip")[1] > _median(s, "lower_lip")[1] > _median(s, "jaw")[1]
    assert _median(s, "upper_lip")[0] > _median(s, "tongue_tip")[0] > _median(s,
                                                                              "tongue_dorsum")[0]
    ph, wd = s.annotations["phones"], s.annotations["words"]
    assert ph[1][2] == "DH" and [w[2] for w in wd[1:3]] == ["THE", "BIRCH"]
    assert all(a <= b for a, b, _ in ph) and ph[-1][1] <= s.duration_s + 0.05


def test_emu_ssff(real_dir):
    s = read_ssff_sweep(_ema(real_dir, "emu_ssff") / "dfgspp_mo1_prosody_0020")
    assert sorted(s.coil_names) == ["jaw", "lower_lip", "t_back", "t_mid", "t_tip", "upper_lip"]
    assert s.fs_hz == 200.0 and s.n_samples == 800 and s.duration_s == pytest.approx(4.0)
    assert s.valid.sum(axis=0).tolist() == [760] * 6        # 40 zero-padded rows at the end
    assert _median(s, "upper_lip")[0] > _median(s, "tongue_tip")[0] > _median(s,
                                                                              "tongue_dorsum")[0]
    assert _median(s, "upper_lip")[1] > _median(s, "lower_lip")[1]
    assert np.abs(s.pos_mm[s.valid]).max() < 100
