"""NDI Wave .tsv, Haskins mview .mat, EMU SSFF: round trips and bad input."""

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.io.mview import read_mview_sweep, write_mview
from pipeline.io.ndi import read_ndi_sweep, write_ndi_tsv
from pipeline.io.ssff import read_ssff, read_ssff_sweep, write_ssff


def _xyz(n=80, k=4, seed=4):
    return np.round(np.random.default_rng(seed).uniform(-100, 100, (n, k, 3)), 4)


def test_ndi_roundtrip_missing_samples(tmp_path):
    xyz = _xyz()
    xyz[7, 2] = np.nan
    t = 0.0193 + np.arange(80) / 100.0 + np.random.default_rng(0).uniform(-2e-4, 2e-4, 80)
    p = write_ndi_tsv(tmp_path / "w.tsv", t, xyz, sensor_numbers=[1, 3, 4, 8])
    s = read_ndi_sweep(p, {"Sensor 3": "nose", 8: "upper_incisor"})
    assert s.fs_hz == 100.0 and s.coil_names == ["Sensor 1", "Sensor 3", "Sensor 4", "Sensor 8"]
    assert s.roles == ["other", "nose", "other", "upper_incisor"]
    ok = np.isfinite(xyz).all(axis=2)
    np.testing.assert_array_equal(s.valid, ok)
    np.testing.assert_allclose(s.pos_mm[ok], xyz[ok][:, [0, 2]], atol=1e-6)
    np.testing.assert_allclose(s.extra["z_mm"][ok], xyz[ok][:, 1], atol=1e-6)


def test_ndi_bad(tmp_path):
    p = write_ndi_tsv(tmp_path / "w.tsv", np.arange(5) / 100, _xyz(5, 2))
    lines = p.read_text().splitlines()
    lines[3] = lines[3].replace(lines[3].split("\t")[6], "abc", 1)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"w\.tsv: line 4, column 7.*expected a number.*'abc'"):
        read_ndi_sweep(p)
    lines[3] = "\t".join(lines[3].split("\t")[:-9])
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"line 4: expected 21 tab-separated fields.*12"):
        read_ndi_sweep(p)
    p.write_text("a\tb\tc\td\n1\t2\t3\t4\n")
    with pytest.raises(InputError, match="header row"):
        read_ndi_sweep(p)


def test_mview_roundtrip_labels(tmp_path):
    sig = {nm: np.random.default_rng(i).normal(0, 20, (90, 6)) for i, nm in
           enumerate(["TT", "UL", "LL", "JAW"])}
    phones = [(0.0, 0.2, "sp"), (0.2, 0.35, "DH")]
    words = [(0.0, 0.2, "sp"), (0.2, 0.5, "THE")]
    p = write_mview(tmp_path / "F01_X.mat", sig, fs_hz=100.0, phones=phones, words=words)
    s = read_mview_sweep(p, {"UL": "upper_incisor"})
    assert s.coil_names == ["TT", "UL", "LL", "JAW"] and s.fs_hz == 100.0
    assert s.roles == ["tongue_tip", "upper_incisor", "lower_lip", "jaw"]
    np.testing.assert_allclose(s.pos_mm[:, 1, 0], sig["UL"][:, 0], atol=1e-4)
    np.testing.assert_allclose(s.pos_mm[:, 1, 1], sig["UL"][:, 2], atol=1e-4)
    np.testing.assert_allclose(s.extra["z_mm"][:, 3], sig["JAW"][:, 1], atol=1e-4)
    assert s.annotations["phones"] == phones and s.annotations["words"] == words


def test_mview_bad(tmp_path):
    p = tmp_path / "junk.mat"
    p.write_bytes(b"MATLAB 5.0 MAT-file" + b"\x00" * 50 + b"\xff" * 300)
    with pytest.raises(InputError, match=r"junk\.mat: header bytes 126-127: expected the "
                                         r"endian indicator"):
        read_mview_sweep(p)
    sig = {"TT": np.zeros((10, 6)), "UL": np.zeros((12, 6))}
    p = write_mview(tmp_path / "m.mat", sig)
    with pytest.raises(InputError, match=r"m\.mat: sensor UL: expected 10 samples"):
        read_mview_sweep(p)


@pytest.mark.parametrize("machine", ["IBM-PC", "SPARC"])
def test_ssff_roundtrip(tmp_path, machine):
    xyz = _xyz(60, 3)
    xyz[-5:] = 0.0  # padding rows
    stem = tmp_path / "utt1"
    for k, (ext, pre) in enumerate([("t_tip", "tt"), ("upper_lip", "ul"), ("jaw", "jw")]):
        cols = {f"{pre}_pos{a}": xyz[:, k, i] for i, a in enumerate("xyz")}
        cols.update({f"{pre}_ori{a}": np.zeros(60) for a in "xyz"})
        write_ssff(stem.with_name(f"utt1.{ext}"), cols, 200.0, 0.5, machine=machine)
    write_ssff(stem.with_name("utt1.fms"), {"fm": np.zeros((60, 4))}, 200.0,
               types={"fm": "SHORT"})
    (tmp_path / "utt1.wav").write_bytes(b"RIFF....")
    tr = read_ssff(stem.with_name("utt1.jaw"))
    assert tr["fs_hz"] == 200.0 and tr["keys"]["Machine"] == machine
    s = read_ssff_sweep(stem, {"ul": "upper_incisor"})
    assert s.coil_names == ["jaw", "t_tip", "upper_lip"] and s.t0_s == 0.5
    assert s.roles == ["jaw", "tongue_tip", "upper_incisor"]
    assert s.attrs["skipped_files"] == ["utt1.fms"]
    order = [2, 0, 1]
    np.testing.assert_allclose(s.pos_mm[:55, :, 0], -xyz[:55, order, 1], atol=1e-4)
    np.testing.assert_allclose(s.pos_mm[:55, :, 1], xyz[:55, order, 2], atol=1e-4)
    assert not s.valid[-5:].any() and s.valid[:55].all()


def test_ssff_bad(tmp_path):
    stem = tmp_path / "u"
    p = write_ssff(stem.with_name("u.jaw"), {"jw_posx": np.zeros(10), "jw_posy": np.ones(10),
                                             "jw_posz": np.ones(10)}, 200.0)
    p.write_bytes(p.read_bytes()[:-2])
    with pytest.raises(InputError, match=r"u\.jaw: body size: expected a whole number of "
                                         r"12-byte records"):
        read_ssff_sweep(stem)
    p.write_bytes(p.read_bytes().replace(b"FLOAT", b"FLAOT", 1))
    with pytest.raises(InputError, match="header line 5"):
        read_ssff_sweep(stem)
    p.write_bytes(b"SSFF -- (c) SHLRC\nMachine IBM-PC\n")
    with pytest.raises(InputError, match="line of dashes"):
        read_ssff_sweep(stem)
    with pytest.raises(InputError, match="tracks"):
        read_ssff_sweep(tmp_path / "nothing")


def test_ssff_without_records(tmp_path):
    stem = tmp_path / "e"
    write_ssff(stem.with_name("e.jaw"), {f"jw_pos{a}": np.zeros(0) for a in "xyz"}, 200.0)
    s = read_ssff_sweep(stem)  # a sweep of no samples: read_session_sweep refuses it
    assert s.n_samples == 0 and s.n_coils == 1
