"""The ingest step: a session's sweep -> canonical HDF5; bad data -> rejection record, exit 0."""

import numpy as np
import yaml

from pipeline.cli import main
from pipeline.io.ag100 import write_ag100_protocol, write_ag100_sweep
from pipeline.io.est import write_est_track
from pipeline.sweep import read_status, read_sweep


def _session(folder, doc):
    p = folder / "session.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def _ag100_session(tmp_path):
    raw = tmp_path / "raw"
    raw.mkdir()
    pos = np.random.default_rng(0).uniform(-50, 50, (200, 10, 2))
    for nn in (1, 2):
        write_ag100_sweep(raw, "DEMO", nn, pos)
    write_ag100_protocol(raw, "DEMO", [{"number": 1, "n_samples": 200, "start_s": 0,
                                        "comment": "p-a first"},
                                       {"number": 2, "n_samples": 200, "start_s": 2,
                                        "comment": "t-i"}])
    doc = {"speaker": "spk1", "format": "ag100", "format_options": {"study": "DEMO"},
           "channels": {1: "nose", "2": "upper_incisor", 3: "upper_lip", 4: "lower_lip",
                        5: "jaw", 6: "tongue_tip", 7: "tongue_blade", 8: "tongue_dorsum"},
           "sweeps": [{"id": "s01", "number": 1, "pattern": "p-a"},
                      {"id": "s 02/odd", "number": 2}]}
    return raw, _session(raw, doc)


def test_ingest_ok_and_rejected(tmp_path):
    raw, sess = _ag100_session(tmp_path)
    out = tmp_path / "d" / "s01.h5"
    assert main(["ingest", "--session", str(sess), "--sweep", "s01", "--out", str(out)]) == 0
    s, st = read_sweep(out)
    assert st["status"] == "ok" and st["stage"] == "ingest" and s.name == "s01"
    assert s.speaker == "spk1" and s.n_coils == 10 and s.roles[0] == "nose"
    assert s.attrs["comment"] == "p-a first" and s.attrs["pattern"] == "p-a"
    assert str(sess) in st["info"]["inputs"]
    assert s.provenance["sources"][0]["path"] == "DEMO.001"  # relative to the session folder

    from pipeline.session import safe_sweep_id

    sid = safe_sweep_id("s 02/odd")
    (raw / "DEMO.102").write_bytes((raw / "DEMO.102").read_bytes()[:-7])  # truncated
    out2 = tmp_path / "d" / f"{sid}.h5"
    assert main(["ingest", "--session", str(sess), "--sweep", sid, "--out", str(out2)]) == 0
    st = read_status(out2)
    assert st["status"] == "rejected" and "DEMO.102" in st["reason"]
    assert "whole number of 20-byte records" in st["reason"]


def test_ingest_rejects_missing_and_non_numeric(tmp_path):
    raw = tmp_path / "raw"
    raw.mkdir()
    t = np.arange(50) / 500.0
    v = np.zeros((50, 4))
    p = write_est_track(raw / "a.ema", t, v, ["ui_x", "ui_y", "bn_x", "bn_y"])
    p.write_text(p.read_text().replace("0.000000 0.000000 0.000000 0.000000\n0.0040",
                                       "0.000000 x 0.000000 0.000000\n0.0040", 1))
    sess = _session(raw, {"speaker": "m", "format": "est", "channels": {},
                          "sweeps": [{"id": "a", "file": "a.ema"}, {"id": "b", "file": "b.ema"}]})
    for sid, needle in (("a", "expected a number, found 'x'"), ("b", "b.ema: file")):
        out = tmp_path / f"{sid}.h5"
        assert main(["ingest", "--session", str(sess), "--sweep", sid, "--out", str(out)]) == 0
        st = read_status(out)
        assert st["status"] == "rejected" and needle in st["reason"], st["reason"]

    # a channel map that names a coil the file does not have (wrong channel count)
    write_est_track(raw / "c.ema", t, v, ["ui_x", "ui_y", "bn_x", "bn_y"])
    sess = _session(raw, {"speaker": "m", "format": "est", "channels": {"td": "tongue_dorsum"},
                          "sweeps": [{"id": "c", "file": "c.ema"}]})
    for sid, needle in (("c", "c.ema: channels ['td']"),):
        out = tmp_path / f"{sid}.h5"
        assert main(["ingest", "--session", str(sess), "--sweep", sid, "--out", str(out)]) == 0
        st = read_status(out)
        assert st["status"] == "rejected" and needle in st["reason"], st["reason"]
