"""Corpus normalisation: anchors, directions, the LLipR truncation, inverse, the JSON file."""

import json

import numpy as np
import pytest

from pipeline import normalise as nm
from pipeline.errors import InputError


def _tab(**vals):
    n = len(next(iter(vals.values())))
    t = {f"value_{p}": np.asarray(v, float) for p, v in vals.items()}
    t["role"] = ["C", "V"] * (n // 2)
    return t


def test_ljawh_reversed_min_max():
    m = nm.anchors("LJawH", [-10.0, -25.0, -12.0], ["a", "b", "c"])
    assert m["raw_at"] == {"0": -10.0, "1": -25.0} and m["set_by"] == {"0": "a", "1": "b"}
    assert m["direction"] == -1 and m["usable"]
    assert nm.normalise("LJawH", [-10, -25, -17.5], m) == pytest.approx([0, 1, 0.5])


def test_liph_piecewise_about_the_neutral():
    m = nm.anchors("LipH", [-30.0, -10.0, -18.0], ["a", "b", "c"], neutral=-20.0,
                   neutral_sweeps=["rest1"])
    assert m["raw_at"] == {"-1": -30.0, "0": -20.0, "1": -10.0}
    assert nm.normalise("LipH", [-30, -25, -20, -15, -10], m) == pytest.approx(
        [-1, -0.5, 0, 0.5, 1])
    # asymmetric sides: each side its own slope
    m = nm.anchors("LipH", [-40.0, -10.0], ["a", "b"], neutral=-20.0)
    assert nm.normalise("LipH", [-30, -15], m) == pytest.approx([-0.5, 0.5])
    back = nm.denormalise("LipH", [-1, -0.5, 0, 0.5, 1], m)
    assert back == pytest.approx([-40, -30, -20, -15, -10])
    # no neutral -> unusable, with the reason
    m = nm.anchors("LipH", [-40.0, -10.0], ["a", "b"])
    assert not m["usable"] and "neutral" in m["reason"]
    assert np.isnan(nm.normalise("LipH", -20.0, m))


def test_tongue_min_max_and_llipr_truncation():
    m = nm.anchors("TongueTipH", [2.0, 12.0, 7.0], ["a", "b", "c"])
    assert nm.normalise("TongueTipH", 7.0, m) == pytest.approx(0.5)
    m = nm.anchors("LLipR", [-0.9, 0.2, 0.8, -0.1], list("abcd"))
    assert m["clip_below_zero"] and m["raw_at"] == {"0": 0.0, "1": 0.8}
    out = nm.normalise("LLipR", [-0.9, -0.1, 0.0, 0.2, 0.8], m)
    assert out == pytest.approx([0, 0, 0, 0.25, 1])
    assert nm.denormalise("LLipR", 0.25, m) == pytest.approx(0.2)
    # a corpus without anything above the threshold: all zeros, not NaN
    m = nm.anchors("LLipR", [-0.9, -0.1], ["a", "b"])
    assert m["usable"] and m["all_zero"] and nm.normalise("LLipR", -0.5, m) == 0


def test_lipw_narrower_is_positive():
    m = nm.anchors("LipW", [50.0, 60.0, 75.0], ["u", "a", "i"], neutral=60.0)
    assert m["raw_at"] == {"-1": 75.0, "0": 60.0, "1": 50.0}
    assert nm.normalise("LipW", [50, 55, 60, 75], m) == pytest.approx([1, 0.5, 0, -1])
    assert nm.denormalise("LipW", [1, -1], m) == pytest.approx([50, 75])


def test_rest_values_and_build_document(tmp_path):
    t = np.arange(0, 2, 0.01)
    x = np.where((t > 0.35) & (t < 1.6), 5.0, 1.0)
    assert np.all(nm.rest_values(t, x, 0.3) == 1.0)
    assert len(nm.rest_values(t, x, whole=True)) == len(t)
    tabs = [("s1", _tab(LJawH=[-10, -20], LipH=[-10, -30], TongueTipH=[1, 2],
                        TongueBackH=[3, 4], LLipR=[0.5, -1], LipW=[np.nan, np.nan]))]
    neutrals = {"LipH": (-20.0, ["rest1"]), "LipW": (np.nan, [])}
    est = {"s1": {"tip_jaw": {"slope": 0.9}}, "s2": {"tip_jaw": {"slope": 1.0}, "lip_jaw": None}}
    doc = nm.build_normalisation(tabs, neutrals, est, {"lip_jaw": 1.06})
    assert doc["parameters"]["LipH"]["neutral_sweeps"] == ["rest1"]
    assert not doc["parameters"]["LipW"]["usable"]
    assert doc["estimates"]["corpus"]["tip_jaw"]["median"] == pytest.approx(0.95)
    from pipeline.atomic import write_json

    write_json(tmp_path / "n.json", doc)
    back = nm.load_normalisation(tmp_path / "n.json")
    assert nm.normalise("LJawH", -15.0, back) == pytest.approx(0.5)
    (tmp_path / "bad.json").write_text(json.dumps({"format": "x"}))
    with pytest.raises(InputError, match="massy-normalisation"):
        nm.load_normalisation(tmp_path / "bad.json")
    with pytest.raises(InputError, match="no such file"):
        nm.load_normalisation(tmp_path / "none.json")
