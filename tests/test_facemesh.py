"""Lip-corner tracker on the real GRID clips: detection rate, jitter, and the stretch test."""

from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from pipeline.video import decode_frames  # noqa: E402
from pipeline import facemesh, lipwidth  # noqa: E402
from pipeline.demo import videosynth  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
GRID = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "video" / "grid"
MODEL = ROOT / "resources" / "face_landmark.tflite"


@pytest.fixture(scope="module")
def net():
    from pipeline.steps.fetch_model import ensure_model

    try:
        path = ensure_model(MODEL)
    except RuntimeError as e:
        pytest.skip(f"face-landmark model cannot be fetched: {e}")
    return facemesh.load_net(path)


def _clips():
    if not GRID.is_dir():
        pytest.skip(f"GRID clips not found at {GRID} (only present in the lab workspace)")
    clips = sorted(GRID.glob("*.mpg"))
    if not clips:
        pytest.skip(f"no .mpg clips in {GRID}")
    return clips


def _frames(path):
    return decode_frames(path)[0]


@pytest.fixture(scope="module")
def tracked(net):
    return {p.name: (facemesh.track_frames(_frames(p), net), len(_frames(p))) for p in _clips()}


@pytest.mark.real
def test_face_and_corners_found_in_98_percent(tracked):
    assert len(tracked) == 6
    for name, (res, n) in tracked.items():
        assert n == 75, name
        found = np.isfinite(res["corners_px"]).all(axis=(1, 2))
        assert found.mean() >= 0.98, (name, found.mean())
        assert res["method"] == "mesh", name
        assert np.median(res["confidence"]) > 0.5, name


@pytest.mark.real
def test_width_jitter_on_still_stretches(tracked):
    for name, (res, _) in tracked.items():
        w = lipwidth.corner_width_px(res["corners_px"])
        cm = res["corners_mesh_px"]
        wm = lipwidth.corner_width_px(cm)
        ap = res["aperture_px"]
        # still: the mesh sees neither the width nor the opening change by more than 0.5 px
        still = (np.abs(np.diff(wm)) < 0.5) & (np.abs(np.diff(ap)) < 0.5)
        assert still.sum() >= 10, name
        jitter = np.abs(np.diff(w))[still]
        assert np.sqrt(np.mean(jitter ** 2)) < 1.5, (name, jitter.max())
        assert np.median(np.abs(np.diff(w))) < 1.0, name


def _width(frame, net):
    res = facemesh.measure_image(frame, net)
    return float(lipwidth.corner_width_px(res["corners_px"][-1:])[0]), res["corners_px"][-1]


@pytest.mark.real
@pytest.mark.parametrize("factor", [0.9, 0.95, 1.05, 1.1])
def test_stretched_mouth_measured_within_2_percent(net, factor):
    for clip in _clips():
        frame = _frames(clip)[0]
        w0, c0 = _width(frame, net)
        half = w0 / 2
        # uniform stretch over the whole mouth (corners included), fading out well beyond it
        st = videosynth.stretch_region(frame, c0.mean(0), factor, 1.25 * half * max(factor, 1),
                                       2.2 * half, 0.6 * half, 1.3 * half)
        w1, _ = _width(st, net)
        assert abs(w1 / w0 / factor - 1) <= 0.02, (clip.name, factor, w1 / w0)


@pytest.mark.real
def test_mesh_alone_under_reports_the_stretch(net):
    """Why the refinement exists: the mesh's own corners move about half as much."""
    frame = _frames(_clips()[0])[0]
    r0 = facemesh.measure_image(frame, net)
    c0 = r0["corners_px"][-1]
    half = lipwidth.corner_width_px(r0["corners_px"][-1:])[0] / 2
    st = videosynth.stretch_region(frame, c0.mean(0), 1.1, 1.4 * half, 2.2 * half, 0.6 * half,
                                   1.3 * half)
    r1 = facemesh.measure_image(st, net)
    mesh_ratio = (lipwidth.corner_width_px(r1["corners_mesh_px"][-1:])[0]
                  / lipwidth.corner_width_px(r0["corners_mesh_px"][-1:])[0])
    assert mesh_ratio < 1.085


@pytest.mark.real
def test_colour_fallback_finds_the_mouth(tracked):
    for clip in _clips():
        frames = _frames(clip)
        res = facemesh.track_frames(frames[::5], None, method="auto")
        assert res["method"] == "colour"
        found = np.isfinite(res["corners_px"]).all(axis=(1, 2))
        assert found.mean() >= 0.9
        mesh = tracked[clip.name][0]["corners_px"][::5]
        err = np.linalg.norm(res["corners_px"] - mesh, axis=2)
        # a fallback: within about a quarter of the mouth width, not sub-pixel
        assert np.nanmedian(err) < 12.0, clip.name
        assert np.all(res["confidence"][found] <= 0.6)


def test_refine_corners_on_a_drawn_mouth():
    """A dark lens between two sharp corners on skin: the refinement finds its tips."""
    img = np.full((120, 160), 170, np.float32)
    x_l, x_r, y = 50.3, 109.6, 60.0
    u = np.linspace(-1, 1, 60)
    top = np.stack([(x_l + x_r) / 2 + u * (x_r - x_l) / 2, y - 2.5 * (1 - u ** 2) ** 0.5], 1)
    poly = np.concatenate([top, top[::-1] * [1, -1] + [0, 2 * y]])
    cv2.fillPoly(img, [np.round(poly * 16).astype(np.int32)], 60, cv2.LINE_AA, shift=4)
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    c, conf = facemesh.refine_corners(img, (x_l + 3, y + 1), (x_r - 4, y - 1))
    assert conf > 0.5
    assert abs(c[0, 0] - x_l) < 0.7 and abs(c[1, 0] - x_r) < 0.7, c


def test_refine_corners_keeps_rough_corners_without_contrast():
    img = np.full((100, 100), 128, np.uint8)
    c, conf = facemesh.refine_corners(img, (30, 50), (70, 50))
    assert conf == 0.0
    np.testing.assert_allclose(c, [[30, 50], [70, 50]])


def test_no_face_gives_nan_corners(net):
    frames = [np.full((288, 360, 3), 200, np.uint8)] * 3
    res = facemesh.track_frames(frames, net)
    assert not np.isfinite(res["corners_px"]).any()
    assert res["method"] == ""


@pytest.mark.parametrize("factor", [0.9, 0.95, 1.05, 1.1])
def test_stretched_astronaut_smile_within_2_percent(net, factor):
    """The same stretch test on an open smile (teeth bright, corners dark, deep dimples)."""
    skdata = pytest.importorskip("skimage.data")
    frame = cv2.cvtColor(skdata.astronaut(), cv2.COLOR_RGB2BGR)
    w0, c0 = _width(frame, net)
    half = w0 / 2
    st = videosynth.stretch_region(frame, c0.mean(0), factor, 1.25 * half * max(factor, 1),
                                   2.2 * half, 0.6 * half, 1.3 * half)
    w1, _ = _width(st, net)
    assert abs(w1 / w0 / factor - 1) <= 0.02, (factor, w1 / w0)


def test_face_lost_and_found_again(net):
    """Blank frames in the middle: no corners there, the face is found again after them."""
    frames = [videosynth.render_frame(60.0 + (i % 5), 4.0, 2.0) for i in range(30)]
    for i in (12, 13, 14):
        frames[i] = np.full_like(frames[i], 128)
    res = facemesh.track_frames(frames, net)
    found = np.isfinite(res["corners_px"]).all(axis=(1, 2))
    assert not found[12:15].any()
    assert found[:12].all() and found[15:].all()
    assert res["presence"][12:15].max() < facemesh.PRESENCE_MIN
    w = lipwidth.corner_width_px(res["corners_px"])
    truth = 60.0 + np.arange(30) % 5
    assert np.nanmedian(np.abs(w - truth)) < 1.0
