"""AG50x .pos: V001-V003 headers of different sizes, header-less AG500, unused channels, axes."""

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.io.pos import read_pos_sweep, write_pos


def _data(n=120, ch=16, seed=3):
    a = np.random.default_rng(seed).uniform(-90, 90, (n, ch, 7)).astype(np.float32)
    a[:, -3:] = 0.0  # unused channels
    return a


@pytest.mark.parametrize("version,header_bytes", [(1, 2048), (2, 4096), (3, 8192)])
def test_roundtrip_headers(tmp_path, version, header_bytes):
    a = _data()
    p = write_pos(tmp_path / "x.pos", a, fs_hz=250.0, version=version, header_bytes=header_bytes)
    s = read_pos_sweep(p, {3: "nose", "9": "jaw"})
    assert s.fs_hz == 250.0 and s.n_samples == 120 and s.n_coils == 16
    assert s.roles[2] == "nose" and s.roles[8] == "jaw" and s.roles.count("other") == 14
    assert s.attrs["unused_channels"] == [14, 15, 16]
    assert not s.valid[:, 13:].any() and s.valid[:, :13].all()
    np.testing.assert_array_equal(s.pos_mm[..., 0], a[..., 0])      # x anterior = +x
    np.testing.assert_array_equal(s.pos_mm[..., 1], a[..., 2])      # y superior = +z
    np.testing.assert_array_equal(s.extra["z_mm"], a[..., 1])       # lateral kept
    np.testing.assert_array_equal(s.extra["rms"], a[..., 5])


def test_headerless_ag500_and_axes(tmp_path):
    a = _data(ch=12)
    p = write_pos(tmp_path / "y.pos", a, version=None)
    with pytest.raises(InputError, match=r"y\.pos: line 1: expected an 'AG50xDATA_V00n' header "
                                         r"\(or format_options\.ag500: true"):
        read_pos_sweep(p)
    s = read_pos_sweep(p, options={"ag500": True}, axes={"x": "-y", "y": "+z"})
    assert s.fs_hz == 200.0 and s.n_coils == 12 and s.attrs["pos_header"] == {}
    np.testing.assert_array_equal(s.pos_mm[..., 0], -a[..., 1])
    np.testing.assert_array_equal(s.extra["z_mm"], a[..., 0])
    assert read_pos_sweep(p, options={"sample_rate_hz": 100, "ag500": True}).fs_hz == 100.0


def test_channel_map_for_another_device(tmp_path):
    p = write_pos(tmp_path / "x.pos", _data(ch=12), version=None)
    with pytest.raises(InputError, match=r"x\.pos: channels \['16'\]: expected channel names "
                                         r"or numbers 1-12"):
        read_pos_sweep(p, {3: "nose", 16: "jaw"}, options={"ag500": True})


def test_bad_pos(tmp_path):
    a = _data(10)
    p = write_pos(tmp_path / "t.pos", a)
    p.write_bytes(p.read_bytes()[:-5])
    with pytest.raises(InputError, match=r"t\.pos: body size: expected a whole number of "
                                         r"448-byte frames"):
        read_pos_sweep(p)
    p = write_pos(tmp_path / "c.pos", _data(10, ch=15))  # header says 15: fine
    b = p.read_bytes().replace(b"NumberOfChannels=15", b"NumberOfChannels=16")
    p.write_bytes(b)
    with pytest.raises(InputError, match="448-byte frames"):
        read_pos_sweep(p)
    b = p.read_bytes().replace(b"00004096", b"99999999")
    p.write_bytes(b)
    with pytest.raises(InputError, match="line 2"):
        read_pos_sweep(p)
    with pytest.raises(InputError, match="axes.x"):
        read_pos_sweep(write_pos(tmp_path / "d.pos", a), axes={"x": "+q"})


def test_header_without_counts(tmp_path):
    a = _data(10, ch=16)
    p = write_pos(tmp_path / "h.pos", a)
    p.write_bytes(p.read_bytes().replace(b"NumberOfChannels=16", b"Channels_unknown=16"))
    with pytest.raises(InputError, match=r"h\.pos: header: expected a NumberOfChannels= line"):
        read_pos_sweep(p)
    assert read_pos_sweep(p, options={"n_channels": 16}).n_coils == 16


def test_text_file_is_not_an_ag500(tmp_path):
    p = tmp_path / "notes.pos"
    p.write_bytes(b"x" * 336 * 233)  # divides by an AG500 frame: no longer read as 233 frames
    with pytest.raises(InputError, match="ag500: true"):
        read_pos_sweep(p)
