"""A second virtual speaker, unlike the demo where labs differ (docs/VIRTUAL_SPEAKER.md).

The demo speaker (``pipeline.demo.simulate``) is recorded like the seed's: AG100 files, rest trials,
video, the seed's jaw coefficients. This one is recorded as another lab would:

- EST binary tracks at 500 Hz with MOCHA coil names (``bn ui ul ll li tt tb td``, x posterior,
  0.01 mm units), one Praat TextGrid per sweep, all 135 CVCVCVCV patterns;
- no rest trials, no bite plate, no video (``video: none``);
- its own jaw-compensation coefficients and lip geometry (:data:`CALIBRATION`,
  :data:`GEOMETRY`), which the session does not state (``calibration`` left to estimate);
- more head motion: a mean head angle that differs by up to +-4 degrees between sweeps and
  swings of up to 3.5 degrees within one, translations of up to 5 mm.

The same ground-truth dominance model as the demo drives the parameters (so the recovery
figures compare alike); ``ground_truth.h5`` has the demo's layout plus the true calibration
(attribute ``calibration``). Deterministic for a seed.
"""

from __future__ import annotations

import numpy as np

from pipeline.demo.geometry import Geometry, coil_positions_mm, rotate_mm
from pipeline.inventory import PARAMETERS, PATTERN_IDS, pattern_phones

SPEAKER = "vsb"
FS_HZ = 500.0
#: this speaker's constants of equations 3b-3e (unlike the seed's 1.06, 0.925, 0.581)
CALIBRATION = {"lip_jaw": 0.82, "tip_jaw": 0.72, "dorsum_jaw": 0.43}
#: its midsagittal geometry: fuller lips further forward, a smaller jaw opening
GEOMETRY = Geometry(nose_mm=(-6.0, 50.0), condyle_mm=(-80.0, 24.0), jaw_rest_mm=(-1.0, -16.0),
                    jaw_open_mm=12.0, lower_lip_rest_mm=(13.5, -9.0),
                    upper_lip_rest_mm=(14.0, 10.5), lower_lip_close_mm=5.0,
                    upper_lip_close_mm=2.0, lip_protrusion_mm=3.0, llipr_lift_mm=3.0,
                    llipr_retract_mm=4.0, tip_rest_mm=(-9.0, -12.5), tip_raise_mm=13.0,
                    dorsum_rest_mm=(-40.0, -8.0), dorsum_raise_mm=12.0,
                    blade_rest_mm=(-24.0, -7.0))
#: MOCHA coil name of each geometry coil (``geometry.COILS`` order)
COIL_NAMES = ("bn", "ui", "ul", "ll", "li", "tt", "tb", "td")
CHANNELS = {"bn": "nose", "ui": "upper_incisor", "ul": "upper_lip", "ll": "lower_lip",
            "li": "jaw", "tt": "tongue_tip", "tb": "tongue_blade", "td": "tongue_dorsum"}
DEVICE_OFFSET_MM = (40.0, -20.0)
NECK_PIVOT_MM = (-90.0, -95.0)
NOISE_MM = 0.08


def session_doc(patterns=None) -> dict:
    pats = list(patterns or PATTERN_IDS)
    sweeps = [{"id": p, "kind": "pattern", "pattern": p, "phones": " ".join(pattern_phones(p)),
               "file": f"ema/{p}.ema", "labels": f"labels/{p}.TextGrid"} for p in pats]
    return {"speaker": SPEAKER, "format": "est", "channels": dict(CHANNELS),
            "format_options": {"unit_mm": 0.01, "x_sign": -1}, "video": "none",
            "sweeps": sweeps}


#: More head motion than the demo speaker's (pipeline.demo.simulate.HEAD_MOTION).
HEAD_MOTION = {"angle_deg": (4.0, (1.0, 3.5), (0.15, 0.5)),
               "shift_mm": (3.0, (0.5, 2.0), (0.1, 0.4)),
               "pivot_mm": NECK_PIVOT_MM, "offset_mm": DEVICE_OFFSET_MM}


def head_motion(rng, t_s):
    """Rigid head motion (device = R(angle) head + translation): angle (rad), translation."""
    from pipeline.demo.simulate import _head_motion

    return _head_motion(rng, t_s, True, HEAD_MOTION)


def simulate_pattern(pattern: str, model: dict, seed_seq) -> dict:
    """Truth and device data of one pattern sweep (the demo's ``simulate_sweep`` layout)."""
    from pipeline.dominance import dominance_targets
    from pipeline.demo.simulate import TIMING, _phone_durations, pattern_chain
    from pipeline.trajectory import hold_intervals, track

    rng = np.random.default_rng(seed_seq)
    phones = pattern_phones(pattern)
    rest0, rest1 = rng.uniform(0.3, 0.45, size=2)
    dur = np.concatenate([[rest0], _phone_durations(rng, ["C", "V"] * 4), [rest1]])
    labels = ["_"] + phones + ["_"]
    edges = np.concatenate([[0.0], np.cumsum(dur)])
    n = int(np.ceil(edges[-1] * FS_HZ))
    t_s = np.arange(n) / FS_HZ
    edges[-1] = n / FS_HZ
    hs, he = hold_intervals(edges[:-1], edges[1:], TIMING["hold_fraction"])
    chain = pattern_chain(pattern)
    params = {}
    for p in PARAMETERS:
        tgt = dominance_targets(chain, model[p]["I"], model[p]["D"])
        params[p] = track(t_s, hs, he, np.concatenate([[0.0], tgt, [0.0]]))
    head = coil_positions_mm(params, CALIBRATION, GEOMETRY)
    ang, trans = head_motion(rng, t_s)
    dev = rotate_mm(head, ang, trans) + NOISE_MM * rng.standard_normal(head.shape)
    drops = []
    if rng.random() < 0.2:  # a short dropout of one coil
        coil = int(rng.integers(0, head.shape[1]))
        length = int(rng.integers(5, 20))
        start = int(rng.integers(int(0.2 * FS_HZ), n - length - int(0.2 * FS_HZ)))
        dev[start:start + length, coil] = np.nan
        drops.append((coil, start, start + length))
    row = {"id": pattern, "kind": "pattern", "pattern": pattern, "study": "", "number": 0}
    return {"row": row, "t_s": t_s, "params": params, "headfixed_pos_mm": head,
            "head_angle_rad": ang, "head_translation_mm": trans, "device_pos_mm": dev,
            "phones": [(float(a), float(b), lab) for a, b, lab in
                       zip(edges[:-1], edges[1:], labels)], "dropouts": drops}


def write_speaker(folder, patterns=None, seed: int = 1414) -> dict:
    """Write the corpus (EST tracks, TextGrids, session.yaml, ground_truth.h5) into ``folder``."""
    from pathlib import Path

    import h5py
    import json
    import yaml

    from pipeline.atomic import write_text
    from pipeline.io.est import write_est_track
    from pipeline.demo.simulate import ground_truth_model, write_ground_truth, write_textgrid

    out = Path(folder)
    (out / "ema").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    doc = session_doc(patterns)
    model = ground_truth_model()
    sims = []
    names = [f"{c}_{a}" for c in COIL_NAMES for a in "xy"]
    for k, e in enumerate(doc["sweeps"]):
        sim = simulate_pattern(e["pattern"], model, np.random.SeedSequence([seed, k]))
        dev = sim["device_pos_mm"]
        vals = np.empty((dev.shape[0], 2 * dev.shape[1]))
        vals[:, 0::2] = -dev[..., 0] / 0.01  # MOCHA's x grows backwards, in 0.01 mm
        vals[:, 1::2] = dev[..., 1] / 0.01
        write_est_track(out / e["file"], sim["t_s"], vals, names, data_type="binary")
        write_textgrid(out / e["labels"], sim["phones"], sim["t_s"].shape[0] / FS_HZ)
        sims.append(sim)
    truth = out / "ground_truth.h5"
    write_ground_truth(truth, model, sims, {"seed": seed, "speaker": SPEAKER}, SPEAKER)
    with h5py.File(truth, "a") as f:  # the written file is complete; these describe it further
        f.attrs["calibration"] = json.dumps(CALIBRATION)
        f.attrs["geometry"] = json.dumps(GEOMETRY.as_dict())
        f.attrs["fs_hz"] = FS_HZ
    write_text(out / "session.yaml", yaml.safe_dump(doc, sort_keys=False))
    return {"speaker": SPEAKER, "n_sweeps": len(sims), "session": str(out / "session.yaml")}
