"""The sweep viewer: its data files from fixture per-sweep outputs, the decimation rule, and
the page driven in headless Chromium from file:// (pixel checks, keyboard, load time)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from test_qa import ROLES8, make_corpus

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "check_viewer_chromium.py"


def _chromium():
    return next((shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome")
                 if shutil.which(b)), None)


def write_session(root: Path, sweeps: list[str], spk: str = "demo") -> Path:
    """A session.yaml beside the fixture's videos (raw/<spk>/<sweep>.avi where there is one)."""
    import yaml

    folder = root / "raw" / spk
    folder.mkdir(parents=True, exist_ok=True)
    doc = {"speaker": spk, "format": "ag100", "sample_rate_hz": 200.0,
           "channels": {str(i + 1): r for i, r in enumerate(ROLES8)},
           "video": {"fps": 25.0, "offset_s": 0.0}, "sweeps": []}
    for k, s in enumerate(sweeps):
        e = {"id": s, "pattern": s.rsplit("_", 1)[-1], "study": "FIX", "number": k % 99 + 1}
        if (folder / f"{s}.avi").is_file():
            e["video"] = f"{s}.avi"
        doc["sweeps"].append(e)
    path = folder / "session.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    """The viewer of the fixture corpus (p-a, t-i with video; f-u rejected at segments; k-o
    without video), written by the CLI step."""
    from pipeline.cli import main

    root = tmp_path_factory.mktemp("viewer")
    rows, _ = make_corpus(root)
    session = write_session(root, [r["sweep"] for r in rows])
    out = root / "reports" / "viewer" / "demo"
    assert main(["viewer", "--session", str(session), "--derived", str(root / "derived"),
                 "--out", str(out), "--threads", "2"]) == 0
    return root, rows, out


def _doc(out: Path, sweep: str) -> dict:
    text = (out / "data" / f"{sweep}.js").read_text(encoding="utf-8")
    m = re.fullmatch(r"MassyViewer\.receive\((\"[^\"]+\"),(.*)\);\n", text, re.S)
    assert m, text[:200]
    assert json.loads(m.group(1)) == sweep
    return json.loads(m.group(2))


def _index(out: Path) -> dict:
    page = (out / "index.html").read_text(encoding="utf-8")
    m = re.search(r"window\.MASSY_VIEWER_INDEX = (.*?);</script>", page)
    return json.loads(m.group(1))


def test_files_and_index(viewer):
    root, rows, out = viewer
    assert {p.name for p in out.iterdir()} == {"index.html", "data"}
    assert sorted(p.name for p in (out / "data").iterdir()) == sorted(
        [f"{r['sweep']}.js" for r in rows] + ["sources.json"])
    idx = _index(out)
    assert idx["speaker"] == "demo" and [e["name"] for e in idx["sweeps"]] == [
        r["sweep"] for r in rows]
    by = {e["pattern"]: e for e in idx["sweeps"]}
    assert by["f-u"]["status"] == "rejected" and by["f-u"]["stage"] == "segments"
    assert "fixture rejection" in by["f-u"]["reason"]
    assert by["k-o"]["status"] == "ok" and by["k-o"]["lipwidth"] and not by["k-o"]["video"]
    assert by["p-a"]["video"] and by["p-a"]["duration_s"] == pytest.approx(3.0, abs=0.01)
    assert idx["pattern_order"] == ["p-a", "t-i", "k-o", "f-u"]  # the inventory's order
    # only scripts and images load: nothing a file:// page may not do
    page = (out / "index.html").read_text()
    assert "fetch(" not in page and "XMLHttpRequest" not in page
    assert "function drawCoils" in page and "<link" not in page  # script and style inline
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page, re.I)


def test_sweep_data(viewer):
    from pipeline.sweep import read_stage_h5, read_sweep

    root, rows, out = viewer
    d = root / "derived" / "demo"
    sw = next(r["sweep"] for r in rows if r["pattern"] == "p-a")
    doc = _doc(out, sw)
    sweep, _ = read_sweep(d / "headcorrect" / f"{sw}.h5")
    ema = doc["ema"]
    # 200 Hz of noisy coils: no decimation would stay within 0.05 mm, every sample kept
    assert ema["factor"] == 1 and ema["n"] == sweep.n_samples
    assert [c["role"] for c in ema["coils"]] == sweep.roles
    assert np.allclose(ema["x_mm"][3], sweep.pos_mm[:, 3, 0], atol=0.006)
    assert np.allclose(ema["y_mm"][7], sweep.pos_mm[:, 7, 1], atol=0.006)
    par = doc["parameters"]
    assert par["names"] == ["LipW", "LJawH", "LipH", "TongueTipH", "TongueBackH", "LLipR"]
    p, _ = read_stage_h5(d / "parameters" / f"{sw}.h5")
    assert np.allclose(par["values"][2], p["LipH"], atol=1e-3)
    assert doc["rigidity"]["tolerance_mm"] == 1.0 and len(doc["rigidity"]["dev_mm"]) == ema["n"]
    assert len(doc["segments"]) == 10 and doc["segments"][1]["kind"] == "C"
    assert len(doc["targets"]) == 8 and set(doc["targets"][0]["time_s"]) == set(par["names"])
    v = doc["video"]
    lw, _ = read_stage_h5(d / "lipwidth" / f"{sw}.h5")
    assert v["n"] == 75 and v["first_frame"] == 0 and len(v["corners"]) == 75
    assert v["frame_t_s"][10] == pytest.approx(lw["frame_t_s"][10])
    # the corners in the atlas cell: scaled and shifted from the frame's pixels
    x0, y0 = v["box_px"][:2]
    scale = v["cell"][0] / v["box_px"][2]
    assert np.allclose(v["corners"][20], ((lw["corners_px"][20] - [x0, y0]) * scale).ravel(),
                       atol=0.06)
    assert v["atlas"].startswith("data:image/jpeg;base64,") and v["atlas_bytes"] < 120_000
    import base64

    import cv2

    img = cv2.imdecode(np.frombuffer(base64.b64decode(v["atlas"].split(",", 1)[1]), np.uint8),
                       cv2.IMREAD_COLOR)
    rows_ = -(-v["n"] // v["cols"])
    assert img.shape[:2] == (rows_ * v["cell"][1], v["cols"] * v["cell"][0])


def test_rejected_and_videoless_sweeps(viewer):
    root, rows, out = viewer
    rej = _doc(out, next(r["sweep"] for r in rows if r["pattern"] == "f-u"))
    assert rej["status"] == "rejected" and rej["stage"] == "segments"
    assert rej["ema"] is not None and rej["segments"] == [] and rej["targets"] == []
    assert rej["video"] is not None  # its video is still shown
    nov = _doc(out, next(r["sweep"] for r in rows if r["pattern"] == "k-o"))
    assert nov["video"] is None and any("no video" in n for n in nov["notes"])
    assert nov["ema"]["n"] == 600 and len(nov["targets"]) == 8


def test_only_changed_sweeps_are_rebuilt(viewer, tmp_path):
    import os

    from pipeline.reporting.viewer import write_viewer

    root, rows, _ = viewer
    d = root / "derived" / "demo"
    out = tmp_path / "viewer"
    sheet = [{**r, "kind": "pattern"} for r in rows]
    args = (out, "demo", d, sheet, {"fps": 25.0, "offset_s": 0.0})
    assert write_viewer(*args, code_version="v1")["n_rebuilt"] == 4
    first = {p.name: p.read_bytes() for p in (out / "data").glob("*.js")}
    assert write_viewer(*args, code_version="v1")["n_rebuilt"] == 0
    t = d / "segments" / f"{rows[1]['sweep']}.h5"
    st = t.stat()
    os.utime(t, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # as if its job re-ran
    assert write_viewer(*args, code_version="v1")["n_rebuilt"] == 1
    assert {p.name: p.read_bytes() for p in (out / "data").glob("*.js")} == first
    assert write_viewer(*args, code_version="v2")["n_rebuilt"] == 4  # new code: all again
    s = write_viewer(out, "demo", d, sheet[:2], {"fps": 25.0, "offset_s": 0.0},
                     code_version="v2")
    assert s["n_sweeps"] == 2 and s["n_rebuilt"] == 0
    assert sorted(p.name for p in (out / "data").glob("*.js")) == sorted(
        f"{r['sweep']}.js" for r in rows[:2])
    assert len(_index(out)["sweeps"]) == 2


def test_decimation_keeps_what_is_drawn():
    from pipeline.reporting.viewer import decimation_factor, interpolation_error

    fs = 1000.0
    t = np.arange(3000) / fs
    smooth = 10 * np.sin(2 * np.pi * 2 * t)  # a 2 Hz movement of 10 mm
    k = decimation_factor([(smooth, 0.05)], fs)
    assert k == 10  # the 100 Hz floor, and still within 0.05 mm
    assert interpolation_error(smooth, k) <= 0.05
    noisy = smooth + np.random.default_rng(0).normal(0, 0.1, t.size)
    assert decimation_factor([(noisy, 0.05)], fs) == 1
    gap = smooth.copy()
    gap[1001:1003] = np.nan  # a gap between two kept samples would vanish
    assert interpolation_error(gap, 5) == np.inf
    assert decimation_factor([(gap, 0.05)], fs) == 1
    assert decimation_factor([(smooth, 0.05)], 200.0) == 2


def test_mouth_box_and_atlas():
    from pipeline.reporting.viewer import atlas_layout, frame_atlas, mouth_box

    c = np.array([[[70.0, 100.0], [110.0, 100.0]]] * 5)
    c[2] = np.nan
    x0, y0, w, h = mouth_box(c, 180, 144)
    assert w == 96 and h == 72 and x0 == 42 and y0 == 64
    assert mouth_box(np.full((3, 2, 2), np.nan), 180, 144) == (0, 0, 180, 144)
    assert atlas_layout(75, 96, 72) == 8
    frames = [np.full((144, 180, 3), k * 10, np.uint8) for k in range(5)]
    jpg, cols, cw, ch, scale = frame_atlas(frames, (0, 0, 180, 144), cell_w_max=90)
    assert (cw, ch, scale) == (90, 72, 0.5) and cols == 2


def test_report_links_the_viewer(viewer):
    from pipeline.reporting.report import speaker_section

    root, _, _ = viewer
    html, _ = speaker_section(root / "derived", root / "reports", "demo", qa_thumbs=False)
    assert 'href="viewer/demo/index.html"' in html
    html, _ = speaker_section(root / "derived", root / "elsewhere", "demo", qa_thumbs=False)
    assert "viewer/" not in html


def _run_browser(page: Path, tmp_path: Path) -> dict:
    if _chromium() is None:
        pytest.skip("chromium not installed (apt-get install chromium)")
    proc = subprocess.run([sys.executable, str(SCRIPT), str(page), "--screenshot",
                           str(tmp_path / "viewer.png")], capture_output=True, text=True,
                          timeout=180)
    assert proc.returncode in (0, 2), proc.stdout + proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.slow
def test_viewer_in_headless_chromium(viewer, tmp_path):
    """From file://: no console errors; choosing a sweep and the arrow keys change the coil
    canvas and the video frame; space plays and pauses; a rejected sweep shows its reason."""
    _, rows, out = viewer
    res = _run_browser(out / "index.html", tmp_path)
    assert res["pass"], json.dumps(res, indent=1)
    assert res["console_errors"] == [] and res["cursor_steps"] == 31
    assert res["rejected_sweep"] == next(r["sweep"] for r in rows if r["pattern"] == "f-u")
    assert "fixture rejection" in res["rejected_banner"]
    assert res["frames"][0] != res["frames"][1]
    import cv2

    img = cv2.imread(str(tmp_path / "viewer.png"))
    assert img is not None and (img < 200).mean() > 0.02  # drawn, not a blank page


@pytest.mark.slow
def test_135_sweep_speaker_opens_under_2_s(tmp_path):
    """A speaker with one sweep per pattern: the page holds the index only, so it opens in
    under 2 s however many sweeps there are (on a machine where a blank local page opens
    within 0.25 s; scaled by the blank page's time on a busier one, both reported)."""
    from pipeline.inventory import PATTERN_IDS
    from pipeline.reporting.viewer import write_viewer
    from pipeline.reporting.viewer import STAGES

    rows, _ = make_corpus(tmp_path, patterns=("p-a", "f-u"))
    d = tmp_path / "derived" / "demo"
    sheet = []
    for k, pat in enumerate(PATTERN_IDS):
        src = rows[1 if pat == "f-u" else 0]
        name = f"demo_{k + 1:03d}_{pat}"
        if name != src["sweep"]:
            for st in STAGES:  # the fixture's sweep under every pattern's name
                shutil.copyfile(d / st / f"{src['sweep']}.h5", d / st / f"{name}.h5")
        sheet.append({"sweep": name, "pattern": pat, "kind": "pattern",
                      "video": src["video"] if k % 27 == 0 else ""})
    out = tmp_path / "reports" / "viewer" / "demo"
    summary = write_viewer(out, "demo", d, sheet, {"fps": 25.0, "offset_s": 0.0}, threads=2)
    assert summary["n_sweeps"] == 135 and summary["n_rejected"] == 1
    res = _run_browser(out / "index.html", tmp_path)
    assert res["n_sweeps"] == 135
    # every sweep is the same recording here: choosing another one draws the same coils
    failed = [k for k, ok in res["checks"].items() if not ok and not k.startswith("sweep_choice")]
    assert not failed, json.dumps(res, indent=1)
    assert res["open_ms"] < res["limit_ms"] and res["limit_ms"] >= 2000
