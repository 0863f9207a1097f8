"""``face-demo``: the demo videos of one speaker's face model, and their manifest for the report.

- each demo phrase (config ``face.phrases``) animated with both articulation models, the
  dominance model and the pattern selection model: ``<phrase>.<model>.mp4``;
- one pattern sweep (config ``face.compare_sweep``, else the first of the sheet): its recorded
  video over the sweep's labelled phones (``<sweep>.measured.mp4``, H.264 so that a browser
  plays it), the face model driven by the parameters measured in that sweep
  (``<sweep>.measured-tracks.mp4``), and the same phone chain with the same timing animated by
  both models (``<sweep>.<model>.mp4``);
- ``face_demo.json``: what was rendered, frames, durations, and the drawing speed (CPU time of
  this process per frame; the encoder runs in its own process).
"""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import add_options_argument, log, parse_options, setup_logging

MODELS = ("dominance", "pattern")


def add_arguments(p):
    p.add_argument("--speaker", required=True)
    p.add_argument("--face", required=True, type=Path, help="face_model.h5")
    p.add_argument("--db", required=True, type=Path, help="pattern_db.h5")
    p.add_argument("--dominance", required=True, type=Path, help="models/dominance.h5")
    p.add_argument("--normalisation", required=True, type=Path, help="normalisation.json")
    p.add_argument("--session", type=Path, default=None, help="session.yaml (the video)")
    p.add_argument("--sweep", default="", help="the pattern sweep to compare")
    p.add_argument("--segments", type=Path, default=None, help="its segments .h5")
    p.add_argument("--parameters", type=Path, default=None, help="its parameters .h5")
    p.add_argument("--out", required=True, type=Path, help="face_demo.json (videos beside it)")
    add_options_argument(p)


def chain_of_segments(seg: dict, t_lo_s: float = -float("inf"), t_hi_s: float = float("inf")):
    """The phone chain ``[(phone, duration_s)]`` of a segments file between two times (pauses
    for gaps), and the time it starts."""
    import numpy as np

    start = np.maximum(np.asarray(seg["start_s"], float), t_lo_s)
    end = np.minimum(np.asarray(seg["end_s"], float), t_hi_s)
    keep = end > start
    phones = [p for p, k in zip(seg["phone"], keep) if k]
    start, end = start[keep], end[keep]
    if not len(phones):
        return [], float(t_lo_s)
    out, t = [], float(start[0])
    for s, e, ph in zip(start, end, phones):
        if s > t + 1e-6:
            out.append(("_", s - t))
        out.append((ph if ph.strip() else "_", float(e - max(s, t))))
        t = max(t, float(e))
    return [(p, d) for p, d in out if d > 0], float(start[0])


class _Timer:
    """CPU time of this process spent drawing frames (process_time around each frame)."""

    def __init__(self):
        self.cpu_s, self.frames = 0.0, 0

    def wrap(self, renderer, values):
        import time

        import numpy as np

        buf = np.empty((renderer.h, renderer.w, 3), np.uint8)
        for v in values:
            t = time.process_time()
            fr = renderer.render(v, buf)
            self.cpu_s += time.process_time() - t
            self.frames += 1
            yield fr


def run(args) -> int:
    setup_logging()
    import numpy as np

    from pipeline.animate import FaceRenderer, frame_count, transcode, values_at_frames, \
        write_video
    from pipeline.atomic import write_json
    from pipeline.errors import PipelineError
    from pipeline.facemodel import load_face_model
    from pipeline.normalise import load_normalisation
    from pipeline.phonechain import parse_phone_text, viseme_chain
    from pipeline.steps.animate import chain_values
    from pipeline.steps.face_model import normalised_values
    from pipeline.sweep import read_stage_h5

    from pipeline.config import section_options

    opts = parse_options(args)  # {"face": ..., "synthesis": ...}
    face = section_options("face", opts.get("face"))
    fps = float(face["fps"])
    size = tuple(int(v) for v in face["size"])
    hold = float(section_options("synthesis", opts.get("synthesis"))["hold_fraction"])
    out_dir = args.out.parent
    model = load_face_model(args.face)
    renderer = FaceRenderer(model, size)
    timer = _Timer()

    def render(values, name):
        write_video(out_dir / name, timer.wrap(renderer, np.asarray(values)), size, fps)
        return name

    def animate(chain, m, name, notes):
        """Render a chain with model m; bad data (an empty database...) is noted, not fatal."""
        try:
            values, _ = chain_values(chain, m, args.db, args.dominance, fps, hold)
        except (PipelineError, ValueError) as e:
            notes.append(f"{m} model: {e}")
            return None
        return render(values, name)

    manifest = {"speaker": args.speaker, "fps": fps, "size": list(size),
                "frontal": model["frontal"] is not None,
                "frontal_reason": model["frontal_reason"], "phrases": [], "compare": None}
    for ph in face["phrases"]:
        phones, lines = parse_phone_text(ph["pho"], f"face.phrases[{ph['name']}]")
        chain = viseme_chain(phones, ph["name"], lines)
        rec = {"name": ph["name"], "pho": ph["pho"], "duration_s": chain.duration_s,
               "n_frames": frame_count(chain.duration_s, fps), "videos": {}, "notes": []}
        for m in MODELS:
            name = animate(chain, m, f"{ph['name']}.{m}.mp4", rec["notes"])
            if name:
                rec["videos"][m] = name
        manifest["phrases"].append(rec)

    if args.sweep and args.segments is not None:
        cmp = {"sweep": args.sweep, "videos": {}, "notes": []}
        seg, st = read_stage_h5(args.segments)
        if seg is not None:
            video, vopts = _video_of(args.session, args.sweep)
            t_lo, t_hi = -float("inf"), float("inf")
            if video is not None:
                # the comparison covers the frames the camera has: from its first frame on
                t_lo = float(vopts.get("offset_s", 0.0))
                t_hi = t_lo + _video_duration_s(video)
            phones, t0 = chain_of_segments(seg, t_lo, t_hi)
        if seg is None or not phones:
            cmp["notes"].append(f"no segments: {st.get('reason') or st['status']}" if seg is None
                                else "no labelled phone inside the recorded video")
        else:
            chain = viseme_chain(phones, f"segments of {args.sweep}")
            n = frame_count(chain.duration_s, fps)
            cmp.update(pattern=seg["attrs"].get("pattern", ""), t_start_s=t0,
                       t_end_s=t0 + chain.duration_s, n_frames=n,
                       phones=" ".join(p for p, _ in phones))
            for m in MODELS:
                name = animate(chain, m, f"{args.sweep}.{m}.mp4", cmp["notes"])
                if name:
                    cmp["videos"][m] = name
            par, pst = read_stage_h5(args.parameters) if args.parameters else (None, {})
            if par is not None:
                vals = normalised_values(par, load_normalisation(args.normalisation))
                cmp["videos"]["measured-tracks"] = render(
                    values_at_frames(par["t_s"], vals, n, fps, t0), f"{args.sweep}.measured-tracks.mp4")
            else:
                cmp["notes"].append(f"no measured tracks: {pst.get('reason', 'no file')}")
            if video is None:
                cmp["notes"].append("no video recorded for this sweep")
            else:
                try:
                    name = f"{args.sweep}.measured.mp4"
                    transcode(video, out_dir / name, t0, t0 + chain.duration_s,
                              float(vopts.get("offset_s", 0.0)))
                    cmp["videos"]["measured"] = name
                except (OSError, ValueError, RuntimeError, PipelineError) as e:
                    cmp["notes"].append(f"recorded video not shown: {e}")
        manifest["compare"] = cmp
    cpu = timer.cpu_s
    manifest["render"] = {"frames": timer.frames, "cpu_s": cpu,
                          "frames_per_cpu_s": timer.frames / cpu if cpu > 0 else None}
    write_json(args.out, manifest)
    log.info("%s: %d frames drawn, %.0f frames per CPU second", args.speaker, timer.frames,
             manifest["render"]["frames_per_cpu_s"] or 0)
    return 0


def _video_of(session_path, sweep: str):
    """The sweep's video file and the session's video options, or (None, {})."""
    if session_path is None:
        return None, {}
    from pipeline.session import load_session, resolve_inside

    session = load_session(session_path)
    entry = session.sweep_entry(sweep)
    rel = entry.get("video")
    if not rel:
        return None, {}
    path = resolve_inside(session.folder, rel, "video", session.path)
    return (path if Path(path).is_file() else None), dict(session.doc.get("video", {}))


def _video_duration_s(path) -> float:
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        fps = cap.get(cv2.CAP_PROP_FPS) or 0.0
        n = cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0.0
    finally:
        cap.release()
    return float(n / fps) if fps > 0 else float("inf")
