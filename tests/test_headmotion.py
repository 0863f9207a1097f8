"""Head-motion removal: exactness on the virtual speaker, noise, MOCHA, gaps, rigidity, errors."""

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from pipeline import headmotion as H
from pipeline.errors import DataError
from pipeline.demo.geometry import COILS
from pipeline.sweep import Sweep, read_status, read_sweep, write_sweep

ROOT = Path(__file__).resolve().parents[1]
REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
MOCHA = REAL / "ema" / "mocha_fsew0" / "fsew0_001.ema"
PATTERNS = ["p-a", "f-i", "k-u", "l-o"]
NO_ARTIC_FILTER = {"articulator_lowpass_hz": 1000.0}  # at or above Nyquist: no filter


def _corpus(tmp_path_factory, name, **cfg):
    """Write a small demo corpus, read it back through the AG100 reader: (sweeps, truth)."""
    from pipeline.io import read_session_sweep
    from pipeline.session import load_session
    from pipeline.demo.simulate import load_ground_truth, simulate_speaker

    demo = {"seed": 11, "noise_mm": 0.0, "quantisation_mm": 0.0, "dropouts": False,
            "head_motion": True, "video": False, "patterns": PATTERNS, **cfg}
    folder = tmp_path_factory.mktemp(name) / "demo"
    simulate_speaker(folder, "demo", demo)
    session = load_session(folder / "session.yaml")
    sweeps = {e["id"]: read_session_sweep(session, e) for e in session.doc["sweeps"]}
    return sweeps, load_ground_truth(folder / "ground_truth.h5")


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    return _corpus(tmp_path_factory, "clean")


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    return _corpus(tmp_path_factory, "noisy", noise_mm=0.08, quantisation_mm=0.25,
                   dropouts=True)


def _reference(sweeps, opts=None):
    return H.reference_from_sweeps([s for k, s in sweeps.items() if k.startswith("rest")], opts)


def _head8(sweep):
    return sweep.pos_mm[:, :8]


def test_reference_angle_from_rest_trials_is_exact(clean):
    sweeps, truth = clean
    ref = _reference(sweeps)
    nose = truth["sweeps"]["rest1"]["headfixed_pos_mm"][0, 0]
    exact = np.degrees(np.arctan2(-nose[1], -nose[0]))
    assert ref["method"] == "session_mean"
    assert ref["angle_deg"] == pytest.approx(exact, abs=0.01)
    assert ref["distance_mm"] == pytest.approx(np.hypot(*nose), abs=0.01)


def test_noise_free_transform_matches_truth_within_0p05mm(clean):
    """Head motion removed with the reference filter on and the articulator filter off:
    every coil of every sample (edges included) within 0.05 mm of the truth."""
    sweeps, truth = clean
    ref = _reference(sweeps)
    worst = 0.0
    for sid in PATTERNS:
        out, qc = H.correct_sweep(sweeps[sid], ref, NO_ARTIC_FILTER)
        err = np.abs(_head8(out) - truth["sweeps"][sid]["headfixed_pos_mm"])
        worst = max(worst, float(err.max()))
        assert out.valid.all() and qc["n_masked_rigidity"] == 0
        # the head really moved: a few degrees
        assert np.ptp(truth["sweeps"][sid]["head_motion"]["angle_deg"]) > 0.5
    assert worst < 0.05, worst


def test_noise_free_default_filters(clean):
    """With the default 20 Hz articulator filter the result equals the truth passed through
    the same filter within 0.05 mm: the correction itself adds nothing. (The filter alone
    takes up to ~0.7 mm off the fastest lip transitions of the virtual speaker.)"""
    sweeps, truth = clean
    ref = _reference(sweeps)
    for sid in PATTERNS:
        out, _ = H.correct_sweep(sweeps[sid], ref, {})
        t = truth["sweeps"][sid]["headfixed_pos_mm"]
        t_f = H.lowpass(t, 200.0, 20.0, 4)
        assert np.abs(_head8(out) - t_f).max() < 0.05
        assert np.abs(_head8(out) - t).max() < 1.0


def test_noisy_within_0p25mm_rms(noisy):
    sweeps, truth = noisy
    ref = _reference(sweeps)
    for sid in PATTERNS:
        out, qc = H.correct_sweep(sweeps[sid], ref, {})
        t = truth["sweeps"][sid]["headfixed_pos_mm"]
        v = out.valid[:, :8]
        d = (_head8(out) - t)[v]
        rms = float(np.sqrt(np.mean(np.sum(d * d, axis=-1) / 2)))
        assert rms < 0.25, (sid, rms)
        assert v.mean() > 0.99


def test_vectorised_transform_equals_per_sample_loop():
    rng = np.random.default_rng(3)
    pos = rng.normal(0, 30, (50, 8, 2))
    nose, inc = pos[:, 0] + [0, 40], pos[:, 1]
    out, phi = H.rigid_transform(pos, nose, inc, np.radians(-80.0))
    for i in range(50):
        v = inc[i] - nose[i]
        a = np.radians(-80.0) - np.arctan2(v[1], v[0])
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        np.testing.assert_allclose(out[i], (pos[i] - inc[i]) @ R.T, atol=1e-9)
    np.testing.assert_allclose(out[:, 1], 0.0, atol=1e-12)


def test_mocha_nose_reference_stable(real_dir):
    if not MOCHA.is_file():
        pytest.skip(f"MOCHA sample not found at {MOCHA}")
    est = pytest.importorskip("pipeline.io.est", reason="EST reader not available")
    sw = est.read_est_sweep(MOCHA)
    assert {"nose", "upper_incisor"} <= set(sw.roles)
    out, qc = H.correct_sweep(sw, None, {})
    nose = out.coil("nose")
    ok = out.valid[:, out.index("nose")]
    d = np.linalg.norm(nose[ok] - np.median(nose[ok], axis=0), axis=1)
    assert ok.mean() > 0.95
    assert np.mean(d <= 0.5) >= 0.99, np.percentile(d, [50, 99])
    assert qc["reference_angle_source"] == "sweep_mean"


def _toy_sweep(n=400, fs=200.0):
    t = np.arange(n) / fs
    pos = np.zeros((n, 4, 2))
    pos[:, 0] = [-4.0, 46.0]
    pos[:, 2, 0] = 10 + 3 * np.sin(2 * np.pi * 2 * t)
    pos[:, 2, 1] = -5 + 2 * np.cos(2 * np.pi * 1.5 * t)
    pos[:, 3] = [-40.0, -5.0]
    return Sweep(pos, ["a", "b", "c", "d"], ["nose", "upper_incisor", "upper_lip",
                                              "tongue_dorsum"], fs, name="toy")


def test_all_nan_reference_is_data_error():
    sw = _toy_sweep()
    sw.pos_mm[:, 1] = np.nan
    with pytest.raises(DataError, match="upper_incisor"):
        H.correct_sweep(Sweep(sw.pos_mm, sw.coil_names, sw.roles, sw.fs_hz, name="toy"))


def test_missing_role_is_data_error():
    sw = _toy_sweep()
    sw2 = Sweep(sw.pos_mm, sw.coil_names, ["other", "upper_incisor", "upper_lip",
                                           "tongue_dorsum"], sw.fs_hz, name="toy")
    with pytest.raises(DataError, match="'nose'"):
        H.correct_sweep(sw2)


def test_gap_filling_short_and_long():
    sw = _toy_sweep()
    truth = sw.pos_mm.copy()
    pos = sw.pos_mm.copy()
    pos[100:106, 2] = np.nan  # 30 ms: filled
    pos[200:240, 2] = np.nan  # 200 ms: left
    pos[300:304, 0] = np.nan  # reference gap, 20 ms: filled
    sw = Sweep(pos, sw.coil_names, sw.roles, sw.fs_hz, name="toy")
    out, qc = H.correct_sweep(sw, None, {"max_gap_s": 0.05, **NO_ARTIC_FILTER})
    assert qc["gaps_filled"] == 2 and qc["gap_samples_filled"] == 10
    assert qc["gaps_left"] == 1 and qc["gap_samples_left"] == 40
    assert qc["gaps_left_list"][0]["role"] == "upper_lip"
    assert qc["gaps_left_list"][0]["start_s"] == pytest.approx(1.0)
    assert not out.valid[200:240, 2].any() and np.isnan(out.pos_mm[200:240, 2]).all()
    assert out.valid[100:106, 2].all()
    np.testing.assert_allclose(out.pos_mm[100:106, 2], truth[100:106, 2], atol=0.02)
    np.testing.assert_allclose(out.pos_mm[300:304, 0], np.tile(truth[300, 0], (4, 1)), atol=1e-6)


def test_lowpass_filters_runs_separately():
    from scipy.signal import butter, sosfiltfilt

    rng = np.random.default_rng(0)
    x = rng.standard_normal((300, 3)).cumsum(axis=0)
    x[120:150, 1] = np.nan
    y = H.lowpass(x, 200.0, 20.0, 4)
    np.testing.assert_allclose(y[:120, 1], H.lowpass(x[:120, 1], 200.0, 20.0, 4), atol=1e-12)
    np.testing.assert_allclose(y[150:, 1], H.lowpass(x[150:, 1], 200.0, 20.0, 4), atol=1e-12)
    assert np.isnan(y[120:150, 1]).all()
    # away from the edges it is scipy's zero-phase Butterworth (only the padding differs)
    sos = butter(4, 20.0, fs=200.0, output="sos")
    np.testing.assert_allclose(y[40:-40, 0], sosfiltfilt(sos, x[:, 0])[40:-40], atol=1e-3)
    # a straight line passes unchanged, edges included
    line = np.linspace(0, 10, 200)[:, None]
    np.testing.assert_allclose(H.lowpass(line, 200.0, 5.0, 4), line, atol=0.005)


def test_gap_pchip_equals_scipy_pchip():
    """fill_gaps interpolates a gap as SciPy's PchipInterpolator through the same knots does,
    bit for bit: flat runs, extrema, knots missing nearby, two knots, gaps at the window ends."""
    from scipy.interpolate import PchipInterpolator

    rng = np.random.default_rng(11)
    for trial in range(300):
        n = 60
        y = np.round(rng.standard_normal((n, 1, 2)).cumsum(axis=0) * 4) / 4  # ties: m == 0
        if trial % 5 == 0:
            y[:, :, 1] = 1.5  # a flat axis
        miss = np.zeros(n, bool)
        a = int(rng.integers(1, n - 12))
        b = a + int(rng.integers(1, 10))
        miss[a:b] = True
        miss[rng.random(n) < 0.15] = True  # other holes among the knots
        miss[a - 1] = miss[b] = False
        if trial % 7 == 0:  # only one valid sample on the left
            miss[max(0, a - 9):a - 1] = True
        x = y.copy()
        x[miss] = np.nan
        out, rep = H.fill_gaps(x, 200.0, 1.0)
        lo, hi = max(0, a - 8), min(n, b + 8)
        at = np.flatnonzero(~miss[lo:hi]) + lo
        want = PchipInterpolator(at, y[at, 0, :], axis=0)(np.arange(a, b))
        assert (0, a, b) in rep["filled"]
        assert np.array_equal(out[a:b, 0], want), trial


def test_filter_kernel_equals_public_sosfilt(monkeypatch):
    """The compiled cascade called directly (when it passed its probe) gives what
    scipy.signal.sosfilt gives."""
    rng = np.random.default_rng(3)
    x = rng.standard_normal((400, 5)).cumsum(axis=0)
    fast = H.lowpass(x, 200.0, 5.0, 4)
    assert H._checked_kernel() is not None  # this SciPy's kernel passes the probe
    monkeypatch.setattr(H, "_sos_kernel", None)
    assert np.array_equal(fast, H.lowpass(x, 200.0, 5.0, 4))


def test_lowpass_in_filter_layout_equals_lowpass():
    """The head correction filters the articulators as (column, sample) rows: bit for bit what
    lowpass gives on (sample, column), short sweeps and both cut-offs included."""
    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 7, 30, 200, 757):
        x = rng.standard_normal((n, 6)).cumsum(axis=0)
        for cut in (5.0, 20.0, 150.0):
            got = H._lowpass_rows(np.ascontiguousarray(x.T), 200.0, cut, 4)
            assert np.array_equal(got.T, H.lowpass(x, 200.0, cut, 4)), (n, cut)
    x[3, 2] = np.nan
    assert H._lowpass_rows(np.ascontiguousarray(x.T), 200.0, 20.0, 4) is None


def test_finite_xy_equals_isfinite_all():
    from pipeline.sweep import finite_xy

    rng = np.random.default_rng(2)
    b = rng.random((60, 3))
    b[rng.random((60, 3)) < 0.2] = np.nan
    b[4, 1], b[9, 2] = np.inf, -np.inf
    for x in (b[:, 1:3], b[:, :2], b[::2, 1:], b[:, ::2], np.zeros((0, 2)), b[0, :2],
              b[:, 1:3].astype(np.float32), b.reshape(20, 3, 3)[:, :, :2]):
        assert np.array_equal(finite_xy(x), np.isfinite(x).all(axis=-1))


def test_step_length_test_equals_full_computation():
    """The spike and lost-coil tests compute a step's length only where it can pass the
    limit: the same answers as computing every length, at the limit, infinite and NaN too."""
    rng = np.random.default_rng(8)
    lim = 2.5
    dx = rng.standard_normal((400, 6)) * 2
    dy = rng.standard_normal((400, 6)) * 2
    dx[:20, 0], dy[:20, 0] = lim, 0.0
    dx[20:40, 0] = dy[20:40, 0] = lim / np.sqrt(2)
    dx[40:60, 0] = np.nextafter(lim, 0)
    dx[60, 1], dy[61, 1], dx[62, 1], dy[63, 1] = np.inf, -np.inf, np.nan, np.nan
    dx[64, 1] = 1e200
    with np.errstate(invalid="ignore", over="ignore"):
        h = np.hypot(dx, dy)
        q = np.sqrt(dx ** 2 + dy ** 2)
        assert np.array_equal(H._longer_than(dx, dy, lim, np.hypot), (h > lim) & np.isfinite(h))
        assert np.array_equal(H._longer_than(dx, dy, lim, H._step_sqrt, finite=False), q > lim)


def test_spike_medians_equal_nanmedian():
    """find_spikes takes NaN-free windows' medians from a sort: the same spikes as nanmedian."""
    rng = np.random.default_rng(4)
    x = rng.standard_normal((400, 4, 2)).cumsum(axis=0) * 0.5
    x[rng.random((400, 4)) < 0.05] = np.nan
    x[[50, 51, 200, 399], [0, 1, 2, 3]] += 9.0
    for thr in (0.5, 2.0, 5.0):
        got = H.find_spikes(x, thr)
        want = np.zeros(x.shape[:2], bool)
        pad = np.concatenate([np.repeat(x[:1], 2, 0), x, np.repeat(x[-1:], 2, 0)])
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(np.stack([pad[k:k + len(x)] for k in range(5)], -1), axis=-1)
            want = np.hypot(*np.moveaxis(x - med, -1, 0)) > thr
            step = np.nan_to_num(np.hypot(*np.moveaxis(np.diff(x, axis=0), -1, 0)))
        near = np.zeros_like(want)  # the candidates: a step of more than half the threshold
        near[1:] |= step > 0.5 * thr
        near[:-1] |= step > 0.5 * thr
        assert np.array_equal(got, want & near) and got.any()


def test_rigidity_masking_counts():
    sw = _toy_sweep()
    pos = sw.pos_mm.copy()
    pos[50:70, 0, 1] += 2.0  # a loose nose coil for 100 ms
    pos[250:253, 0, 1] += 0.5  # within tolerance
    sw = Sweep(pos, sw.coil_names, sw.roles, sw.fs_hz, name="toy")
    out, qc = H.correct_sweep(sw, None, {"rigidity_tolerance_mm": 1.0})
    assert qc["n_masked_rigidity"] == 20
    assert qc["rigidity_dev_max_mm"] == pytest.approx(np.hypot(4, 48) - np.hypot(4, 46), abs=1e-6)
    assert not out.valid[50:70].any() and out.valid[250:253].all()
    assert qc["rigidity_dev_mm"].shape == (400,)


def test_reference_without_sweeps_is_per_sweep():
    ref = H.reference_from_sweeps([])
    assert ref["method"] == H.PER_SWEEP and ref["angle_deg"] is None
    out, qc = H.correct_sweep(_toy_sweep(), ref)
    assert qc["reference_angle_source"] == "sweep_mean"
    # nose on the reference direction at its distance
    np.testing.assert_allclose(out.coil("nose")[10:-10], [[-4.0, 46.0]] * 380, atol=1e-9)


def _run_step(*args, step="headcorrect"):
    return subprocess.run([sys.executable, "-m", "pipeline", step, *map(str, args)],
                          cwd=ROOT, capture_output=True, text=True)


def _reference_step(*args):
    return _run_step(*args, step="reference-frame")


def test_step_rejects_all_nan_reference_and_passes_rejections_on(tmp_path):
    from pipeline.sweep import write_rejected

    sw = _toy_sweep()
    pos = sw.pos_mm.copy()
    pos[:, 0] = np.nan
    write_sweep(tmp_path / "bad.h5", Sweep(pos, sw.coil_names, sw.roles, 200.0, name="bad"),
                "ingest")
    write_sweep(tmp_path / "good.h5", sw, "ingest")
    write_rejected(tmp_path / "up.h5", "ingest", "ingest: truncated file", name="up")
    r = _reference_step("--inputs", tmp_path / "good.h5", tmp_path / "up.h5",
                  "--out", tmp_path / "ref.json")
    assert r.returncode == 0, r.stderr
    ref = json.loads((tmp_path / "ref.json").read_text())
    assert ref["method"] == "session_mean" and len(ref["skipped"]) == 1
    r = _reference_step("--inputs", "--out", tmp_path / "ref0.json")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "ref0.json").read_text())["method"] == H.PER_SWEEP

    for name in ("bad", "up", "good"):
        r = _run_step("--sweep-file", tmp_path / f"{name}.h5", "--reference",
                      tmp_path / "ref.json", "--out", tmp_path / f"hc_{name}.h5", "--qc",
                      tmp_path / f"hc_{name}.qc.json", "--options", "{}")
        assert r.returncode == 0, r.stderr
    st = read_status(tmp_path / "hc_bad.h5")
    assert st["status"] == "rejected" and "nose" in st["reason"]
    assert json.loads((tmp_path / "hc_bad.qc.json").read_text())["status"] == "rejected"
    assert read_status(tmp_path / "hc_up.h5")["reason"] == "ingest: truncated file"
    out, st = read_sweep(tmp_path / "hc_good.h5")
    assert st["status"] == "ok" and st["qc"]["n_masked_rigidity"] == 0
    assert st["qc"]["rigidity_dev_mm"].shape == (400,)
    assert out.attrs["frame"] == "head"
    qc = json.loads((tmp_path / "hc_good.qc.json").read_text())
    assert qc["status"] == "ok" and "rigidity_dev_p99_mm" in qc


def test_reference_from_raw_files_equals_reference_from_ingested_sweeps(tmp_path):
    """The workflow's reference step reads the rest trials' raw files itself (rule
    reference_frame); it must give the reference the ingested sweeps give."""
    from pipeline.demo.simulate import simulate_speaker

    folder = tmp_path / "demo"
    simulate_speaker(folder, "demo", {"seed": 5, "video": False, "patterns": ["p-a"]})
    sess = folder / "session.yaml"
    for sid in ("rest1", "rest2"):
        r = subprocess.run([sys.executable, "-m", "pipeline", "ingest", "--session", sess,
                            "--sweep", sid, "--out", tmp_path / f"{sid}.h5"],
                           cwd=ROOT, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    assert _reference_step("--inputs", tmp_path / "rest1.h5",
                     tmp_path / "rest2.h5", "--out", tmp_path / "a.json").returncode == 0
    r = _reference_step("--session", sess, "--sweeps", "rest1", "rest2",
                  "no-such-sweep", "--out", tmp_path / "b.json")
    assert r.returncode == 0, r.stderr
    a = json.loads((tmp_path / "a.json").read_text())
    b = json.loads((tmp_path / "b.json").read_text())
    assert b["method"] == a["method"] == "session_mean"
    assert b["angle_deg"] == a["angle_deg"] and b["distance_mm"] == a["distance_mm"]
    assert [s["sweep"] for s in b["skipped"]] == ["no-such-sweep"]
    assert str(sess) in b["info"]["inputs"]


@pytest.fixture(scope="module")
def plate(tmp_path_factory):
    return _corpus(tmp_path_factory, "plate", bite_plate=True)


def test_bite_plate_occlusal_plane_rotation(plate):
    """A bite-plate trial with plate coils gives the occlusal plane for the final rotation:
    the plate comes out along +x, and every coil of every sweep equals the truth turned by
    minus the plane's head-fixed angle (filters off for the articulators: within 0.05 mm)."""
    from pipeline.demo.simulate import OCCLUSAL_PLANE_DEG

    sweeps, truth = plate
    bp = sweeps["biteplate"]
    assert {"occlusal_front", "occlusal_back"} <= set(bp.roles)
    ref = H.reference_from_sweeps([bp], {"reference_angle": "bite_plate"})
    assert ref["method"] == "bite_plate_occlusal"
    assert truth["attrs"]["occlusal_plane_deg"] == OCCLUSAL_PLANE_DEG
    nose = truth["sweeps"]["rest1"]["headfixed_pos_mm"][0, 0]
    ref_head = np.degrees(np.arctan2(-nose[1], -nose[0]))  # nose -> incisor, head-fixed
    assert ref["occlusal_offset_deg"] == pytest.approx(OCCLUSAL_PLANE_DEG - ref_head, abs=0.01)
    assert ref["angle_deg"] == pytest.approx(ref_head - OCCLUSAL_PLANE_DEG, abs=0.01)

    out, _ = H.correct_sweep(bp, ref, NO_ARTIC_FILTER)
    f, b = out.pos_mm[:, bp.roles.index("occlusal_front")], out.pos_mm[:, bp.roles.index("occlusal_back")]
    w = f - b
    assert np.degrees(np.arctan2(w[:, 1], w[:, 0])) == pytest.approx(0.0, abs=0.02)

    a = np.radians(-OCCLUSAL_PLANE_DEG)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    for sid in PATTERNS:
        out, qc = H.correct_sweep(sweeps[sid], ref, NO_ARTIC_FILTER)
        expected = truth["sweeps"][sid]["headfixed_pos_mm"] @ rot.T
        assert np.abs(_head8(out) - expected).max() < 0.05
        # the plate's channels read zeros outside its trial: not taken for lost coils
        assert not [r for r in qc["repairs"] if r["role"].startswith("occlusal")]


def test_bite_plate_without_plate_coils_uses_mean_direction(plate):
    sweeps, _ = plate
    bp = sweeps["biteplate"]
    keep = [i for i, r in enumerate(bp.roles) if not r.startswith("occlusal")]
    bare = bp.copy(pos_mm=bp.pos_mm[:, keep], valid=bp.valid[:, keep],
                   roles=[bp.roles[i] for i in keep],
                   coil_names=[bp.coil_names[i] for i in keep])
    ref = H.reference_from_sweeps([bare], {"reference_angle": "bite_plate"})
    assert ref["method"] == "bite_plate" and "occlusal_offset_deg" not in ref
    assert "no coils with roles occlusal_front" in ref["note"]
