"""QA figure per pattern on fixture files written to the stage contracts.

``make_corpus`` is also used by tests/test_report.py: it writes a small derived/ tree with
every per-sweep output, the aggregates and a few rejections, as the stages would.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.inventory import (CONSONANT_IDS, PARAMETERS, VISEME_IDS, VOWEL_IDS, split_pattern)

FS = 200.0
FPS = 25.0
ROLES8 = ["nose", "upper_incisor", "upper_lip", "lower_lip", "jaw", "tongue_tip",
          "tongue_blade", "tongue_dorsum"]


def _true_model(seed=3):
    rng = np.random.default_rng(seed)
    I = {p: rng.uniform(0.1, 0.9, len(VISEME_IDS)) for p in PARAMETERS}
    D = {p: rng.uniform(0.2, 1.0, len(VISEME_IDS)) for p in PARAMETERS}
    return I, D


def _targets_of(pattern, I, D):
    from pipeline.dominance import dominance_targets

    c, v = split_pattern(pattern)
    chain = np.array([VISEME_IDS.index(c), VISEME_IDS.index(v)] * 4)
    return {p: dominance_targets(chain, I[p], D[p]) for p in PARAMETERS}  # (8,)


def write_sweep_outputs(root: Path, spk: str, sweep: str, pattern: str, I, D, rng,
                        video=True, reject_at: str | None = None, lip_missing=False):
    """All per-sweep outputs of one CVCVCVCV sweep; ``reject_at`` rejects from that stage on."""
    from pipeline.sweep import Sweep, write_rejected, write_stage_h5, write_sweep

    d = root / "derived" / spk
    stages = ["ingest", "headcorrect", "lipwidth", "segments", "parameters", "targets"]
    rej_from = stages.index(reject_at) if reject_at else len(stages)
    reason = f"{reject_at}: fixture rejection of {sweep}"
    for i, st in enumerate(stages):
        if i >= rej_from:
            write_rejected(d / st / f"{sweep}.h5", st, reason, name=sweep, speaker=spk)
    n = int(3.0 * FS)
    t = np.arange(n) / FS
    tv = _targets_of(pattern, I, D)
    seg_t = 0.5 + 0.15 * np.arange(9)  # 8 segments of 150 ms after 0.5 s of rest
    mids = (seg_t[:-1] + seg_t[1:]) / 2
    tracks = {}
    for p in PARAMETERS:
        x = np.interp(t, np.r_[0, 0.45, mids, 1.75, 3.0], np.r_[0, 0, tv[p], 0, 0])
        tracks[p] = x
    pos = np.zeros((n, 8, 2))
    pos[:, 0] = [8.0, 45.0]  # nose root
    pos[:, 1] = [0.0, 0.0]
    pos[:, 2, 0] = 10 + 2 * tracks["LipW"]
    pos[:, 2, 1] = 8 - 3 * tracks["LipH"]
    pos[:, 3, 0] = 9 + 2 * tracks["LipW"] - 3 * tracks["LLipR"]
    pos[:, 3, 1] = -12 - 10 * tracks["LJawH"] + 3 * tracks["LipH"]
    pos[:, 4] = np.c_[-2 - tracks["LJawH"], -15 - 10 * tracks["LJawH"]]
    pos[:, 5] = np.c_[-8 + 0 * t, -10 + 8 * tracks["TongueTipH"] - 9 * tracks["LJawH"]]
    pos[:, 6] = np.c_[-22 + 0 * t, -8 + 5 * tracks["TongueTipH"]]
    pos[:, 7] = np.c_[-38 + 0 * t, -12 + 9 * tracks["TongueBackH"] - 6 * tracks["LJawH"]]
    pos += rng.normal(0, 0.08, pos.shape)
    sw = Sweep(pos_mm=pos, coil_names=[f"ch{i + 1}" for i in range(8)], roles=ROLES8, fs_hz=FS,
               name=sweep, speaker=spk)
    if rej_from > 0:
        write_sweep(d / "ingest" / f"{sweep}.h5", sw, "ingest")
    if rej_from > 1:
        dev = rng.normal(0, 0.2, n)
        dev[300:310] = 1.5
        write_sweep(d / "headcorrect" / f"{sweep}.h5", sw, "headcorrect",
                    qc={"rigidity_dev_mm": dev, "rigidity_tolerance_mm": 1.0, "n_masked": 10})
    vid = root / "raw" / spk / f"{sweep}.avi"
    ft = np.arange(int(3.0 * FPS)) / FPS
    width = 60 - 12 * np.interp(ft, t, tracks["LipW"])
    if rej_from > 2:
        if lip_missing or not video:
            write_rejected(d / "lipwidth" / f"{sweep}.h5", "lipwidth", "lipwidth: no video",
                           name=sweep, speaker=spk, status="missing")
        else:
            import cv2

            vid.parent.mkdir(parents=True, exist_ok=True)
            wr = cv2.VideoWriter(str(vid), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (180, 144))
            corners = np.zeros((len(ft), 2, 2))
            for k, w in enumerate(width):
                img = np.full((144, 180, 3), 200, np.uint8)
                cx, cy = 90, 100
                cv2.ellipse(img, (cx, cy), (int(w / 2), 8), 0, 0, 360, (60, 40, 160), -1)
                cv2.putText(img, str(k), (5, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
                wr.write(img)
                corners[k] = [[cx - w / 2, cy], [cx + w / 2, cy]]
            wr.release()
            write_stage_h5(d / "lipwidth" / f"{sweep}.h5", "lipwidth", {
                "frame_t_s": ft, "width_px": width, "width_raw_px": width + rng.normal(0, .5, len(ft)),
                "confidence": np.ones(len(ft)), "corners_px": corners,
                "valid": np.ones(len(ft), bool)},
                attrs={"method": "mesh", "fps": FPS, "offset_s": 0.0, "neutral_width_px": 60.0,
                       "offset_check": {"lag_frames": 0}, "warnings": []}, name=sweep, speaker=spk)
    c, v = split_pattern(pattern)
    from pipeline.inventory import CONSONANTS, VOWELS

    phones = [CONSONANTS[c][1][0], VOWELS[v][1]] * 4
    if rej_from > 3:
        starts = np.r_[0.0, seg_t[:-1], seg_t[-1]]
        ends = np.r_[seg_t[0], seg_t[1:], 3.0]
        write_stage_h5(d / "segments" / f"{sweep}.h5", "segments", {
            "start_s": starts, "end_s": ends, "phone": ["_"] + phones + ["_"],
            "viseme": ["pause"] + [c, v] * 4 + ["pause"], "kind": ["pause"] + ["C", "V"] * 4 + ["pause"],
            "syllable": np.r_[0, np.repeat([1, 2, 3, 4], 2), 0]},
            attrs={"source": "textgrid", "pattern": pattern}, name=sweep, speaker=spk)
    raw = {p: 10 * tracks[p] - 5 for p in PARAMETERS}  # raw units: affine of the normalised
    raw["LipW"] = np.interp(t, ft, width)
    if rej_from > 4:
        ds = {"t_s": t}
        for p in PARAMETERS:
            ds[p] = raw[p]
            ds[f"valid_{p}"] = np.ones(n, bool)
        write_stage_h5(d / "parameters" / f"{sweep}.h5", "parameters", ds,
                       attrs={"calibration": {}}, name=sweep, speaker=spk)
    if rej_from > 5:
        ds = {"role": ["C", "V"] * 4, "viseme": [c, v] * 4, "phone": phones,
              "seg_start_s": seg_t[:-1], "seg_end_s": seg_t[1:]}
        for p in PARAMETERS:
            tt = mids + rng.normal(0, 0.005, 8)
            ds[f"time_{p}"] = tt
            ds[f"value_{p}"] = np.interp(tt, t, raw[p])
        write_stage_h5(d / "targets" / f"{sweep}.h5", "targets", ds,
                       attrs={"pattern": pattern, "syllable": 3}, name=sweep, speaker=spk)
    return vid if (video and not lip_missing and rej_from > 2) else None


def write_normalisation(path: Path):
    """In the normalise stage's format (pipeline/normalise.py): anchors ``raw_at``."""
    par = {p: {"param": p, "raw_at": {"0": -5.0, "1": 5.0}, "usable": True, "neutral": float("nan")}
           for p in PARAMETERS}
    for p in ("LipH",):
        par[p]["raw_at"] = {"-1": -15.0, "0": -5.0, "1": 5.0}
    par["LipW"] = {"param": "LipW", "raw_at": {"-1": 72.0, "0": 60.0, "1": 48.0}, "usable": True,
                   "neutral": 60.0}
    doc = {"format": "massy-normalisation", "format_version": 1, "parameters": par}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc))


def make_corpus(root: Path, spk="demo", patterns=("p-a", "t-i", "f-u", "k-o"), truth=False):
    """A small derived/ tree: per-sweep outputs of ``patterns`` (f-u rejected at segments,
    k-o without lip width), normalisation, pattern DB, both models, evaluation."""
    from pipeline.atomic import write_json
    from pipeline.patterndb import SHAPE, PatternDB, save_pattern_db

    rng = np.random.default_rng(1)
    I, D = _true_model()
    d = root / "derived" / spk
    rows = []
    present = np.zeros(SHAPE, bool)
    P_CV = {p: np.full(SHAPE, np.nan) for p in PARAMETERS}
    P_VC = {p: np.full(SHAPE, np.nan) for p in PARAMETERS}
    holes = {}
    for k, pat in enumerate(patterns):
        sweep = f"{spk}_{k + 1:03d}_{pat}"
        rej = "segments" if pat == "f-u" else None
        vid = write_sweep_outputs(root, spk, sweep, pat, I, D, rng, reject_at=rej,
                                  lip_missing=(pat == "k-o"))
        rows.append({"sweep": sweep, "pattern": pat, "video": str(vid) if vid else ""})
        c, v = split_pattern(pat)
        ci, vi = CONSONANT_IDS.index(c), VOWEL_IDS.index(v)
        if rej:
            holes[pat] = "rejected at segments"
            continue
        present[ci, vi] = True
        tv = _targets_of(pat, I, D)
        for p in PARAMETERS:
            P_CV[p][ci, vi] = tv[p][4] + rng.normal(0, 0.01)
            P_VC[p][ci, vi] = tv[p][5] + rng.normal(0, 0.01)
    write_normalisation(d / "normalisation.json")
    db = PatternDB(speaker=spk, P_CV=P_CV, P_VC=P_VC, present=present, holes=holes)
    save_pattern_db(d / "pattern_db.h5", db)
    from pipeline.fit import DominanceModel, save_model

    for name, noise in (("dominance", 0.0), ("dominance_seed", 0.05)):
        mI = {p: I[p] + rng.normal(0, noise, len(I[p])) for p in PARAMETERS}
        mD = {p: np.clip(D[p] + rng.normal(0, noise, len(D[p])), 0, 1) for p in PARAMETERS}
        fits = {p: {"param": p, "sse": 0.01, "rmse": 0.02, "method": name,
                    "identifiable": (mD[p] > 0.3).tolist()} for p in PARAMETERS}
        save_model(d / "models" / f"{name}.h5", DominanceModel(I=mI, D=mD, fits=fits,
                                                               meta={"speaker": spk}),
                   json_path=d / "models" / f"{name}.json")
    import pandas as pd

    ev = pd.DataFrame([{"param": p, "model": m, "scheme": "kfold5", "rmse": 0.05 + 0.01 * j}
                       for p in PARAMETERS for j, m in enumerate(("pattern", "dominance", "seed", "baseline"))])
    ev.to_csv(d / "evaluation.csv", index=False)
    write_json(d / "evaluation.json", {"rows": ev.to_dict(orient="records")})
    fig = root / "reports" / "figures" / spk / "evaluation.png"
    fig.parent.mkdir(parents=True, exist_ok=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f, a = plt.subplots(figsize=(4, 3))
    a.bar(range(4), [1, 2, 3, 4])
    f.savefig(fig)
    plt.close(f)
    return rows, (I, D)


def qa_args(root: Path, spk: str, rows: list, pattern: str):
    d = root / "derived" / spk
    sel = [r for r in rows if r["pattern"] == pattern]
    args = ["qa", "--pattern", pattern]
    for st in ("headcorrect", "parameters", "segments", "targets", "lipwidth"):
        args += [f"--{st}"] + [str(d / st / f"{r['sweep']}.h5") for r in sel]
    args += ["--normalisation", str(d / "normalisation.json"), "--video"]
    args += [r["video"] for r in sel]
    return args


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    root = tmp_path_factory.mktemp("qa")
    rows, truth = make_corpus(root)
    return root, rows


def _png_size(path):
    import struct

    with open(path, "rb") as fh:
        head = fh.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def test_qa_plot_of_a_good_pattern(corpus):
    from pipeline.cli import main

    root, rows = corpus
    out = root / "reports" / "qa" / "demo" / "p-a.png"
    assert main(qa_args(root, "demo", rows, "p-a") + ["--out", str(out)]) == 0
    w, h = _png_size(out)
    assert (w, h) == (1600, 1000)
    assert out.stat().st_size > 50_000  # something was drawn


def test_qa_summary_uses_normalisation_and_thumbnails(corpus):
    from pipeline.reporting.qa import load_normalisation_doc, load_sweep_qa, render_pattern_qa

    root, rows = corpus
    d = root / "derived" / "demo"
    r = next(r for r in rows if r["pattern"] == "t-i")
    q = load_sweep_qa(r["sweep"], video=r["video"],
                      **{st: d / st / f"{r['sweep']}.h5" for st in
                         ("headcorrect", "parameters", "segments", "targets", "lipwidth")})
    assert q.usable
    norm = load_normalisation_doc(d / "normalisation.json")
    s = render_pattern_qa("t-i", [q], norm, root / "ti.png")
    assert s["usable"] and s["sweep"] == r["sweep"]
    assert not any("raw" in n for n in s["notes"]), s["notes"]
    assert not any("thumbnails" in n for n in s["notes"]), s["notes"]


def test_qa_of_rejected_pattern_says_why(corpus):
    from pipeline.reporting.qa import load_sweep_qa, render_pattern_qa, _status_text

    root, rows = corpus
    d = root / "derived" / "demo"
    r = next(r for r in rows if r["pattern"] == "f-u")
    q = load_sweep_qa(r["sweep"], **{st: d / st / f"{r['sweep']}.h5" for st in
                                     ("headcorrect", "parameters", "segments", "targets", "lipwidth")})
    assert not q.usable
    probs = q.problems()
    assert len(probs) == 1 and probs[0].startswith("segments: rejected")  # passed-on ones folded
    s = render_pattern_qa("f-u", [q], None, root / "fu.png")
    assert not s["usable"]
    assert "NO USABLE SWEEP" in _status_text("f-u", [q], None, [], [])
    assert _png_size(root / "fu.png") == (1600, 1000)


def test_qa_with_everything_missing(tmp_path):
    from pipeline.cli import main

    out = tmp_path / "x.png"
    args = ["qa", "--pattern", "s-y", "--headcorrect", str(tmp_path / "nope.h5"),
            "--parameters", "--segments", "--targets", "--lipwidth", "--normalisation",
            str(tmp_path / "nonorm.json"), "--video", "", "--out", str(out)]
    assert main(args) == 0
    assert _png_size(out) == (1600, 1000)


def test_two_sweeps_first_valid_drawn_and_other_listed(corpus):
    from pipeline.reporting.qa import choose_sweep, load_sweep_qa, _status_text

    root, rows = corpus
    d = root / "derived" / "demo"
    bad = next(r for r in rows if r["pattern"] == "f-u")
    good = next(r for r in rows if r["pattern"] == "p-a")
    qs = [load_sweep_qa(r["sweep"], **{st: d / st / f"{r['sweep']}.h5" for st in
                                       ("headcorrect", "parameters", "segments", "targets",
                                        "lipwidth")}) for r in (bad, good)]
    assert choose_sweep(qs) == 1
    text = _status_text("p-a", qs, 1, [], [])
    assert bad["sweep"] in text and good["sweep"] in text and "* " + good["sweep"] in text


def test_rigidity_deviation_recomputed_without_qc():
    from pipeline.reporting.qa import rigidity_deviation_mm
    from pipeline.sweep import Sweep

    n = 100
    pos = np.zeros((n, 2, 2))
    pos[:, 0, 1] = 40.0
    pos[60:, 0, 1] = 41.5  # nose 1.5 mm further from the incisor: a loose coil
    s = Sweep(pos_mm=pos, coil_names=["a", "b"], roles=["nose", "upper_incisor"], fs_hz=100.0)
    t, dev, masked, tol = rigidity_deviation_mm(s, {})
    assert tol == 1.0 and not masked.any()
    assert np.allclose(dev[:60], 0.0, atol=1e-9) and np.allclose(dev[60:], 1.5)


def test_frame_index_uses_fps_and_offset():
    from pipeline.reporting.qa import frame_index

    assert list(frame_index([0.1, 0.5, 1.02], 25.0, 0.1)) == [0, 10, 23]


def test_every_panel_of_the_pattern_figure_is_drawn(corpus):
    import cv2

    from pipeline.reporting.qa import LAYOUT_PX, load_normalisation_doc, load_sweep_qa, render_pattern_qa

    root, rows = corpus
    d = root / "derived" / "demo"
    r = next(r for r in rows if r["pattern"] == "p-a")
    q = load_sweep_qa(r["sweep"], video=r["video"], **{
        st: d / st / f"{r['sweep']}.h5" for st in
        ("headcorrect", "parameters", "segments", "targets", "lipwidth")})
    out = root / "panels.png"
    render_pattern_qa("p-a", [q], load_normalisation_doc(d / "normalisation.json"), out)
    img = cv2.imread(str(out))
    for name, (x, y, w, h) in LAYOUT_PX.items():
        assert img[y:y + h, x:x + w].std() > 5, name
    # the segment colours (C orange) are in the parameter panels
    x, y, w, h = LAYOUT_PX["parameters"]
    orange = np.array([162, 208, 253])  # BGR of KIND_COLOURS["C"], nearly opaque
    assert (np.abs(img[y:y + h, x:x + w].astype(int) - orange).max(axis=2) < 20).sum() > 1000


def test_lipwidth_qa_figure_has_the_track_and_the_thumbnails(corpus, tmp_path):
    import cv2

    from pipeline.sweep import read_stage_h5
    from pipeline.reporting import lipwidth_qa

    root, rows = corpus
    d = root / "derived" / "demo"
    r = next(r for r in rows if r["pattern"] == "p-a")
    lw, _ = read_stage_h5(d / "lipwidth" / f"{r['sweep']}.h5")
    tg, _ = read_stage_h5(d / "targets" / f"{r['sweep']}.h5")
    targets = lipwidth_qa.target_times(tg)
    t = np.asarray(lw["frame_t_s"])
    idx = [int(np.argmin(np.abs(t - tt))) for tt, _ in targets]
    frames = lipwidth_qa._frames_at(r["video"], idx)
    thumbs = [(lipwidth_qa.thumbnail(frames[i], lw["corners_px"][i]), lab)
              for (_, lab), i in zip(targets, idx)]
    assert len(thumbs) == 8
    out = tmp_path / "lip.png"
    lipwidth_qa.render(r["sweep"], lw, "", tg, "", targets, thumbs, out)
    img = cv2.imread(str(out))[:, :, ::-1]
    th, tw = thumbs[0][0].shape[:2]
    assert img.shape[1] >= 10 + 8 * tw
    top = lipwidth_qa.THUMB_TOP_PX
    assert np.array_equal(img[top:top + th, 10:10 + tw], thumbs[0][0])
    # no lip width: still a figure that says so
    lipwidth_qa.render(r["sweep"], None, "rejected: no video", None, "", [], [], out)
    assert cv2.imread(str(out)).shape[:2] == (lipwidth_qa.HEIGHT_PX, lipwidth_qa.MIN_WIDTH_PX)


def test_qa_thumbnail_is_the_figure_scaled_down(corpus, tmp_path):
    """--thumbnail writes a 240 px JPEG of the same figure (the report's gallery uses it)."""
    import cv2

    from pipeline.cli import main

    root, rows = corpus
    out, thumb = tmp_path / "p-a.png", tmp_path / "p-a.thumb.jpg"
    assert main(qa_args(root, "demo", rows, "p-a") + ["--out", str(out),
                                                       "--thumbnail", str(thumb)]) == 0
    big = cv2.imread(str(out), cv2.IMREAD_COLOR)
    small = cv2.imread(str(thumb), cv2.IMREAD_COLOR)
    assert small.shape == (150, 240, 3)
    ref = cv2.resize(big, (240, 150), interpolation=cv2.INTER_AREA)
    assert np.abs(small.astype(int) - ref.astype(int)).mean() < 4  # JPEG at quality 90
