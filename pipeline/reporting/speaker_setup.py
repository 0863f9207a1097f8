"""The report's section on a speaker's set-up: reference frame, calibration, lip-width source.

Per speaker, from ``reference.json``, ``calibration.json``, the head-corrected sweeps' QC and
the parameters files: how head motion was removed (method, angle, the sweeps' spread around
it, the 3D references' residuals), which constants equations 3b-3e used (estimated, from the
session, or the seed's, with the estimates' spread beside the seed's values), where LipW came
from (video, coils, none), and the normalisation's flags. :func:`speaker_setup` returns the
data, :func:`speaker_setup_html` the HTML.
"""

from __future__ import annotations

import json
from html import escape
from pathlib import Path

import numpy as np


def _load_json(path):
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _qc_scalars(path) -> dict:
    """The QC scalars of a head-corrected sweep file (its ``/qc`` JSON attribute only: the
    arrays and positions are not read)."""
    import h5py

    with h5py.File(path, "r") as f:
        return json.loads(f["qc"].attrs.get("qc_json", "{}")) if "qc" in f else {}


def speaker_setup(derived, speaker: str) -> dict:
    """The data of the section (JSON-able)."""
    from pipeline.sweep import read_stage_h5, read_status

    d = Path(derived) / speaker
    ref = _load_json(d / "reference.json") or {}
    cal = _load_json(d / "calibration.json") or {}
    norm = _load_json(d / "normalisation.json") or {}
    deviations, residual_p99, anatomy_rejections = [], {}, []
    for f in sorted((d / "headcorrect").glob("*.h5")):
        try:
            st = read_status(f)
        except Exception:  # an unreadable file is the coverage table's to report
            continue
        if st["status"] != "ok":
            if "anatomy check" in st.get("reason", ""):
                anatomy_rejections.append({"sweep": f.stem, "reason": st["reason"]})
            continue
        qc = _qc_scalars(f)
        if qc.get("deviation_from_reference_deg") is not None:
            deviations.append(float(qc["deviation_from_reference_deg"]))
        for r, v in (qc.get("residual_per_reference_mm") or {}).items():
            if v.get("p99_mm") is not None:
                residual_p99.setdefault(r, []).append(float(v["p99_mm"]))
    lipw = {}
    for f in sorted((d / "parameters").glob("*.h5")):
        try:
            data, st = read_stage_h5(f)
        except Exception:  # an unreadable file is the coverage table's to report
            continue
        if data is None:
            continue
        src = data["attrs"].get("lipw_source", "video" if data["attrs"].get(
            "lipw_status") == "ok" else "none")
        lipw[src] = lipw.get(src, 0) + 1
    dev = np.asarray(deviations, float)
    return {
        "speaker": speaker,
        "reference_method": ref.get("method", "?"),
        "reference_angle_deg": ref.get("angle_deg"),
        "reference_source": ref.get("source", "rest or bite-plate trials"
                                    if ref.get("method") not in ("none", None) else ""),
        "reference_frame": ref.get("frame", ""),
        "reference_roles": ref.get("reference_roles"),
        "sweep_deviation_deg": ({"n": int(dev.size), "median": float(np.median(dev)),
                                 "max_abs": float(np.max(np.abs(dev)))} if dev.size else None),
        "residual_p99_mm": {r: float(np.max(v)) for r, v in residual_p99.items()},
        "anatomy_rejections": anatomy_rejections,
        "calibration": {"mode": cal.get("mode"), "values": cal.get("values", {}),
                        "source": cal.get("source", {}), "seed": cal.get("seed", {}),
                        "estimates": cal.get("estimates", {}), "flags": cal.get("flags", []),
                        "n_tokens": cal.get("n_tokens")},
        "lipw_source": lipw,
        "neutral_source": norm.get("neutral_source"),
        "normalisation_flags": norm.get("flags", []),
    }


def _f(x, nd=3):
    if x is None:
        return "–"
    try:
        return f"{float(x):.{nd}f}"
    except (TypeError, ValueError):
        return escape(str(x))


def speaker_setup_html(info: dict) -> str:
    """HTML of the section from :func:`speaker_setup`'s data."""
    e = escape
    out = []
    m = info["reference_method"]
    line = f"<p>Head correction: <b>{e(str(m))}</b>"
    if info["reference_angle_deg"] is not None:
        line += f", reference angle {_f(info['reference_angle_deg'], 2)}&deg;"
    if info["reference_source"]:
        line += f" (from {e(info['reference_source'])})"
    if info["reference_frame"]:
        line += f"; frame: {e(info['reference_frame'])}"
    if info["reference_roles"]:
        line += f"; references {e(', '.join(info['reference_roles']))}"
    out.append(line + ".</p>")
    dev = info["sweep_deviation_deg"]
    if dev:
        out.append(f"<p>Sweeps' mean head angle against it: median {_f(dev['median'], 2)}&deg;, "
                   f"largest {_f(dev['max_abs'], 2)}&deg; ({dev['n']} sweeps).</p>")
    if info["residual_p99_mm"]:
        out.append("<p>3D reference residual (p99, worst sweep): " + ", ".join(
            f"{e(r)} {_f(v, 2)} mm" for r, v in info["residual_p99_mm"].items()) + ".</p>")
    if info["anatomy_rejections"]:
        out.append(f'<p class="missing">{len(info["anatomy_rejections"])} sweeps failed the '
                   f'anatomy check; first: {e(info["anatomy_rejections"][0]["reason"])}</p>')
    cal = info["calibration"]
    rows = []
    for k, v in cal["values"].items():
        est = cal["estimates"].get(k) or {}
        spread = ""
        if est.get("se") is not None:
            spread = f"&plusmn;{_f(est['se'])}"
            if est.get("loo_range"):
                spread += f" (leave-one-sweep-out {_f(est['loo_range'][0])}&ndash;" \
                          f"{_f(est['loo_range'][1])})"
        rows.append(f"<tr><td>{e(k)}</td><td>{_f(v)}</td><td>{e(cal['source'].get(k, '?'))}"
                    f"</td><td>{spread}</td><td>{_f(cal['seed'].get(k))}</td></tr>")
    if rows:
        out.append("<p>Calibration of equations 3b&ndash;3e (mode "
                   f"{e(str(cal['mode']))}, {e(str(cal['n_tokens']))} tokens):</p>"
                   '<table class="list"><thead><tr><th>constant</th><th>used</th>'
                   "<th>source</th><th>estimate spread</th><th>seed</th></tr></thead><tbody>"
                   + "".join(rows) + "</tbody></table>")
    else:
        out.append('<p class="missing">No calibration.json.</p>')
    for f in cal["flags"]:
        out.append(f'<p class="warn">calibration: {e(f)}</p>')
    src = info["lipw_source"]
    out.append("<p>LipW source: " + (", ".join(f"{e(k)} ({n} sweeps)" for k, n in
                                              sorted(src.items())) or "no parameters files")
               + ".</p>")
    if info["neutral_source"]:
        out.append(f"<p>Neutral positions: {e(info['neutral_source'])}.</p>")
    for f in info["normalisation_flags"]:
        out.append(f'<p class="warn">normalisation: {e(f)}</p>')
    return "".join(out)
