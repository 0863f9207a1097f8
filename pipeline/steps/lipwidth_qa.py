"""``python -m pipeline lipwidth-qa``: the lip width track of one sweep with its target frames,
and thumbnails of those frames with the detected corners. Always writes the PNG: missing or
rejected inputs give a figure that says so."""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import PipelineError
from pipeline.steps._common import add_sweep_arguments, log, setup_logging

MAX_THUMBS = 8


def add_arguments(p):
    add_sweep_arguments(p)
    p.add_argument("--lipwidth", required=True, type=Path, help="the sweep's lipwidth.h5")
    p.add_argument("--targets", required=True, type=Path, help="the sweep's targets.h5")
    p.add_argument("--out", required=True, type=Path, help="output .png")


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
    import cv2

    cap = cv2.VideoCapture(str(video))
    got = {}
    try:
        for i in sorted(set(indices)):
            cap.set(cv2.CAP_PROP_POS_FRAMES, int(i))
            ok, fr = cap.read()
            if ok:
                got[i] = fr
    finally:
        cap.release()
    return got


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


def run(args) -> int:
    setup_logging()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from pipeline.atomic import atomic_path

    lw, lw_note = _read(args.lipwidth)
    tg, tg_note = _read(args.targets)
    video = None
    try:
        from pipeline.session import load_session, resolve_inside

        session = load_session(args.session)
        entry = session.sweep_entry(args.sweep)
        if entry.get("video"):
            video = resolve_inside(session.folder, entry["video"], "video", session.path)
    except PipelineError as e:
        log.warning("session: %s", e)
    targets = target_times(tg) if tg is not None else []

    thumbs = []
    if lw is not None and video is not None and Path(video).is_file() and targets:
        t = np.asarray(lw["frame_t_s"], dtype=float)
        idx = [int(np.argmin(np.abs(t - tt))) for tt, _ in targets[:MAX_THUMBS]]
        frames = _frames_at(video, idx)
        for (tt, lab), i in zip(targets[:MAX_THUMBS], idx):
            if i in frames:
                thumbs.append((thumbnail(frames[i], lw["corners_px"][i]), f"{lab} {tt:.2f}s"))

    ncol = max(1, len(thumbs))
    # fixed margins: a layout engine costs more than the rest of the figure
    fig = plt.figure(figsize=(max(8.0, 1.6 * ncol), 5.5))
    gs = fig.add_gridspec(2, ncol, height_ratios=[2.2, 1.0], left=0.08, right=0.98,
                          top=0.93, bottom=0.04, hspace=0.35, wspace=0.05)
    ax = fig.add_subplot(gs[0, :])
    if lw is not None:
        t = np.asarray(lw["frame_t_s"], dtype=float)
        a = lw["attrs"]
        ax.plot(t, lw["width_raw_px"], ".", ms=3, color="0.6", label="raw")
        ax.plot(t, lw["width_px"], "-", color="C0", label=f"smoothed ({a.get('smoothing')})")
        nw = a.get("neutral_width_px")
        if nw is not None and np.isfinite(nw):
            ax.axhline(nw, ls="--", color="C2", lw=1, label=f"neutral {nw:.1f} px")
        for tt, lab in targets:
            i = int(np.argmin(np.abs(t - tt)))
            ax.plot([t[i]], [lw["width_px"][i]], "v", color="C3", ms=8)
            ax.annotate(lab, (t[i], lw["width_px"][i]), textcoords="offset points",
                        xytext=(0, 8), ha="center", fontsize=8)
        title = f"{args.sweep}: lip width, method {a.get('method')}"
        if a.get("warnings"):
            title += f" ({len(a['warnings'])} warning(s): {a['warnings'][0][:60]})"
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("EMA time (s)")
        ax.set_ylabel("corner distance (px)")
        ax.legend(fontsize=7, loc="upper right")
        if tg is None:
            ax.text(0.01, 0.02, f"targets {tg_note}", transform=ax.transAxes, fontsize=8,
                    color="C3")
    else:
        ax.axis("off")
        ax.text(0.5, 0.5, f"{args.sweep}: no lip width\n{lw_note}", ha="center", va="center",
                wrap=True, fontsize=10)
    for k, (img, lab) in enumerate(thumbs):
        axt = fig.add_subplot(gs[1, k])
        axt.imshow(img)
        axt.set_title(lab, fontsize=7)
        axt.axis("off")
    if not thumbs:
        axt = fig.add_subplot(gs[1, :])
        axt.axis("off")
        axt.text(0.5, 0.5, "no target thumbnails (no targets, no video or no lip width)",
                 ha="center", va="center", fontsize=8, color="0.4")
    with atomic_path(args.out, suffix=".tmp.png") as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return 0
