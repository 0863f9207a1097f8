"""Lip-width quality per sweep, for the report: how far the refined lip corners sit from the
face mesh's own corners over time, how many frames were measured by a fallback (colour
fallback, or a refinement rejected for disagreeing with the mesh), the neutral-width check,
and a few video frames with both sets of corners drawn.

Reads the lipwidth stage's outputs (``derived/<speaker>/lipwidth/*.h5``); outputs written
before the tracker stored its quality fields give NaN/None for what they lack.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

#: sweeps whose frames are drawn (largest median disagreement first) and frames per sweep
DRAWN_SWEEPS = 3
DRAWN_FRAMES = 4


def sweep_quality(data: dict) -> dict:
    """Quality figures of one lipwidth output (``read_stage_h5`` data).

    ``disagree_px`` (n,): per frame the larger of the two corners' distances between the
    refined and the mesh corner (NaN without both); its median and 95th percentile over the
    frames with both; ``fallback_fraction`` and ``rejected_fraction`` of the frames with
    corners; ``colour_bound_fraction`` (a corner set by the lip colour); the neutral check.
    """
    attrs = data.get("attrs", {})
    t = np.asarray(data.get("frame_t_s", []), dtype=float)
    c = np.asarray(data.get("corners_px", np.full((t.size, 2, 2), np.nan)), dtype=float)
    found = np.isfinite(c).all(axis=(1, 2)) if c.size else np.zeros(t.size, bool)
    out = {"t_s": t, "n": int(t.size), "method": attrs.get("method", ""),
           "disagree_px": np.full(t.size, np.nan), "median_disagree_px": float("nan"),
           "p95_disagree_px": float("nan"), "fallback_fraction": float("nan"),
           "rejected_fraction": float("nan"), "colour_bound_fraction": float("nan"),
           "valid_fraction": float(attrs.get("valid_fraction", float("nan"))),
           "neutral_px": float(attrs.get("neutral_width_px", float("nan"))),
           "neutral": attrs.get("neutral_check") or {}}
    if "corners_mesh_px" in data:
        m = np.asarray(data["corners_mesh_px"], dtype=float)
        d = np.linalg.norm(c - m, axis=2).max(axis=1)
        out["disagree_px"] = d
        ok = np.isfinite(d)
        if ok.any():
            out["median_disagree_px"] = float(np.median(d[ok]))
            out["p95_disagree_px"] = float(np.percentile(d[ok], 95))
    if found.any():
        for key, field in (("fallback_fraction", "on_fallback"),
                           ("rejected_fraction", "refine_rejected"),
                           ("colour_bound_fraction", "colour_bound")):
            if field in data:
                v = np.asarray(data[field]).astype(bool)
                v = v.any(axis=1) if v.ndim == 2 else v
                out[key] = float(v[found].mean())
    return out


def read_sweeps(derived, speaker: str) -> dict:
    """``{sweep: (data, quality)}`` of the speaker's lipwidth outputs with data (missing and
    rejected ones left out: the coverage table lists them)."""
    from pipeline.errors import PipelineError
    from pipeline.sweep import read_stage_h5

    out = {}
    for f in sorted((Path(derived) / speaker / "lipwidth").glob("*.h5")):
        if f.name.startswith("."):
            continue
        try:
            data, _ = read_stage_h5(f)
        except (PipelineError, OSError):
            continue
        if data is not None:
            out[f.stem] = (data, sweep_quality(data))
    return out


def _fmt(x, nd=1, pct=False) -> str:
    if x is None or not np.isfinite(x):
        return "&ndash;"
    return f"{100 * x:.{nd}f} %" if pct else f"{x:.{nd}f}"


def _uri(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=72)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def disagreement_figure(sweeps: dict) -> str | None:
    """Data URI of the mesh-to-refined disagreement over each sweep's time (one line per
    sweep, fallback frames marked), or None without any."""
    items = [(k, q) for k, (_, q) in sweeps.items() if np.isfinite(q["disagree_px"]).any()]
    if not items:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 2.8))
    for name, q in items:
        t = q["t_s"] - q["t_s"][0]
        ax.plot(t, q["disagree_px"], lw=0.8, alpha=0.7)
    ax.set_xlabel("time in sweep (s)")
    ax.set_ylabel("refined - mesh corner (px)")
    ax.set_title(f"Mesh-to-refined corner disagreement, {len(items)} sweeps (max of the two "
                 "corners)", fontsize=9)
    fig.tight_layout()
    uri = _uri(fig)
    plt.close(fig)
    return uri


def drawn_frames(data: dict, quality: dict, n_frames: int = DRAWN_FRAMES):
    """RGB mouth crops of ``n_frames`` frames of the sweep's video (the largest disagreement
    and evenly spaced others) with the refined corners (red) and the mesh's (green) drawn;
    ``[]`` and a reason when the video cannot be read."""
    import cv2

    from pipeline.errors import PipelineError
    from pipeline.video import decode_frames

    video = data.get("attrs", {}).get("video")
    if not video or not Path(video).is_file():
        return [], f"video {video!r} not found"
    try:
        frames = decode_frames(Path(video))[0]
    except (PipelineError, OSError) as e:
        return [], f"video unreadable: {e}"
    c = np.asarray(data["corners_px"], dtype=float)
    m = np.asarray(data.get("corners_mesh_px", np.full_like(c, np.nan)), dtype=float)
    n = min(len(frames), c.shape[0])
    found = np.flatnonzero(np.isfinite(c[:n]).all(axis=(1, 2)))
    if not found.size:
        return [], "no frame with corners"
    d = quality["disagree_px"][:n]
    pick = list(np.linspace(found[0], found[-1], n_frames - 1).round().astype(int))
    if np.isfinite(d).any():
        pick.append(int(np.nanargmax(d)))
    out = []
    for i in sorted(set(pick)):
        ci = c[i]
        ctr = ci.mean(0)
        half = max(20.0, 0.9 * float(np.hypot(*(ci[1] - ci[0]))))
        h, w = frames[i].shape[:2]
        x0, y0 = int(max(0, ctr[0] - half)), int(max(0, ctr[1] - 0.6 * half))
        x1, y1 = int(min(w, ctr[0] + half)), int(min(h, ctr[1] + 0.6 * half))
        scale = 180.0 / max(1, x1 - x0)
        crop = cv2.resize(frames[i][y0:y1, x0:x1], None, fx=scale, fy=scale,
                          interpolation=cv2.INTER_CUBIC)
        for pts, col in ((m[i], (0, 200, 0)), (ci, (0, 0, 255))):
            if np.isfinite(pts).all():
                for p in pts:
                    q = tuple(int(round(v)) for v in (p - [x0, y0]) * scale)
                    cv2.drawMarker(crop, q, col, cv2.MARKER_CROSS, 12, 1)
        label = f"frame {i}" + (f", {d[i]:.1f} px" if np.isfinite(d[i]) else "")
        out.append((label, cv2.cvtColor(crop, cv2.COLOR_BGR2RGB)))
    return out, ""


def _png_uri(rgb) -> str:
    import cv2

    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def section(derived, speaker: str, draw: bool = True) -> dict:
    """The report section's data: ``rows`` (one per sweep), ``figure`` (data URI or None),
    ``frames`` ([(sweep, label, data URI)]), ``notes`` and ``html``."""
    sweeps = read_sweeps(derived, speaker)
    rows, notes, frames = [], [], []
    for name, (data, q) in sweeps.items():
        nc = q["neutral"]
        flag = "" if nc.get("ok", True) else "disagree"
        rows.append([f'<td class="sweep">{html.escape(name)}</td>', q["method"],
                     _fmt(q["median_disagree_px"]),
                     _fmt(q["p95_disagree_px"]), _fmt(q["fallback_fraction"], pct=True),
                     _fmt(q["rejected_fraction"], pct=True),
                     _fmt(q["colour_bound_fraction"], 0, pct=True),
                     _fmt(q["valid_fraction"], 0, pct=True), _fmt(q["neutral_px"]),
                     html.escape(str(nc.get("state", ""))),
                     f'<td class="bad">{html.escape(nc.get("reason", ""))}</td>' if flag
                     else html.escape(nc.get("reason", ""))])
    figure = disagreement_figure(sweeps) if sweeps else None
    if draw and sweeps:
        order = sorted(sweeps, key=lambda k: -np.nan_to_num(sweeps[k][1]["median_disagree_px"],
                                                           nan=-1.0))
        for name in order[:DRAWN_SWEEPS]:
            crops, why = drawn_frames(*sweeps[name])
            if why:
                notes.append(f"{name}: no frames drawn ({why})")
            frames += [(name, label, _png_uri(rgb)) for label, rgb in crops]
    return {"rows": rows, "figure": figure, "frames": frames, "notes": notes,
            "html": _html(rows, figure, frames, notes)}


HEADERS = ["sweep", "method", "median disagreement px", "p95 px", "on fallback",
           "rejected", "colour-bound", "valid", "neutral px", "neutral lips", "rest check"]


def _html(rows, figure, frames, notes) -> str:
    if not rows:
        return '<p class="missing">No lip-width output with data.</p>'
    parts = ["<p>Per sweep: how far the refined lip corners lie from the face mesh's own "
             "(the larger of the two corners; a refinement farther than 30 % of the mesh "
             "width is rejected and the frame is on the fallback), the frames measured by a "
             "fallback (colour, or the mesh corner after a rejection: not valid), the frames "
             "whose corner the lip colour set, and the neutral width with its lip state and "
             "the check of the two rest windows (docs/LIPWIDTH.md).</p>",
             '<table class="list"><thead><tr>'
             + "".join(f"<th>{html.escape(h)}</th>" for h in HEADERS) + "</tr></thead><tbody>"]
    for r in rows:
        parts.append("<tr>" + "".join(c if str(c).startswith("<td") else f"<td>{c}</td>"
                                      for c in r) + "</tr>")
    parts.append("</tbody></table>")
    if figure:
        parts.append(f'<img class="fig" src="{figure}" alt="corner disagreement over time">')
    if frames:
        parts.append("<p>Frames with the corners drawn (red: refined, green: mesh), the "
                     "sweeps with the largest median disagreement; each sweep's frame of "
                     "largest disagreement among them.</p><div class=\"gallery\">")
        for sweep, label, uri in frames:
            parts.append(f'<figure><img class="thumb" src="{uri}" alt="{html.escape(label)}">'
                         f"<figcaption>{html.escape(sweep)} {html.escape(label)}"
                         "</figcaption></figure>")
        parts.append("</div>")
    for n in notes:
        parts.append(f'<p class="missing">{html.escape(n)}</p>')
    return "".join(parts)
