"""``python -m pipeline lipwidth``: lip width per video frame of one sweep, on the EMA time base.

Reads the session's video for the sweep, tracks the lip corners (``pipeline.facemesh``),
smooths and times the width (``pipeline.lipwidth``) and writes ``write_stage_h5`` datasets
``frame_t_s``, ``width_px``, ``width_raw_px``, ``confidence``, ``corners_px``, ``valid``,
``aperture_px``, and the tracker's quality per frame: ``corners_mesh_px`` (the face mesh's own
corners), ``refine_rejected`` and ``colour_bound`` (per corner), ``on_fallback``.
A sweep without usable video (none listed, missing, unreadable, truncated, shorter than the
sweep, wrong frame rate, no face) gets a ``missing`` record: the corpus goes on without LipW.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import PipelineError
from pipeline.steps._common import (add_options_argument, add_sweep_arguments, log,
                                    parse_options, setup_logging, step_info, upstream_rejected)

STAGE = "lipwidth"
DEFAULTS = {"enabled": True, "method": "auto", "smoothing": "none", "smoothing_window": 5,
            "offset_check": True, "min_confidence": 0.2, "min_found_fraction": 0.5,
            "rest_s": 0.3, "fps_tolerance": 0.01, "max_uncovered_s": 0.2,
            "mesh_every": 2, "mesh_max_step_px": 1.5, "rest_closed_aperture": 0.08,
            "rest_tolerance": 0.03}


class VideoMissing(PipelineError):
    """The sweep has no usable video: recorded as status 'missing', not as a rejection."""


def add_arguments(p):
    add_sweep_arguments(p)
    p.add_argument("--sweep-file", required=True, type=Path, help="the head-corrected sweep")
    p.add_argument("--model", required=True, type=Path,
                   help="face_landmark.tflite (or the fetch step's 'unavailable' marker)")
    p.add_argument("--out", required=True, type=Path, help="output .h5")
    add_options_argument(p)


def load_model(path):
    """``(net, "")`` or ``(None, reason)`` when the model cannot be used."""
    import json

    p = Path(path)
    if not p.is_file():
        return None, f"model file {p} not found"
    with open(p, "rb") as fh:
        head = fh.read(1)
    if head == b"{":
        try:
            reason = json.loads(p.read_text(encoding="utf-8")).get("unavailable", "marker file")
        except (ValueError, OSError):
            reason = "marker file"
        return None, f"model unavailable ({reason})"
    import cv2

    from pipeline.facemesh import load_net

    try:
        return load_net(p), ""
    except cv2.error as e:
        return None, f"model file {p} unreadable: {str(e).strip().splitlines()[-1]}"


def read_video(path, fps_expected: float, fps_tolerance: float = 0.01):
    """All frames (list of BGR uint8) and the container's frame rate; VideoMissing when the
    file is absent, unreadable, truncated or at another frame rate than the session's."""
    from pipeline.video import decode_frames

    p = Path(path)
    if not p.is_file():
        raise VideoMissing(f"{p}: video file not found")
    frames, fps, claimed = decode_frames(p)
    if not frames:
        raise VideoMissing(f"{p}: unreadable video (no frame could be decoded)")
    if claimed > 0 and len(frames) < claimed - max(1, int(0.02 * claimed)):
        raise VideoMissing(f"{p}: truncated video: the file announces {claimed} frames, "
                           f"only {len(frames)} could be decoded")
    if not (fps > 0) or abs(fps - fps_expected) > fps_tolerance * fps_expected:
        raise VideoMissing(f"{p}: frame rate {fps:g} fps disagrees with the session's "
                           f"video.fps {fps_expected:g}")
    return frames, fps


def measure(frames, sweep, net, video_opts: dict, opts: dict, model_reason: str = ""):
    """Datasets and attrs of the lipwidth output for decoded ``frames`` and a sweep.

    With ``mesh_every`` > 1 the net runs on fewer frames (the corners are refined from the
    image on all, from interpolated mesh corners between); the lip widths change little
    (docs/LIPWIDTH.md has the figures), but the interpolated opening makes the offset check
    warn more often on sweeps with little movement (11 instead of 3 of the 137 demo sweeps).
    So a sweep whose check warns is measured again with the net on every frame, and that
    check is the one reported.
    """
    mesh_every = int(opts["mesh_every"])
    datasets, attrs = _measure(frames, sweep, net, video_opts, opts, model_reason, mesh_every)
    if mesh_every > 1 and not attrs["offset_check"].get("ok", True):
        datasets, attrs = _measure(frames, sweep, net, video_opts, opts, model_reason, 1)
    return datasets, attrs


def _measure(frames, sweep, net, video_opts: dict, opts: dict, model_reason: str,
             mesh_every: int):
    import numpy as np

    from pipeline import facemesh, lipwidth

    fps = float(video_opts.get("fps", 25.0))
    offset_s = float(video_opts.get("offset_s", 0.0))
    warnings = []
    n = len(frames)
    t = lipwidth.frame_times_s(n, fps, offset_s)
    sweep_start, sweep_end = float(sweep.t0_s), float(sweep.t0_s + sweep.duration_s)
    # a camera started a moment after the articulograph is normal; a video that misses
    # more than max_uncovered_s at either end of the sweep is not this sweep's video
    slack = float(opts["max_uncovered_s"])
    if t[0] > sweep_start + slack or t[-1] + 1.0 / fps < sweep_end - slack:
        raise VideoMissing(f"video shorter than the sweep: frames cover {t[0]:.3f}-"
                           f"{t[-1] + 1 / fps:.3f} s, the sweep {sweep_start:.3f}-"
                           f"{sweep_end:.3f} s (video.offset_s {offset_s:g})")
    method = opts["method"]
    if method == "mesh" and net is None:
        raise VideoMissing(f"method 'mesh' asked for but {model_reason}")
    if net is None and method == "auto":
        warnings.append(f"{model_reason}: colour fallback used")
    res = facemesh.track_frames(frames, net=net, face_box=video_opts.get("face_box"),
                                method=method, mesh_every=mesh_every,
                                max_step_px=float(opts["mesh_max_step_px"]))
    found = np.isfinite(res["corners_px"]).all(axis=(1, 2))
    if found.mean() < float(opts["min_found_fraction"]):
        raise VideoMissing(f"no face/mouth found in {int((~found).sum())} of {n} frames "
                           f"(method {method})")
    used = sorted({m for m in res["frame_method"] if m})
    if len(used) > 1:
        k = sum(m == "colour" for m in res["frame_method"])
        warnings.append(f"colour fallback in {k} of {n} frames")
    raw = lipwidth.corner_width_px(res["corners_px"])
    conf = res["confidence"]
    # the two methods define the corner differently (end of the dark lip line, end of the red):
    # frames of the minority method keep their raw width but are not valid, so that the
    # smoothed track never mixes them
    same = np.array([m == res["method"] for m in res["frame_method"]], dtype=bool)
    valid = found & same & (conf >= float(opts["min_confidence"]))
    raw_valid = np.where(valid, raw, np.nan)
    width = lipwidth.smooth_width(raw_valid, opts["smoothing"], int(opts["smoothing_window"]))
    rest = lipwidth.neutral_rest(t, width, sweep_start, sweep_end, float(opts["rest_s"]),
                                 aperture_px=res["aperture_px"],
                                 closed_aperture=float(opts["rest_closed_aperture"]),
                                 tolerance=float(opts["rest_tolerance"]))
    neutral = rest["neutral_px"]
    if not np.isfinite(neutral):
        warnings.append("no valid frame in the rest windows: neutral width unknown")
    elif not rest["ok"]:
        warnings.append(f"neutral width: {rest['reason']}")
    check = {"done": False}
    if opts["offset_check"]:
        if res["method"] == "mesh" and sweep.has_role("upper_lip") and sweep.has_role("lower_lip"):
            ema_ap = lipwidth.lip_aperture_mm(sweep.coil("upper_lip")[:, 1],
                                              sweep.coil("lower_lip")[:, 1])
            ema_ap[~(sweep.valid[:, sweep.index("upper_lip")]
                     & sweep.valid[:, sweep.index("lower_lip")])] = np.nan
            check = lipwidth.offset_check(t, res["aperture_px"], sweep.t_s, ema_ap, fps)
            check["done"] = True
            if not check["ok"]:
                warnings.append(f"video offset looks off by {check['frames_off']:+.1f} frames "
                                f"(lag {check['lag_s']:+.3f} s, r={check['corr']:.2f}): "
                                f"check video.offset_s")
        else:
            check["reason"] = "needs the mesh method and both lip coils"
    # frames not measured by the refined mesh corners: the colour fallback, or a refinement
    # rejected for disagreeing with the mesh (the mesh corner kept, not valid)
    fallback = found & (np.array([m == "colour" for m in res["frame_method"]], dtype=bool)
                        | res["refine_rejected"].any(axis=1))
    datasets = {
        "frame_t_s": t,
        "width_px": width,
        "width_raw_px": raw,
        "confidence": conf,
        "corners_px": res["corners_px"],
        "valid": valid.astype(np.uint8),
        "aperture_px": res["aperture_px"],
        "corners_mesh_px": res["corners_mesh_px"],
        "refine_rejected": res["refine_rejected"].astype(np.uint8),
        "colour_bound": res["colour_bound"].astype(np.uint8),
        "on_fallback": fallback.astype(np.uint8),
    }
    attrs = {"method": res["method"], "fps": fps, "offset_s": offset_s,
             "neutral_width_px": neutral, "offset_check": check, "warnings": warnings,
             "smoothing": opts["smoothing"], "smoothing_window": int(opts["smoothing_window"]),
             "found_fraction": float(found.mean()), "valid_fraction": float(valid.mean()),
             "n_frames": n, "face_box": video_opts.get("face_box"),
             "mesh_every": mesh_every, "neutral_check": rest,
             "fallback_fraction": float(fallback[found].mean()) if found.any() else 0.0,
             "rejected_fraction": float(res["refine_rejected"].any(axis=1)[found].mean())
             if found.any() else 0.0}
    return datasets, attrs


UNITS = {"frame_t_s": "s", "width_px": "px", "width_raw_px": "px", "corners_px": "px",
         "aperture_px": "px", "confidence": "0..1", "valid": "bool", "corners_mesh_px": "px",
         "refine_rejected": "bool", "colour_bound": "bool", "on_fallback": "bool"}


def run(args) -> int:
    setup_logging()
    opts = {**DEFAULTS, **parse_options(args)}
    from pipeline.session import load_session, resolve_inside
    from pipeline.sweep import read_sweep, write_rejected, write_stage_h5

    session = load_session(args.session)
    entry = session.sweep_entry(args.sweep)
    video_rel = entry.get("video")
    video = resolve_inside(session.folder, video_rel, "video", session.path) if video_rel \
        else None
    inputs = [args.sweep_file, args.model] + ([video] if video else [])
    info = step_info(STAGE, opts, inputs)
    sweep, status = read_sweep(args.sweep_file)
    if sweep is None:
        return upstream_rejected(status, STAGE, args.out, info)

    def missing(reason):
        log.warning("sweep %s: no LipW: %s", sweep.name or args.sweep, reason)
        write_rejected(args.out, STAGE, f"{STAGE}: {reason}", name=sweep.name,
                       speaker=sweep.speaker, info=info, status="missing")
        return 0

    if not opts["enabled"]:
        return missing("lipwidth disabled in the config")
    if video is None:
        return missing(f"no video listed for sweep {entry['id']!r} in {session.path}")
    video_opts = dict(session.doc.get("video", {}))
    try:
        frames, _ = read_video(video, float(video_opts.get("fps", 25.0)),
                               float(opts["fps_tolerance"]))
        net, reason = (None, "method colour") if opts["method"] == "colour" \
            else load_model(args.model)
        datasets, attrs = measure(frames, sweep, net, video_opts, opts, reason)
    except VideoMissing as e:
        return missing(str(e))
    except PipelineError as e:
        return missing(f"{video}: {e}")
    for w in attrs["warnings"]:
        log.warning("sweep %s: %s", sweep.name, w)
    attrs["video"] = str(video)
    write_stage_h5(args.out, STAGE, datasets, attrs, name=sweep.name, speaker=sweep.speaker,
                   info=info, units=UNITS)
    log.info("sweep %s: %d frames, method %s, neutral %.1f px", sweep.name,
             attrs["n_frames"], attrs["method"], attrs["neutral_width_px"])
    return 0
