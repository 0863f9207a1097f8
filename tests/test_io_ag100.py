"""AG100 sweep family: writer/reader round trips, layouts, tilt, protocol, bad files."""

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.io.ag100 import (read_ag100_protocol, read_ag100_sweep, write_ag100_protocol,
                               write_ag100_sweep)


def _files(folder, study="ST", nn=3):
    b = folder / study
    return {"coords_1_5": b.with_name(f"{study}.0{nn:02d}"),
            "coords_6_10": b.with_name(f"{study}.1{nn:02d}"),
            "tilt_1_5": b.with_name(f"{study}.T{nn:02d}"),
            "tilt_6_10": b.with_name(f"{study}.U{nn:02d}"),
            "protocol": b.with_name(f"{study}.PRT")}


def _pos(n=400, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-80, 80, (n, 10, 2))


@pytest.mark.parametrize("opts", [
    {},
    {"int_bytes": 4, "byte_order": "big"},
    {"interleave": "channel_major"},
    {"int_bytes": 4, "interleave": "channel_major", "byte_order": "big", "x_sign": -1},
])
def test_roundtrip_layouts(tmp_path, opts):
    pos = _pos()
    pos[5, 3] = np.nan
    tilt = np.random.default_rng(1).uniform(-2, 2, (len(pos), 10))
    written = write_ag100_sweep(tmp_path, "ST", 3, pos, tilt=tilt, options=opts)
    assert [p.name for p in written] == ["ST.003", "ST.103", "ST.T03", "ST.U03"]
    nb = opts.get("int_bytes", 2)
    assert written[0].stat().st_size == len(pos) * 10 * nb
    s = read_ag100_sweep(_files(tmp_path), {1: "nose", "2": "upper_incisor", 7: "jaw"}, opts,
                         name="s", speaker="spk")
    assert s.n_coils == 10 and s.fs_hz == 200.0 and s.n_samples == len(pos)
    assert s.roles[:3] == ["nose", "upper_incisor", "other"] and s.roles[6] == "jaw"
    ok = np.isfinite(pos)
    assert np.abs(s.pos_mm[ok] - pos[ok]).max() <= 0.005 + 1e-9  # 0.01 mm quantisation
    assert not s.valid[5, 3] and s.valid[5, 2] and s.valid.sum() == 10 * len(pos) - 1
    assert np.abs(s.extra["tilt"] - tilt).max() <= 0.0005 + 1e-9
    assert len(s.provenance["sources"]) == 4 and all(len(r["sha256"]) == 64
                                                    for r in s.provenance["sources"])
    assert s.provenance["reader"] == "ag100"


def test_protocol_comment_rate_and_count(tmp_path):
    pos = _pos(300)
    write_ag100_sweep(tmp_path, "ST", 3, pos)
    write_ag100_protocol(tmp_path, "ST", [
        {"number": 2, "n_samples": 10, "start_s": 0.0, "comment": "other"},
        {"number": 3, "n_samples": 300, "start_s": 12.5, "comment": "p-a  pattern\nsweep"}],
        fs_hz=250.0)
    proto = read_ag100_protocol(tmp_path / "ST.PRT")
    assert proto["system"]["sample_rate_hz"] == "250" and set(proto["sweeps"]) == {2, 3}
    s = read_ag100_sweep(_files(tmp_path), {}, {})
    assert s.attrs["comment"] == "p-a pattern sweep" and s.attrs["start_s"] == 12.5
    assert s.fs_hz == 250.0 and s.t0_s == 0.0 and "tilt" not in s.extra
    assert read_ag100_sweep(_files(tmp_path), {}, {"sample_rate_hz": 250}).fs_hz == 250.0
    # a session rate the protocol contradicts is an error naming both
    with pytest.raises(InputError, match=r"ST\.PRT: system parameter sample_rate_hz: "
                                         r"expected the session's sample_rate_hz 200 Hz.*250 Hz"):
        read_ag100_sweep(_files(tmp_path), {}, {"sample_rate_hz": 200})


def test_protocol_lying_about_sample_count(tmp_path):
    write_ag100_sweep(tmp_path, "ST", 3, _pos(300))
    write_ag100_protocol(tmp_path, "ST", [{"number": 3, "n_samples": 301, "start_s": 0,
                                           "comment": ""}])
    with pytest.raises(InputError, match=r"ST\.PRT.*sample count.*300 samples.*301"):
        read_ag100_sweep(_files(tmp_path), {}, {})


def test_truncated_file(tmp_path):
    write_ag100_sweep(tmp_path, "ST", 3, _pos(100))
    p = tmp_path / "ST.103"
    p.write_bytes(p.read_bytes()[:-3])
    with pytest.raises(InputError, match=r"ST\.103: file size: expected a whole number of "
                                         r"20-byte records"):
        read_ag100_sweep(_files(tmp_path), {}, {})


def test_sample_count_mismatch(tmp_path):
    write_ag100_sweep(tmp_path, "ST", 3, _pos(100))
    p = tmp_path / "ST.103"
    p.write_bytes(p.read_bytes()[:-20])
    with pytest.raises(InputError, match=r"ST\.103: sample count: expected 100 samples"):
        read_ag100_sweep(_files(tmp_path), {}, {})


def test_missing_files(tmp_path):
    with pytest.raises(InputError, match=r"ST\.003: file"):
        read_ag100_sweep(_files(tmp_path), {}, {})
    write_ag100_sweep(tmp_path, "ST", 3, _pos(50))
    (tmp_path / "ST.103").unlink()
    s = read_ag100_sweep(_files(tmp_path), {1: "nose"}, {})  # channels 6-10 not needed
    assert s.n_coils == 5
    with pytest.raises(InputError, match=r"ST\.103.*channels 6-10"):
        read_ag100_sweep(_files(tmp_path), {1: "nose", 6: "jaw"}, {})


def test_bad_options_and_roles(tmp_path):
    write_ag100_sweep(tmp_path, "ST", 3, _pos(50))
    with pytest.raises(InputError, match="int_bytes"):
        read_ag100_sweep(_files(tmp_path), {}, {"int_bytes": 3})
    with pytest.raises(InputError, match="channels"):
        read_ag100_sweep(_files(tmp_path), {1: "nosee"}, {})


def test_writer_refuses_bad_shapes(tmp_path):
    with pytest.raises(ValueError):
        write_ag100_sweep(tmp_path, "ST", 3, np.zeros((5, 8, 2)))
    with pytest.raises(ValueError):
        write_ag100_sweep(tmp_path, "ST", 3, np.full((5, 10, 2), 400.0))  # beyond int16
