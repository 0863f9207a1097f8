"""The lip-width QA figure of one sweep: the lip width track with its target frames, and
thumbnails of those frames with the detected corners. Always draws the figure: missing or
rejected inputs give a figure that says so."""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import PipelineError

MAX_THUMBS = 8


def _read(path):
    """``(data, note)``: stage data or None with a line saying why."""
    from pipeline.sweep import read_stage_h5

    if not Path(path).is_file():
        return None, f"{Path(path).name}: not found"
    try:
        data, status = read_stage_h5(path)
    except PipelineError as e:
        return None, f"unreadable: {e}"
    if data is None:
        return None, f"{status['status']}: {status['reason']}"
    return data, ""


def target_times(targets: dict) -> list[tuple[float, str]]:
    """(time_s, label) of each target's LipW frame, in order; rows without a time skipped."""
    import numpy as np

    times = np.atleast_1d(np.asarray(targets.get("time_LipW", []), dtype=float))
    roles = targets.get("role", [""] * times.size)
    visemes = targets.get("viseme", [""] * times.size)
    out = []
    for i, tt in enumerate(times):
        if np.isfinite(tt):
            lab = f"{roles[i] if i < len(roles) else ''} {visemes[i] if i < len(visemes) else ''}"
            out.append((float(tt), lab.strip()))
    return out


def _frames_at(video, indices):
    """``{index: BGR frame}``: read up to the last one in order (a sweep's video is short;
    cheaper here than seeking, and exact for any codec)."""
    from pipeline.reporting.qa import read_frames

    return read_frames(str(video), indices)


def thumbnail(frame_bgr, corners_px, size_px: int = 160):
    """A mouth crop (RGB) around the corners, with the corners drawn."""
    import cv2
    import numpy as np

    c = np.asarray(corners_px, dtype=float)
    h, w = frame_bgr.shape[:2]
    if np.isfinite(c).all():
        ctr = c.mean(0)
        half = max(20.0, 0.9 * float(np.hypot(*(c[1] - c[0]))))
    else:
        ctr, half = np.array([w / 2.0, h * 0.7]), w / 4.0
    x0, y0 = int(max(0, ctr[0] - half)), int(max(0, ctr[1] - half * 0.7))
    x1, y1 = int(min(w, ctr[0] + half)), int(min(h, ctr[1] + half * 0.7))
    crop = frame_bgr[y0:y1, x0:x1].copy()
    scale = size_px / max(1, x1 - x0)
    crop = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
    if np.isfinite(c).all():
        for p in c:
            q = tuple(int(round(v)) for v in (p - [x0, y0]) * scale)
            cv2.drawMarker(crop, q, (0, 0, 255), cv2.MARKER_CROSS, 14, 2)
    return cv2.cvtColor(crop, cv2.COLOR_BGR2RGB)


#: Layout, px: the track panel's box and the thumbnails' row (fixed: no layout engine).
TRACK_BOX_PX = (70, 34, None, 290)  # width follows the figure
THUMB_TOP_PX = 392
HEIGHT_PX = 520
MIN_WIDTH_PX = 720


def render(sweep: str, lw, lw_note: str, tg, tg_note: str, targets, thumbs, out) -> None:
    """Draw the figure with the QA pixel canvas (figure-level artists, strings by PIL)."""
    import numpy as np

    from pipeline.reporting.canvas import Canvas, Panel, legend, nice_ticks

    tw = max([im.shape[1] for im, _ in thumbs] or [0])
    width = max(MIN_WIDTH_PX, 20 + len(thumbs) * (tw + 8))
    cv = Canvas(width, HEIGHT_PX)
    x0, y0, _, h = TRACK_BOX_PX
    box = (x0, y0, width - x0 - 20, h)
    if lw is not None:
        t = np.asarray(lw["frame_t_s"], dtype=float)
        w = np.asarray(lw["width_px"], dtype=float)
        raw = np.asarray(lw["width_raw_px"], dtype=float)
        a = lw["attrs"]
        nw = a.get("neutral_width_px")
        has_nw = nw is not None and np.isfinite(nw)
        vals = np.r_[w, raw, [nw] if has_nw else []]
        vals = vals[np.isfinite(vals)]
        tf = t[np.isfinite(t)]
        # data limits with 5 % margins, as matplotlib's autoscale would give
        lo, hi = (vals.min(), vals.max()) if vals.size else (0.0, 1.0)
        t0, t1 = (tf.min(), tf.max()) if tf.size else (0.0, 1.0)
        pad_y, pad_t = 0.05 * (hi - lo) or 1.0, 0.05 * (t1 - t0) or 1.0
        p = Panel(cv, box, (t0 - pad_t, t1 + pad_t), (lo - pad_y - 0.0, hi + 2 * pad_y))
        p.frame(nice_ticks(*p.xlim, 8), nice_ticks(*p.ylim, 8), size_pt=8.0)
        p.markers(t, raw, ".", ms=3, color="0.6", zorder=2)
        p.line(t, w, lw=1.5, color="C0", zorder=2.5)
        entries = [("raw", {"marker": ".", "ms": 3, "color": "0.6"}),
                   (f"smoothed ({a.get('smoothing')})", {"lw": 1.5, "color": "C0"})]
        if has_nw:
            p.hline(nw, ls="--", color="C2", lw=1, zorder=2)
            entries.append((f"neutral {nw:.1f} px", {"ls": "--", "color": "C2", "lw": 1}))
        if targets:
            ti = [int(np.argmin(np.abs(t - tt))) for tt, _ in targets]
            p.markers(t[ti], w[ti], "v", ms=8, color="C3", zorder=3)
            for (_, lab), i in zip(targets, ti):
                x, y = p.px(t[i], w[i])
                cv.text(x, y - 9, lab, 8.0, anchor="md")
        title = f"{sweep}: lip width, method {a.get('method')}"
        if a.get("warnings"):
            title += f" ({len(a['warnings'])} warning(s): {a['warnings'][0][:60]})"
        p.title(title, 9.0, pad_px=6)
        p.xlabel("EMA time (s)", 9.0, offset_px=22)
        p.ylabel("corner distance (px)", 9.0, offset_px=46)
        legend(p, entries, 7.0, rows=True)
        if tg is None:
            p.text_frac(0.01, 0.02, f"targets {tg_note}", size_pt=8.0, colour="C3", anchor="ld")
    else:
        cx, cy = box[0] + box[2] / 2, box[1] + box[3] / 2
        cv.text(cx, cy - 8, f"{sweep}: no lip width", 10.0, anchor="mm")
        cv.text(cx, cy + 8, lw_note[:150], 10.0, anchor="mm")
    x = 10
    for img, lab in thumbs:
        cv.image(x, THUMB_TOP_PX, img)
        cv.text(x + img.shape[1] / 2, THUMB_TOP_PX - 4, lab, 7.0, anchor="md")
        x += tw + 8
    if not thumbs:
        cv.text(width / 2, THUMB_TOP_PX + 40, "no target thumbnails (no targets, no video or "
                "no lip width)", 8.0, colour="0.4", anchor="mm")
    cv.save(out)


def draw_sweep(session_path, sweep_id: str, lipwidth, targets_h5, out) -> None:
    """Read the sweep's lip width and targets files and its video, draw ``out`` (PNG)."""
    import logging

    import numpy as np

    lw, lw_note = _read(lipwidth)
    tg, tg_note = _read(targets_h5)
    video = None
    try:
        from pipeline.session import load_session, resolve_inside

        session = load_session(session_path)
        entry = session.sweep_entry(sweep_id)
        if entry.get("video"):
            video = resolve_inside(session.folder, entry["video"], "video", session.path)
    except PipelineError as e:
        logging.getLogger("pipeline").warning("session: %s", e)
    targets = target_times(tg) if tg is not None else []

    thumbs = []
    if lw is not None and video is not None and Path(video).is_file() and targets:
        t = np.asarray(lw["frame_t_s"], dtype=float)
        idx = [int(np.argmin(np.abs(t - tt))) for tt, _ in targets[:MAX_THUMBS]]
        frames = _frames_at(video, idx)
        for (tt, lab), i in zip(targets[:MAX_THUMBS], idx):
            if i in frames:
                thumbs.append((thumbnail(frames[i], lw["corners_px"][i]), f"{lab} {tt:.2f}s"))
    render(sweep_id, lw, lw_note, tg, tg_note, targets, thumbs, out)
