"""Lip width throughput on one core at 360x288: ``python benchmarks/bench_lipwidth.py``.

Frames are the real GRID clips (../shared/data/real/video/grid) when present, else a demo video.
Measures, single-threaded, frames per second of
- the bare model forward pass (cv2.dnn, the baseline: the cost nothing can avoid),
- the landmark tracker's per-frame cost (crop, forward pass, corner refinement),
- the colour fallback,
- writing the virtual speaker's demo video (goal >= 300 frames/s),
and prints each with its ratio to the baseline. Goal: tracker >= 200 frames/s/core.
Decoding is outside the timed loops (the same for every method).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.video import decode_frames  # noqa: E402
from pipeline import facemesh, videosynth  # noqa: E402
from pipeline.steps.fetch_model import ensure_model  # noqa: E402

GRID = ROOT.parent / "shared" / "data" / "real" / "video" / "grid"


def frames_of(path):
    return decode_frames(path)[0]


def best_rate(fn, n_frames, repeats):
    """Frames per CPU second of this process (one thread: per core), best of ``repeats`` runs;
    CPU time, not wall time, so that other jobs on the machine do not count against it."""
    best = 0.0
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = max(best, n_frames / max(time.process_time() - t0, 1e-9))
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--model", type=Path, default=ROOT / "resources" / "face_landmark.tflite")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    net = facemesh.load_net(ensure_model(args.model))

    clips = sorted(GRID.glob("*.mpg")) if GRID.is_dir() else []
    if clips:
        clips_frames = [frames_of(p) for p in clips]
        source = f"{len(clips)} GRID clips"
    else:
        t = np.arange(150) / 25.0
        with tempfile.TemporaryDirectory() as tmp:
            videosynth.write_demo_video(Path(tmp) / "d.avi", t, np.sin(t),
                                        0.5 + 0.5 * np.sin(2 * t), np.sin(3 * t))
            clips_frames = [frames_of(Path(tmp) / "d.avi")]
        source = "a demo video"
    n = sum(len(f) for f in clips_frames)
    h, w = clips_frames[0][0].shape[:2]
    print(f"{n} frames of {w}x{h} from {source}, 1 thread, CPU time, best of {args.repeats}")

    # baseline: forward pass alone, on crops from a tracked run
    tracked = [facemesh.track_frames(f, net) for f in clips_frames]
    blobs = []
    for fr_list in clips_frames:
        res = facemesh.track_frames(fr_list[:1], net)
        c = res["corners_mesh_px"][0]
        roi = (float(c[:, 0].mean()), float(c[:, 1].mean()) - 0.25 * w / 3, w / 2.0)
        for fr in fr_list:
            m = facemesh.crop_matrix(*roi)
            crop = cv2.warpAffine(cv2.cvtColor(fr, cv2.COLOR_BGR2RGB), m, (192, 192))
            blobs.append(crop.astype(np.float32).transpose(2, 0, 1)[None] / 255.0)

    def forward_only():
        for b in blobs:
            net.setInput(b)
            net.forward(["conv2d_21", "conv2d_31"])

    def tracker():
        for f in clips_frames:
            facemesh.track_frames(f, net)

    def tracker_first_frames():
        for f in clips_frames:
            facemesh.track_frames(f[:1], net)

    def colour():
        for f, tr in zip(clips_frames, tracked):
            c = tr["corners_mesh_px"][0]
            wd = float(np.hypot(*(c[1] - c[0])))
            box = (c[0, 0] - wd, c[0, 1] - 2.4 * wd, 3 * wd, 3 * wd)
            for fr in f:
                facemesh.colour_corners(fr, box)

    base = best_rate(forward_only, n, args.repeats)
    trk = best_rate(tracker, n, args.repeats)
    # per-frame cost: a whole clip minus its first frame (face detection, crop settling)
    first = len(clips_frames) / best_rate(tracker_first_frames, len(clips_frames), args.repeats)
    per_frame = (n / trk - first) / (n - len(clips_frames))
    trk_pf = 1.0 / per_frame
    col = best_rate(colour, n, args.repeats)
    nd = 250
    t = np.arange(nd) / 25.0
    with tempfile.TemporaryDirectory() as tmp:
        videosynth.base_face()  # cached face, once per process as in the simulator
        syn = best_rate(lambda: videosynth.write_demo_video(
            Path(tmp) / "d.avi", t, np.sin(t), 0.5 + 0.5 * np.sin(2 * t), np.sin(3 * t)),
            nd, args.repeats)

    print(f"{'what':38s} {'frames/s/core':>14s} {'x baseline':>10s}  goal")
    print(f"{'model forward pass only (baseline)':38s} {base:14.0f} {1.0:10.2f}")
    print(f"{'tracker per frame (crop+mesh+refine)':38s} {trk_pf:14.0f} {trk_pf / base:10.2f}"
          f"  >= 200  {'met' if trk_pf >= 200 else 'NOT met'}")
    print(f"{'tracker, whole clips (with detection)':38s} {trk:14.0f} {trk / base:10.2f}")
    print(f"{'colour fallback':38s} {col:14.0f} {col / base:10.2f}")
    print(f"{'demo video writing (videosynth)':38s} {syn:14.0f} {syn / base:10.2f}  >= 300"
          f"  {'met' if syn >= 300 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
