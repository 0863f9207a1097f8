"""Non-numeric header fields in every format: InputError naming the file and the field."""

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.io.ag100 import read_ag100_sweep, write_ag100_protocol, write_ag100_sweep
from pipeline.io.est import read_est_frames, write_est_track
from pipeline.io.pos import read_pos_sweep, write_pos
from pipeline.io.ssff import read_ssff_sweep, write_ssff


def test_ag100_protocol_non_numeric(tmp_path):
    write_ag100_sweep(tmp_path, "ST", 4, np.zeros((20, 10, 2)))
    p = write_ag100_protocol(tmp_path, "ST", [{"number": 4, "n_samples": 20, "start_s": 0,
                                               "comment": "x"}])
    p.write_text(p.read_text().replace("04  20  0.000", "04  2O  0.000"))
    b = tmp_path / "ST"
    files = {"coords_1_5": b.with_name("ST.004"), "coords_6_10": b.with_name("ST.104"),
             "protocol": p}
    with pytest.raises(InputError, match=r"ST\.PRT: line \d+: expected sweep number, sample"):
        read_ag100_sweep(files, {}, {})
    p.write_text(p.read_text().replace("2O", "20").replace("sample_rate_hz = 200",
                                                             "sample_rate_hz = fast"))
    with pytest.raises(InputError, match=r"ST\.PRT: system parameter sample_rate_hz"):
        read_ag100_sweep(files, {}, {})


def test_est_non_numeric_header(tmp_path):
    p = write_est_track(tmp_path / "a.ema", np.arange(3) / 500, np.zeros((3, 2)), ["a_x", "a_y"])
    p.write_text(p.read_text().replace("NumFrames 3", "NumFrames three"))
    with pytest.raises(InputError, match=r"a\.ema: header NumFrames: expected an integer"):
        read_est_frames(p)


def test_pos_non_numeric_header(tmp_path):
    p = write_pos(tmp_path / "a.pos", np.ones((5, 4, 7)), fs_hz=250)
    p.write_bytes(p.read_bytes().replace(b"SamplingFrequencyHz=250", b"SamplingFrequencyHz=abc"))
    with pytest.raises(InputError, match=r"a\.pos: .*SamplingFrequencyHz.*expected a number"):
        read_pos_sweep(p)


def test_ssff_non_numeric_header(tmp_path):
    p = write_ssff(tmp_path / "u.jaw", {f"jw_pos{a}": np.ones(5) for a in "xyz"}, 200.0)
    p.write_bytes(p.read_bytes().replace(b"Record_Freq 200", b"Record_Freq 2x0"))
    with pytest.raises(InputError, match=r"u\.jaw: .*Record_Freq.*expected a number"):
        read_ssff_sweep(tmp_path / "u")
