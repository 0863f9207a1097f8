"""EST track files: ascii/binary, both byte orders, breaks on/off, header-less MOCHA body."""

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.io.est import MOCHA_CHANNELS, read_est_frames, read_est_sweep, write_est_track

NAMES = ["ui_x", "ui_y", "bn_x", "bn_y", "tt_x", "tt_y"]


def _data(n=250, fs=500.0):
    rng = np.random.default_rng(2)
    t = np.arange(n) / fs
    v = np.round(rng.uniform(-6000, 6000, (n, len(NAMES))), 2)
    return t, v


@pytest.mark.parametrize("data_type,order", [("ascii", "01"), ("binary", "01"),
                                             ("binary", "10")])
@pytest.mark.parametrize("with_breaks", [False, True])
def test_roundtrip(tmp_path, data_type, order, with_breaks):
    t, v = _data()
    br = np.ones(len(t), bool)
    br[10:13] = False
    p = write_est_track(tmp_path / "a.ema", t, v, NAMES, data_type=data_type, byte_order=order,
                        breaks=br if with_breaks else None)
    fr = read_est_frames(p)
    tol = 1e-3 if data_type == "binary" else 1e-6  # float32 body
    np.testing.assert_allclose(fr["values"], v, atol=tol)
    np.testing.assert_allclose(fr["t_s"], t, atol=1e-6)
    assert fr["names"] == NAMES
    s = read_est_sweep(p, {"tt": "tongue_blade"})
    assert s.fs_hz == 500.0 and s.n_samples == len(t) and s.coil_names == ["ui", "bn", "tt"]
    assert s.roles == ["upper_incisor", "nose", "tongue_blade"]  # map wins over the usual role
    np.testing.assert_allclose(s.pos_mm[:, 0, 0], -0.01 * v[:, 0], atol=1e-4)  # x flipped
    np.testing.assert_allclose(s.pos_mm[:, 0, 1], 0.01 * v[:, 1], atol=1e-4)
    assert s.valid[10:13].any() == (not with_breaks)


def test_headerless_mocha_body(tmp_path):
    t, _ = _data(20)
    v = np.random.default_rng(0).uniform(-100, 100, (20, 20))
    p = write_est_track(tmp_path / "m.ema", t, v, MOCHA_CHANNELS, breaks=np.ones(20, bool),
                        header=False)
    s = read_est_sweep(p)
    assert s.n_coils == 9 and s.fs_hz == 500.0 and s.attrs["headerless"]
    assert s.roles[s.coil_names.index("li")] == "jaw"
    i = s.coil_names.index("bn")
    np.testing.assert_allclose(s.pos_mm[:, i], np.c_[-v[:, 14], v[:, 19]] * 0.01, atol=1e-8)


def test_lying_numframes(tmp_path):
    t, v = _data(50)
    for dt in ("ascii", "binary"):
        p = write_est_track(tmp_path / f"a_{dt}.ema", t, v, NAMES, data_type=dt)
        txt = p.read_bytes().replace(b"NumFrames 50", b"NumFrames 60")
        p.write_bytes(txt)
        with pytest.raises(InputError, match=rf"a_{dt}\.ema.*(60 frames|2880 bytes)"):
            read_est_frames(p)


def test_wrong_channel_count_and_non_numeric(tmp_path):
    t, v = _data(30)
    p = write_est_track(tmp_path / "a.ema", t, v, NAMES)
    lines = p.read_text().splitlines()
    k = lines.index("EST_Header_End") + 5
    bad = lines[k].split()
    lines[k] = " ".join(bad[:-1])
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=rf"a\.ema: line {k + 1}: expected 7 fields, found 6"):
        read_est_frames(p)
    lines[k] = " ".join(bad[:3] + ["12,5"] + bad[4:])
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=rf"line {k + 1}, field 4: expected a number.*12,5"):
        read_est_frames(p)


def test_bad_headers(tmp_path):
    p = tmp_path / "h.ema"
    p.write_text("EST_File Track\nNumFrames 2\nEST_Header_End\n")
    with pytest.raises(InputError, match="NumChannels"):
        read_est_frames(p)
    p.write_text("EST_File Track\nNumFrames 2\nNumChannels 99999999\nEST_Header_End\n")
    with pytest.raises(InputError, match="NumChannels"):
        read_est_frames(p)
    p.write_text("EST_File Track\nNumFrames 2\nNumChannels 2\n")
    with pytest.raises(InputError, match="EST_Header_End"):
        read_est_frames(p)
    p.write_text("1 2 3\n")
    with pytest.raises(InputError, match="header-less MOCHA body"):
        read_est_frames(p)
