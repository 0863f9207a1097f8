"""The face model (displacers from data) and its renderer: regression, images, videos, steps."""

import json
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline import facemodel
from pipeline.demo import videosynth
from pipeline.animate import FaceRenderer, frame_count, render_video
from pipeline.cli import main
from pipeline.demo.geometry import COILS, coil_positions_mm
from pipeline.inventory import PARAMETERS
from pipeline.sweep import Sweep, write_rejected, write_sweep, write_stage_h5

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "resources" / "face_landmark.tflite"
IDX = {p: i for i, p in enumerate(PARAMETERS)}
#: the virtual speaker's mouth corners: x = centre -+ width / 2, width = 66 (1 - 0.4 LipW)
#: for LipW in [0, 1]: each corner moves 13.2 px inwards per unit LipW, not with jaw or lips
CORNER_PX_PER_LIPW = videosynth.NEUTRAL_WIDTH_PX * (1 - videosynth.NARROW_FACTOR) / 2


def random_values(n, seed=0, lipw=(0.0, 1.0)):
    rng = np.random.default_rng(seed)
    V = np.column_stack([rng.uniform(*lipw, n), rng.uniform(0, 1, n), rng.uniform(-1, 1, n),
                         rng.uniform(0, 1, n), rng.uniform(0, 1, n),
                         (rng.uniform(0, 1, n) > 0.8).astype(float)])
    return V


def midsagittal_set(n=400, seed=1):
    V = random_values(n, seed, lipw=(-1.0, 1.0))
    pos = coil_positions_mm({p: V[:, j] for j, p in enumerate(PARAMETERS)})
    return {"roles": list(COILS), "pos_mm": pos, "values": V, "nose_mm": pos[0, 0]}


@pytest.fixture(scope="module")
def net():
    from pipeline.facemesh import load_net
    from pipeline.steps.fetch_model import ensure_model

    try:
        return load_net(ensure_model(MODEL))
    except RuntimeError as e:
        pytest.skip(f"face-landmark model cannot be fetched: {e}")


@pytest.fixture(scope="module")
def virtual(net):
    """The virtual speaker's face drawn for 64 random parameter sets, tracked as the
    lip-width step does (net on every frame), and the face model fitted to it."""
    from pipeline.facemesh import track_frames

    V = random_values(64, seed=3)
    width = videosynth.ground_truth_width_px(V[:, IDX["LipW"]])
    opening = videosynth.aperture_px(V[:, IDX["LJawH"]], V[:, IDX["LipH"]])
    rng = np.random.default_rng(5)
    frames = []
    for w, o, j in zip(width, opening, 12.0 * V[:, IDX["LJawH"]]):
        noise = rng.normal(0.0, 2.0, (videosynth.FRAME_H_PX, videosynth.FRAME_W_PX, 3))
        frames.append(videosynth.render_frame(w, o, j, noise.astype(np.float32)))
    res = track_frames(frames, net=net, mesh_every=1)
    # independent poses, not a movement: each frame's own refinement, without the smoother
    # across neighbouring frames that a sweep's corners get
    sets = [{"landmarks_px": res["landmarks_px"], "corners_px": res["corners_frame_px"],
             "valid": res["confidence"] >= 0.2, "values": V}]
    model = {"frontal": facemodel.build_frontal(sets),
             "midsagittal": facemodel.build_midsagittal([midsagittal_set()]),
             "frontal_reason": "", "speaker": "virtual", "parameters": PARAMETERS}
    return {"model": model, "values": V, "track": res}


# ---------------------------------------------------------------------------------------------
# the regression


def test_regression_recovers_known_displacements_exactly():
    rng = np.random.default_rng(0)
    n, k = 200, 30
    neutral = rng.normal(0, 50, (k, 2))
    D = rng.normal(0, 5, (6, k, 2))
    V = random_values(n, seed=2, lipw=(-1, 1))
    Y = facemodel.apply_displacers(neutral, D, V) + rng.normal(0, 0.05, (n, k, 2))
    Y[:5] = np.nan  # frames without a mesh
    fit = facemodel.fit_displacers(Y, V)
    assert fit["estimable"].all()
    np.testing.assert_allclose(fit["neutral"], neutral, atol=0.05)
    np.testing.assert_allclose(fit["displacers"], D, atol=0.08)
    assert np.allclose(fit["residual_rms"], 0.05 * np.sqrt(2), rtol=0.2)
    assert (fit["n_frames"] == n - 5).all()


def test_a_parameter_that_never_varies_is_not_estimable():
    V = random_values(100, seed=4)
    V[:, IDX["LipW"]] = np.nan  # no video: no LipW
    Y = facemodel.apply_displacers(np.zeros((3, 2)), np.ones((6, 3, 2)), np.nan_to_num(V))
    fit = facemodel.fit_displacers(Y, V)
    assert not fit["estimable"][IDX["LipW"]] and fit["estimable"][1:].all()
    assert (fit["displacers"][IDX["LipW"]] == 0).all()
    np.testing.assert_allclose(fit["displacers"][1:], 1.0, atol=1e-9)


def test_displacers_on_the_virtual_speakers_video_within_half_a_pixel(virtual):
    """The virtual speaker draws its mouth corners at (centre -+ width / 2, MOUTH_CY): they
    move 13.2 px inwards per unit LipW, not at all with the other parameters or vertically."""
    f = virtual["model"]["frontal"]
    D = f["displacers_px"]
    for lm, sign in ((facemodel.CORNER_LEFT, 1.0), (facemodel.CORNER_RIGHT, -1.0)):
        want = np.zeros((6, 2))
        want[IDX["LipW"], 0] = sign * CORNER_PX_PER_LIPW
        err = np.abs(D[:, lm] - want)
        assert err[:, 0].max() <= 0.5, (lm, D[:, lm].round(2))
        assert err[:, 1].max() <= 0.5, (lm, D[:, lm].round(2))
    # the neutral corners: the face does not move, so the model's coordinates (the mean face
    # of the sweep) are the image's; their height within half a pixel of the drawn one
    half = videosynth.NEUTRAL_WIDTH_PX / 2
    truth = np.array([[videosynth.MOUTH_CX_PX - half, videosynth.MOUTH_CY_PX],
                      [videosynth.MOUTH_CX_PX + half, videosynth.MOUTH_CY_PX]])
    got = f["neutral_px"][[facemodel.CORNER_LEFT, facemodel.CORNER_RIGHT]]
    assert np.abs(got[:, 1] - truth[:, 1]).max() <= 0.5, got
    # along the mouth the model gives back the corners the lip-width step measured (their
    # own regression in image px, without alignment) within half a pixel; those sit 0.2-0.55
    # px to the right of the drawn corners on this face (a bias of the corner refinement,
    # whose own test allows 0.7 px), so against the drawing the bound is 1 px
    track, V = virtual["track"], virtual["values"]
    ok = track["confidence"] >= 0.2
    X = np.column_stack([np.ones(int(ok.sum())), V[ok]])
    measured = np.stack([np.linalg.lstsq(X, track["corners_frame_px"][ok, c], rcond=None)[0][0]
                         for c in (0, 1)])
    assert np.abs(got[:, 0] - measured[:, 0]).max() <= 0.5, (got, measured)
    assert np.abs(got[:, 0] - truth[:, 0]).max() <= 1.0, got
    # the forehead does not articulate; what it shows is the mesh's own deformation with the
    # mouth (0.4-0.8 px per parameter unit on this face), which the alignment cannot remove
    assert np.abs(D[:, 10]).max() < 1.0


def test_midsagittal_displacers_are_the_geometry():
    side = facemodel.build_midsagittal([midsagittal_set()])
    roles = side["roles"]
    D = side["displacers_mm"]
    tip = roles.index("tongue_tip")
    assert D[IDX["TongueTipH"], tip, 1] == pytest.approx(15.0, abs=0.05)
    ul = roles.index("upper_lip")
    assert D[IDX["LipH"], ul, 1] == pytest.approx(-3.0, abs=0.05)
    assert D[IDX["LipW"], ul, 0] == pytest.approx(2.5, abs=0.05)
    assert len(side["palate_mm"]) >= 2 and side["palate_mm"][-1].tolist() == [0.0, 0.0]


# ---------------------------------------------------------------------------------------------
# images


def mouth_opening_px(img, box):
    """Pixels of the dark mouth opening inside the frontal panel."""
    x0, y0, w, h = box
    roi = img[y0:y0 + h, x0:x0 + w].astype(int)
    dark = (np.abs(roi - np.array([48, 30, 62])).sum(axis=2) < 30)
    return int(dark.sum())


def lip_corner_distance_px(img, box):
    """Horizontal extent of the lip-coloured pixels (red well above green) in the panel."""
    x0, y0, w, h = box
    roi = img[y0:y0 + h, x0:x0 + w].astype(int)
    lip = (roi[..., 2] - roi[..., 1] > 45) & (roi[..., 2] > 80)
    xs = np.flatnonzero(lip.any(axis=0))
    return float(xs.max() - xs.min())


def frame_of(r, **kw):
    v = np.zeros(6)
    for k, x in kw.items():
        v[IDX[k]] = x
    return r.render(v).copy()


def test_mouth_opens_with_jaw_and_lip_opening(virtual):
    r = FaceRenderer(virtual["model"])
    jaw = [mouth_opening_px(frame_of(r, LJawH=a), r.front_box) for a in (0.0, 0.5, 1.0)]
    assert jaw[0] < jaw[1] < jaw[2], jaw
    # LipH: +1 is maximum closure, -1 maximum opening (seed 2.1)
    lips = [mouth_opening_px(frame_of(r, LJawH=0.5, LipH=a), r.front_box)
            for a in (1.0, 0.0, -1.0)]
    assert lips[0] < lips[1] < lips[2], lips


def test_lip_corners_spread_with_negative_lipw(virtual):
    r = FaceRenderer(virtual["model"])
    w = [lip_corner_distance_px(frame_of(r, LipW=a), r.front_box) for a in (1.0, 0.0, -1.0)]
    assert w[0] < w[1] < w[2], w


def test_video_decodes_with_the_frame_count_of_duration_times_fps(virtual, tmp_path):
    n = frame_count(1.2, 25.0)
    assert n == 30
    V = random_values(n, seed=9)
    out = tmp_path / "v.mp4"
    assert render_video(virtual["model"], V, out, fps=25.0) == n
    cap = cv2.VideoCapture(str(out))
    got = []
    while True:
        ok, fr = cap.read()
        if not ok:
            break
        got.append(fr.shape)
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(25.0)
    cap.release()
    assert len(got) == n and got[0] == (360, 640, 3)


# ---------------------------------------------------------------------------------------------
# the steps


def write_tracks(path, duration_s=1.2, rate=100.0, seed=0):
    t = np.arange(int(round(duration_s * rate))) / rate
    V = random_values(t.size, seed)
    rows = ["t_s," + ",".join(PARAMETERS)] + [",".join(f"{x:.5g}" for x in [ti, *v])
                                              for ti, v in zip(t, V)]
    path.write_text("\n".join(rows) + "\n")


def wav(path, seconds, sr=16000):
    import wave

    x = (3000 * np.sin(2 * np.pi * 220 * np.arange(int(seconds * sr)) / sr)).astype(np.int16)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sr)
        w.writeframes(x.tobytes())


def streams(path):
    from pipeline.animate import ffmpeg_exe

    r = subprocess.run([ffmpeg_exe(), "-hide_banner", "-i", str(path)], capture_output=True,
                       text=True)
    return [ln.strip() for ln in r.stderr.splitlines() if "Stream #" in ln]


def test_animate_step_from_tracks_with_audio(virtual, tmp_path):
    face = tmp_path / "face_model.h5"
    facemodel.save_face_model(face, virtual["model"])
    write_tracks(tmp_path / "tracks.csv", 1.2)
    wav(tmp_path / "a.wav", 1.2)
    out = tmp_path / "a.mp4"
    assert main(["animate", "--tracks", str(tmp_path / "tracks.csv"), "--face", str(face),
                 "--out", str(out), "--audio", str(tmp_path / "a.wav")]) == 0
    s = streams(out)
    assert any("Video: h264" in x and "640x360" in x for x in s), s
    assert any("Audio: aac" in x for x in s), s
    cap = cv2.VideoCapture(str(out))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 30


def test_animate_step_from_a_pho_with_the_dominance_model(virtual, tmp_path):
    from pipeline.fit import (db_from_model, fit_least_squares, model_from_fits,
                              problem_from_db, save_model)
    from pipeline.patterndb import save_pattern_db
    from tests.test_synth import PHO, model

    m = model()
    db = db_from_model(m.I, m.D, noise=0.005, seed=1)
    save_pattern_db(tmp_path / "db.h5", db)
    fits = [fit_least_squares(problem_from_db(db, p), starts=1) for p in PARAMETERS]
    save_model(tmp_path / "dom.h5", model_from_fits(fits, {"db_sha256": "x"}))
    (tmp_path / "in.pho").write_text(PHO)
    face = tmp_path / "face_model.h5"
    facemodel.save_face_model(face, virtual["model"])
    for kind in ("dominance", "pattern"):
        out = tmp_path / f"{kind}.mp4"
        assert main(["animate", "--input", str(tmp_path / "in.pho"), "--model", kind,
                     "--db", str(tmp_path / "db.h5"), "--dominance", str(tmp_path / "dom.h5"),
                     "--face", str(face), "--out", str(out)]) == 0
        cap = cv2.VideoCapture(str(out))
        n = 0
        while cap.read()[0]:
            n += 1
        # the chain lasts 810 ms: 20 frames at 25 fps
        assert n == frame_count(0.81, 25.0) == 20


def test_animate_step_refuses_bad_input(virtual, tmp_path, capsys):
    face = tmp_path / "face_model.h5"
    facemodel.save_face_model(face, virtual["model"])
    (tmp_path / "bad.csv").write_text("t_s,LipW\n0,0\n")
    assert main(["animate", "--tracks", str(tmp_path / "bad.csv"), "--face", str(face),
                 "--out", str(tmp_path / "x.mp4")]) == 2
    assert "LJawH" in capsys.readouterr().err


def speaker_without_video(tmp_path, n_sweeps=2):
    """Per-sweep files of a speaker whose sweeps have no video: parameters, head-corrected
    coils, and 'missing' lip-width records."""
    from pipeline.normalise import FORMAT

    files = {"parameters": [], "lipwidth": [], "headcorrect": []}
    for k in range(n_sweeps):
        s = midsagittal_set(300, seed=10 + k)
        fs = 200.0
        t = np.arange(len(s["pos_mm"])) / fs
        sw = Sweep(s["pos_mm"], list(COILS), list(COILS), fs, name=f"s{k}", speaker="nv")
        hp = tmp_path / "headcorrect" / f"s{k}.h5"
        write_sweep(hp, sw, "headcorrect")
        pp = tmp_path / "parameters" / f"s{k}.h5"
        data = {"t_s": t, **{p: s["values"][:, j] for j, p in enumerate(PARAMETERS)}}
        data["LipW"] = np.full(t.size, np.nan)
        write_stage_h5(pp, "parameters", data, name=f"s{k}", speaker="nv")
        lp = tmp_path / "lipwidth" / f"s{k}.h5"
        write_rejected(lp, "lipwidth", "lipwidth: no video listed", name=f"s{k}",
                       speaker="nv", status="missing")
        for key, p in (("parameters", pp), ("lipwidth", lp), ("headcorrect", hp)):
            files[key].append(str(p))
    # an identity normalisation: the test's raw values are already normalised
    norm = {"format": FORMAT, "parameters": {p: {"usable": True, "raw_at": {"-1": -1.0,
                                                                            "0": 0.0, "1": 1.0}}
                                             for p in PARAMETERS}}
    (tmp_path / "normalisation.json").write_text(json.dumps(norm))
    return files


def test_speaker_without_video_gets_the_side_view_only(tmp_path):
    files = speaker_without_video(tmp_path)
    out = tmp_path / "face_model.h5"
    assert main(["face-model", "--speaker", "nv", "--parameters", *files["parameters"],
                 "--lipwidth", *files["lipwidth"], "--headcorrect", *files["headcorrect"],
                 "--normalisation", str(tmp_path / "normalisation.json"),
                 "--out", str(out)]) == 0
    m = facemodel.load_face_model(out)
    assert m["frontal"] is None and "no sweep with face-mesh landmarks" in m["frontal_reason"]
    side = m["midsagittal"]
    assert side is not None and not side["estimable"][IDX["LipW"]]
    tip = side["roles"].index("tongue_tip")
    assert side["displacers_mm"][IDX["TongueTipH"], tip, 1] == pytest.approx(15.0, abs=0.1)
    r = FaceRenderer(m)
    assert r.side_box == (0, 0, 640, 360)  # the whole frame
    img = frame_of(r, LJawH=1.0)
    assert mouth_opening_px(img, (0, 0, 640, 360)) == 0  # no frontal face, open as it is
    assert (img != img[0, 0]).any(axis=2).sum() > 2000  # but the side view is
    write_tracks(tmp_path / "t.csv", 0.4)
    assert main(["animate", "--tracks", str(tmp_path / "t.csv"), "--face", str(out),
                 "--out", str(tmp_path / "nv.mp4")]) == 0


@pytest.mark.skipif(shutil.which("chromium") is None and shutil.which("chromium-browser") is None,
                    reason="no Chromium on this machine to check that a browser plays the video")
def test_a_browser_plays_the_video(virtual, tmp_path):
    render_video(virtual["model"], random_values(10, seed=1), tmp_path / "v.mp4")
    page = tmp_path / "p.html"
    page.write_text(
        '<html><body><div id="r">pending</div><video id="v" src="v.mp4" muted></video><script>'
        'var v=document.getElementById("v"),r=document.getElementById("r");'
        'v.addEventListener("loadeddata",function(){r.textContent="ok "+v.videoWidth;});'
        'v.addEventListener("error",function(){r.textContent="error "+v.error.code;});'
        "</script></body></html>")
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    res = subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu",
                          "--allow-file-access-from-files", "--virtual-time-budget=8000",
                          "--dump-dom", page.as_uri()], capture_output=True, text=True,
                         timeout=120)
    assert '<div id="r">ok 640</div>' in res.stdout, res.stdout[-500:]


def test_face_demo_step_renders_phrases_and_a_sweep(virtual, tmp_path):
    from pipeline.fit import (db_from_model, fit_least_squares, model_from_fits,
                              problem_from_db, save_model)
    from pipeline.patterndb import save_pattern_db
    from tests.test_synth import model

    m = model()
    db = db_from_model(m.I, m.D, noise=0.005, seed=1)
    save_pattern_db(tmp_path / "db.h5", db)
    fits = [fit_least_squares(problem_from_db(db, p), starts=1) for p in PARAMETERS]
    save_model(tmp_path / "dom.h5", model_from_fits(fits, {"db_sha256": "x"}))
    face = tmp_path / "face_model.h5"
    facemodel.save_face_model(face, virtual["model"])
    files = speaker_without_video(tmp_path, n_sweeps=1)  # parameters and a normalisation
    write_stage_h5(tmp_path / "seg.h5", "segments",
                   {"start_s": np.array([0.0, 0.3, 0.4, 0.55, 0.65]),
                    "end_s": np.array([0.3, 0.4, 0.55, 0.65, 0.9]),
                    "phone": ["_", "m", "a", "m", "a"]}, {"pattern": "p-a"}, name="s0")
    out = tmp_path / "face" / "face_demo.json"
    opts = {"face": {"fps": 25, "size": [320, 180],
                     "phrases": [{"name": "ma", "pho": "_ 100\nm 80\na 200\n_ 100"}]},
            "synthesis": {"hold_fraction": 0.6}}
    assert main(["face-demo", "--speaker", "nv", "--face", str(face), "--db",
                 str(tmp_path / "db.h5"), "--dominance", str(tmp_path / "dom.h5"),
                 "--normalisation", str(tmp_path / "normalisation.json"), "--sweep", "s0",
                 "--segments", str(tmp_path / "seg.h5"), "--parameters",
                 files["parameters"][0], "--out", str(out),
                 "--options", json.dumps(opts)]) == 0
    man = json.loads(out.read_text())
    assert man["phrases"][0]["n_frames"] == 12
    assert set(man["phrases"][0]["videos"]) == {"dominance", "pattern"}
    cmp = man["compare"]
    assert cmp["n_frames"] == frame_count(0.9, 25.0) and cmp["phones"] == "_ m a m a"
    assert set(cmp["videos"]) == {"dominance", "pattern", "measured-tracks"}
    assert cmp["notes"] == ["no video recorded for this sweep"]
    for v in list(cmp["videos"].values()) + list(man["phrases"][0]["videos"].values()):
        cap = cv2.VideoCapture(str(out.parent / v))
        assert cap.read()[0] and cap.get(cv2.CAP_PROP_FRAME_WIDTH) == 320
    assert man["render"]["frames"] == 2 * 12 + 3 * cmp["n_frames"]
    # and the report's section shows them
    from pipeline.reporting.face_report import _videos_html

    (tmp_path / "rep" / "face" / "nv").mkdir(parents=True)
    shutil.copy(out, tmp_path / "rep" / "face" / "nv" / "face_demo.json")
    html = _videos_html(tmp_path / "rep", "nv")
    assert html.count("<video") == 5 and 'src="face/nv/s0.dominance.mp4"' in html


def test_report_section_gives_the_residuals(virtual, tmp_path):
    from pipeline.reporting.face_report import face_section_html, residual_summary

    (tmp_path / "d" / "v").mkdir(parents=True)
    facemodel.save_face_model(tmp_path / "d" / "v" / "face_model.h5", virtual["model"])
    html = face_section_html(tmp_path / "d", tmp_path / "r", "v")
    assert "residual over the 468 landmarks" in html and "tongue_tip" in html
    assert "data:image/png;base64" in html and "face_demo.json missing" in html
    summ = residual_summary(virtual["model"])
    assert 0 < summ["frontal"]["median_px"] < 2.0
    # the jaw rotates: its x swing is what six straight lines miss (about 0.1 mm)
    assert summ["midsagittal"]["tongue_tip"]["residual_mm"] < 0.3
    assert "face_model.h5 missing" in face_section_html(tmp_path / "d", tmp_path / "r", "x")
