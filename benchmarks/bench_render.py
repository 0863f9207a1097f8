"""Face rendering speed: frames per second on one core at 640x360 (goal >= 100).

    python benchmarks/bench_render.py [--face derived/demo/face_model.h5] [--frames 500]

Draws ``--frames`` frames of random parameter values with the face model (frontal mesh and
midsagittal view; then the side view alone, as for a speaker without video), OpenCV on one
thread, and counts this process's CPU time (``time.process_time``: the figure is per core
whatever else the machine runs). Then writes them as H.264 through ffmpeg (one encoder thread)
and reports the encoder's CPU time (its child-process rusage) and the wall time of the whole.
Baseline in the same run: the mesh fill alone as the renderer does it (one ``cv2.fillPoly``
per shade level) against the straightforward way (one ``cv2.fillConvexPoly`` per triangle).

Without ``--face`` (or when the file is absent) a model is fitted first from 40 frames of the
virtual speaker's video, tracked like the lip-width step does (needs the face-mesh model).
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

GOAL_FPS = 100.0


def virtual_face_model():
    from pipeline import facemodel
    from pipeline.demo import videosynth
    from pipeline.facemesh import load_net, track_frames
    from pipeline.steps.fetch_model import ensure_model

    net = load_net(ensure_model(Path(__file__).resolve().parents[1] / "resources"
                                / "face_landmark.tflite"))
    rng = np.random.default_rng(0)
    V = np.column_stack([rng.uniform(-1, 1, 40), rng.uniform(0, 1, 40), rng.uniform(-1, 1, 40),
                         rng.uniform(0, 1, (40, 3))])
    frames = [videosynth.render_frame(videosynth.ground_truth_width_px(v[0]),
                                      videosynth.aperture_px(v[1], v[2]), 12.0 * v[1])
              for v in V]
    res = track_frames(frames, net=net, mesh_every=1)
    from pipeline.demo.geometry import COILS, coil_positions_mm
    from pipeline.inventory import PARAMETERS

    pos = coil_positions_mm({p: V[:, j] for j, p in enumerate(PARAMETERS)})
    return {"frontal": facemodel.build_frontal([{"landmarks_px": res["landmarks_px"],
                                                 "corners_px": res["corners_px"],
                                                 "valid": res["confidence"] > 0.2,
                                                 "values": V}]),
            "midsagittal": facemodel.build_midsagittal([{"roles": list(COILS), "pos_mm": pos,
                                                         "values": V, "nose_mm": pos[0, 0]}]),
            "frontal_reason": "", "speaker": "virtual", "parameters": PARAMETERS}


def cpu_fps(fn, values) -> float:
    t = time.process_time()
    for v in values:
        fn(v)
    return len(values) / (time.process_time() - t)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--face", type=Path, default=None, help="a face_model.h5")
    ap.add_argument("--frames", type=int, default=500)
    a = ap.parse_args(argv)
    import cv2

    cv2.setNumThreads(1)
    from pipeline.animate import FaceRenderer, write_video
    from pipeline.facemodel import load_face_model

    if a.face is not None and a.face.is_file():
        model, source = load_face_model(a.face), str(a.face)
    else:
        model, source = virtual_face_model(), "the virtual speaker's video (40 frames)"
    rng = np.random.default_rng(1)
    V = np.column_stack([rng.uniform(-1, 1, a.frames), rng.uniform(0, 1, a.frames),
                         rng.uniform(-1, 1, a.frames), rng.uniform(0, 1, (a.frames, 3))])
    r = FaceRenderer(model, (640, 360))
    buf = np.empty((360, 640, 3), np.uint8)
    r.render(V[0], buf)  # warm up
    print(f"face model: {source}; {len(model['frontal']['triangles'])} triangles; "
          f"{a.frames} frames at 640x360, OpenCV threads {cv2.getNumThreads()}")
    full = cpu_fps(lambda v: r.render(v, buf), V)
    side_only = FaceRenderer({**model, "frontal": None}, (640, 360))
    side = cpu_fps(lambda v: side_only.render(v, buf), V)

    # the mesh fill alone, as the renderer does it (one fillPoly per shade level) and the
    # straightforward way (one fillConvexPoly per triangle), with the same shades
    tri = np.asarray(model["frontal"]["triangles"])
    levels = rng.integers(0, 24, len(tri))
    groups = [np.flatnonzero(levels == k) for k in range(24)]

    def grouped(v):
        np.copyto(buf, r.base)
        T = r.frontal_points(v)[tri].astype(np.int32)
        for k, g in enumerate(groups):
            s = (k + 0.5) / 24
            cv2.fillPoly(buf, list(T[g]), (150 * s, 178 * s, 222 * s), lineType=cv2.LINE_8,
                         shift=4)

    def naive(v):
        np.copyto(buf, r.base)
        T = r.frontal_points(v)[tri].astype(np.int32)
        for t, k in zip(T, levels):
            s = (k + 0.5) / 24
            cv2.fillConvexPoly(buf, t, (150 * s, 178 * s, 222 * s), cv2.LINE_8, 4)

    fill, base = cpu_fps(grouped, V), cpu_fps(naive, V)
    print(f"drawing, frontal + midsagittal: {full:7.0f} frames per CPU second "
          f"({full / GOAL_FPS:.1f} x the goal of {GOAL_FPS:.0f})")
    print(f"drawing, midsagittal only:      {side:7.0f} frames per CPU second")
    print(f"mesh fill only: {fill:7.0f} frames per CPU second grouped by shade; baseline one "
          f"fillConvexPoly per triangle {base:7.0f} (ratio {fill / base:.2f})")
    with tempfile.TemporaryDirectory() as tmp:
        ch0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        c0, w0 = time.process_time(), time.perf_counter()
        write_video(Path(tmp) / "b.mp4", (r.render(v, buf) for v in V), (640, 360), 25.0)
        c1, w1 = time.process_time(), time.perf_counter()
        ch1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        enc = (ch1.ru_utime + ch1.ru_stime) - (ch0.ru_utime + ch0.ru_stime)
        size = (Path(tmp) / "b.mp4").stat().st_size
    print(f"to H.264: renderer {a.frames / (c1 - c0):7.0f} frames per CPU second (incl. the "
          f"pipe), ffmpeg {a.frames / enc:7.0f} frames per CPU second (one thread), "
          f"wall {a.frames / (w1 - w0):5.0f} frames/s, {size / a.frames / 1e3:.1f} kB/frame")
    both = 1.0 / (1.0 / (a.frames / (c1 - c0)) + 1.0 / (a.frames / enc))
    print(f"drawing and encoding on one core: {both:7.0f} frames per CPU second")
    print(f"met (drawing >= {GOAL_FPS:.0f}): {'yes' if full >= GOAL_FPS else 'no'}; "
          f"with the encoding: {'yes' if both >= GOAL_FPS else 'no'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
