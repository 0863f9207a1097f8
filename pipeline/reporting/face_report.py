"""The report's face-model section of one speaker: the displacers' fit and the demo videos.

Reads ``derived/<spk>/face_model.h5`` and ``reports/face/<spk>/face_demo.json``; returns HTML
(videos as relative links to the MP4 files beside the report, played by the browser's own
``<video>`` element; no script).
"""

from __future__ import annotations

import json
from html import escape as _esc
from pathlib import Path

import numpy as np

from pipeline.inventory import PARAMETERS

#: landmarks named in the table (MediaPipe numbering)
KEY_LANDMARKS = {61: "mouth corner (image left)", 291: "mouth corner (image right)",
                 13: "upper lip, inner middle", 14: "lower lip, inner middle",
                 0: "upper lip, outer middle", 17: "lower lip, outer middle", 152: "chin",
                 1: "nose tip"}


def esc(x) -> str:
    return _esc(str(x), quote=True)


def _f(x, nd=2) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.{nd}f}"


def _table(heads, rows) -> str:
    h = "".join(f"<th>{esc(x)}</th>" for x in heads)
    b = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="list"><tr>{h}</tr>{b}</table>'


def explained(motion, residual):
    """Share of a point's movement (mean squared distance from its mean) the fit explains."""
    m, r = np.asarray(motion, float), np.asarray(residual, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(m > 1e-9, 1.0 - (r / m) ** 2, np.nan)


def residual_summary(model: dict) -> dict:
    """Figures of the fit: per part, median / 90th percentile / max residual and the points."""
    out = {}
    f = model.get("frontal")
    if f is not None:
        r = np.asarray(f["residual_px"], float)
        out["frontal"] = {"median_px": float(np.nanmedian(r)),
                          "p90_px": float(np.nanpercentile(r, 90)), "max_px": float(np.nanmax(r)),
                          "frames": int(f["attrs"].get("n_frames_total", 0)),
                          "sweeps": int(f["attrs"].get("n_sweeps", 0)),
                          "corners_px": [float(r[61]), float(r[291])]}
    s = model.get("midsagittal")
    if s is not None:
        out["midsagittal"] = {role: {"residual_mm": float(res), "motion_mm": float(mot)}
                              for role, res, mot in zip(s["roles"], s["residual_mm"],
                                                        s["motion_mm"])}
    return out


def _residual_figure(f) -> str | None:
    """The neutral mesh, each landmark coloured by its residual (px), as a data URI."""
    try:
        from pipeline.reporting.report import _plt, fig_to_data_uri
    except ImportError:
        return None
    plt = _plt()
    N = np.asarray(f["neutral_px"], float)
    r = np.asarray(f["residual_px"], float)
    fig, ax = plt.subplots(figsize=(4.2, 4.2))
    ax.triplot(N[:, 0], N[:, 1], np.asarray(f["triangles"]), color="0.85", lw=0.4)
    sc = ax.scatter(N[:, 0], N[:, 1], c=r, s=9, cmap="viridis")
    fig.colorbar(sc, ax=ax, shrink=0.7, label="residual RMS (px)")
    ax.set_aspect("equal")
    ax.invert_yaxis()
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title("neutral mesh, fit residual per landmark", fontsize=9)
    fig.tight_layout()
    uri = fig_to_data_uri(fig)
    plt.close(fig)
    return uri


#: inline: the report's gallery style sizes thumbnails, not videos
ROW = '<div style="display:flex;flex-wrap:wrap;gap:10px;align-items:flex-end">'


def _video(rel: str, label: str, width: int = 320) -> str:
    return (f'<figure style="margin:0;width:auto"><video controls loop muted preload="metadata" width="{width}" '
            f'src="{esc(rel)}"></video><figcaption>{esc(label)}</figcaption></figure>')


def face_section_html(derived, reports, speaker: str) -> str:
    """The section's HTML (a heading of level 3 and its content)."""
    from pipeline.errors import PipelineError
    from pipeline.facemodel import load_face_model

    parts = ["<h3>Face model: displacers learnt from the recordings</h3>"]
    path = Path(derived) / speaker / "face_model.h5"
    if not path.is_file():
        return "".join(parts) + '<p class="missing">face_model.h5 missing.</p>'
    try:
        model = load_face_model(path)
    except PipelineError as e:
        return "".join(parts) + f'<p class="missing">face_model.h5 unreadable: {esc(e)}</p>'
    parts.append("<p>Each point (face-mesh landmark of the video, aligned on the upper face; "
                 "coil in the head frame) regressed on the six normalised parameters of the "
                 "same frames by least squares: neutral position plus one displacement per "
                 "parameter unit (seed 2.5's displacers). Residual: RMS over the frames of the "
                 "distance between the measured and the fitted point; explained: 1 - "
                 "residual&sup2; / movement&sup2;.</p>")
    f = model["frontal"]
    if f is None:
        parts.append(f'<p class="missing">No frontal part (side view only): '
                     f'{esc(model["frontal_reason"])}.</p>')
    else:
        summ = residual_summary(model)["frontal"]
        parts.append(f"<p>Frontal: {summ['frames']} frames of {summ['sweeps']} sweeps; "
                     f"residual over the 468 landmarks: median {_f(summ['median_px'])} px, "
                     f"90th percentile {_f(summ['p90_px'])} px, max {_f(summ['max_px'])} "
                     f"px.</p>")
        est = np.asarray(f["estimable"], bool)
        ex = explained(f["motion_px"], f["residual_px"])
        rows = []
        for i, name in KEY_LANDMARKS.items():
            d = f["displacers_px"][:, i]
            rows.append([f"{i} {esc(name)}", _f(f["motion_px"][i]), _f(f["residual_px"][i]),
                         _f(ex[i])] + [f"{d[j, 0]:+.1f}, {d[j, 1]:+.1f}" if est[j] else "–"
                                       for j in range(len(PARAMETERS))])
        parts.append(_table(["landmark", "movement px", "residual px", "explained"]
                            + [f"{p} (dx, dy px)" for p in PARAMETERS], rows))
        uri = _residual_figure(f)
        if uri:
            parts.append(f'<img class="fig" src="{uri}" alt="frontal residuals">')
    s = model["midsagittal"]
    if s is None:
        parts.append('<p class="missing">No midsagittal part (no articulator coils).</p>')
    else:
        est = np.asarray(s["estimable"], bool)
        ex = explained(s["motion_mm"], s["residual_mm"])
        rows = []
        for k, role in enumerate(s["roles"]):
            d = s["displacers_mm"][:, k]
            rows.append([esc(role), _f(s["motion_mm"][k]), _f(s["residual_mm"][k]), _f(ex[k])]
                        + [f"{d[j, 0]:+.1f}, {d[j, 1]:+.1f}" if est[j] else "–"
                           for j in range(len(PARAMETERS))])
        parts.append(_table(["coil", "movement mm", "residual mm", "explained"]
                            + [f"{p} (dx, dy mm)" for p in PARAMETERS], rows))
        missing = [p for p, e in zip(PARAMETERS, est) if not e]
        if missing:
            parts.append(f"<p>Not estimable (no variation in the data): "
                         f"{esc(', '.join(missing))}; their displacers are zero.</p>")
    parts.append(_videos_html(reports, speaker))
    return "".join(parts)


def _videos_html(reports, speaker: str) -> str:
    mpath = Path(reports) / "face" / speaker / "face_demo.json"
    if not mpath.is_file():
        return '<p class="missing">No demo videos (face_demo.json missing).</p>'
    try:
        man = json.loads(mpath.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        return f'<p class="missing">face_demo.json unreadable: {esc(e)}</p>'
    rel = f"face/{speaker}/"
    parts = ["<h4>Demo videos</h4>"]
    cmp = man.get("compare")
    if cmp:
        v = cmp.get("videos", {})
        parts.append(f"<p>Sweep {esc(cmp['sweep'])} (pattern {esc(cmp.get('pattern', ''))}, "
                     f"phones {esc(cmp.get('phones', ''))}, {_f(cmp.get('t_start_s'))}-"
                     f"{_f(cmp.get('t_end_s'))} s): the recorded video, the face model driven "
                     f"by the parameters measured in it, and the same phone chain with the "
                     f"same timing synthesized by the two models.</p>")
        figs = [_video(rel + v[k], label) for k, label in
                (("measured", "recorded video"), ("measured-tracks", "measured parameters"),
                 ("dominance", "dominance model"), ("pattern", "pattern selection model"))
                if k in v]
        parts.append(ROW + "".join(figs) + "</div>")
        for n in cmp.get("notes", []):
            parts.append(f'<p class="missing">{esc(n)}</p>')
    for ph in man.get("phrases", []):
        pho = " ".join(ln.split()[0] for ln in ph["pho"].splitlines() if ln.split())
        parts.append(f"<p>Phrase {esc(ph['name'])} (/{esc(pho)}/, {_f(ph['duration_s'])} s, "
                     f"{ph['n_frames']} frames):</p>")
        parts.append(ROW + "".join(
            _video(rel + f, f"{m} model") for m, f in ph["videos"].items()) + "</div>")
        for n in ph.get("notes", []):
            parts.append(f'<p class="missing">{esc(n)}</p>')
    r = man.get("render", {})
    if r.get("frames"):
        parts.append(f"<p>Drawing: {r['frames']} frames at {man['size'][0]}x{man['size'][1]}, "
                     f"{_f(r['frames_per_cpu_s'], 0)} frames per CPU second of the renderer "
                     f"(H.264 encoding in ffmpeg's own process not included).</p>")
    return "".join(parts)
