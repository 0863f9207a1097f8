"""Malformed input gives InputError and nothing else: mutated files for every reader."""

import atexit
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.errors import InputError
from pipeline.io.ag100 import read_ag100_sweep, write_ag100_protocol, write_ag100_sweep
from pipeline.io.est import read_est_sweep, write_est_track
from pipeline.io.mview import read_mview_sweep, write_mview
from pipeline.io.ndi import read_ndi_sweep, write_ndi_tsv
from pipeline.io.pos import read_pos_sweep, write_pos
from pipeline.io.ssff import read_ssff_sweep, write_ssff

RNG = np.random.default_rng(11)
TMP = Path(tempfile.mkdtemp(prefix="massy-fuzz-"))
atexit.register(shutil.rmtree, TMP, ignore_errors=True)
NAMES = ["ui_x", "ui_y", "bn_x", "bn_y"]


def _seed_files():
    write_ag100_sweep(TMP, "ST", 1, RNG.uniform(-50, 50, (30, 10, 2)))
    write_ag100_protocol(TMP, "ST", [{"number": 1, "n_samples": 30, "start_s": 0,
                                      "comment": "c"}])
    sweeps = {
        "est_ascii": write_est_track(TMP / "a.ema", np.arange(20) / 500, RNG.normal(size=(20, 4)),
                                     NAMES),
        "est_binary": write_est_track(TMP / "b.ema", np.arange(20) / 500,
                                      RNG.normal(size=(20, 4)), NAMES, data_type="binary",
                                      breaks=np.ones(20, bool)),
        "pos": write_pos(TMP / "a.pos", RNG.normal(size=(20, 4, 7)), header_bytes=512),
        "ndi": write_ndi_tsv(TMP / "a.tsv", np.arange(10) / 100, RNG.normal(size=(10, 2, 3))),
        "mview": write_mview(TMP / "m.mat", {"TT": RNG.normal(size=(20, 6))},
                             phones=[(0, .1, "a")]),
        "ssff": write_ssff(TMP / "u.jaw", {f"jw_pos{a}": RNG.normal(size=20) for a in "xyz"},
                           200.0),
        "ag100": TMP / "ST.001",
        "ag100_prt": TMP / "ST.PRT",
    }
    return {k: (p, p.read_bytes()) for k, p in sweeps.items()}


SEEDS = _seed_files()
AG = {"coords_1_5": TMP / "ST.001", "coords_6_10": TMP / "ST.101", "tilt_1_5": TMP / "ST.T01",
      "tilt_6_10": TMP / "ST.U01", "protocol": TMP / "ST.PRT"}
READ = {
    "est_ascii": read_est_sweep, "est_binary": read_est_sweep, "pos": read_pos_sweep,
    "ndi": read_ndi_sweep, "mview": read_mview_sweep,
    "ssff": lambda p: read_ssff_sweep(p.with_suffix("")),
    "ag100": lambda p: read_ag100_sweep(AG, {1: "nose"}, {}),
    "ag100_prt": lambda p: read_ag100_sweep(AG, {1: "nose"}, {}),
}
TOKENS = [b"nan", b"inf", b"-", b"\n", b"\t", b" ", b"99999999999", b"1e308", b"\x00" * 4,
          b"EST_Header_End\n", b"-----------------\n", b"Column x FLOAT 9\n", b"=", b"\xff\xff"]


@st.composite
def mutation(draw, data: bytes):
    b = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["cut", "flip", "insert", "token", "zero"]))
        i = draw(st.integers(0, len(b)))
        if op == "cut":
            del b[i:]
        elif op == "flip" and i < len(b):
            b[i] = draw(st.integers(0, 255))
        elif op == "insert":
            b[i:i] = draw(st.binary(min_size=1, max_size=16))
        elif op == "token":
            b[i:i] = draw(st.sampled_from(TOKENS))
        elif op == "zero":
            b[i:i + 4] = bytes(len(b[i:i + 4]))
    return bytes(b)


@pytest.mark.parametrize("kind", sorted(SEEDS))
def test_mutated_files_raise_only_input_error(kind):
    path, original = SEEDS[kind]

    @settings(max_examples=60, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(mutation(original))
    def check(data):
        for p, b in SEEDS.values():
            if p != path and p.suffix in (".001", ".PRT"):
                p.write_bytes(b)  # the AG100 family: only one file mutated at a time
        path.write_bytes(data)
        try:
            READ[kind](path)
        except InputError:
            pass

    try:
        check()
    finally:
        path.write_bytes(original)
