"""Video files: decoding all frames and writing MJPG, shared by the stages that touch video."""

from __future__ import annotations

from pathlib import Path


def decode_frames(path) -> tuple[list, float, int]:
    """``(frames, fps, announced)``: every decodable BGR uint8 frame, the container's frame
    rate (0 if unknown) and the frame count the container announces (0 if unknown)."""
    import cv2

    # one decoding thread: a job has one core, and FFmpeg's thread hand-offs cost CPU time
    # for 360x288 frames (the frames are the same)
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, 1])
    if not cap.isOpened():
        cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        return [], 0.0, 0
    try:
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        announced = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        frames = []
        while True:
            ok, fr = cap.read()
            if not ok:
                break
            frames.append(fr)
    finally:
        cap.release()
    return frames, fps, announced


def write_mjpg(path, frames, fps: float) -> None:
    """Write BGR frames as an MJPG .avi, atomically."""
    import cv2

    from pipeline.atomic import atomic_path

    h, w = frames[0].shape[:2]
    with atomic_path(Path(path), suffix=".tmp.avi") as tmp:
        vw = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
        try:
            for fr in frames:
                vw.write(fr)
        finally:
            vw.release()
