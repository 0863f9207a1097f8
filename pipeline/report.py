"""The HTML report (issue 6, item 3) and the check against the virtual speaker's truth.

``reports/index.html`` is one self-contained file: CSS inline, figures inlined as base64 PNG,
no scripts, no external URLs; the only links are anchors inside the page and relative links to
the full-size QA plots beside it. Per speaker:

1. corpus coverage: the 9 x 15 grid of patterns (present / rejected / not recorded), every
   rejected sweep once with the first stage that rejected it and why, and missing lip width as
   warnings (read from the per-sweep status records of derived/<spk>/<stage>/*.h5);
2. the normalisation anchors per parameter;
3. the pattern database as 9 x 15 heat maps per parameter, P(C|V) and P(V|C);
4. fitted I and D per viseme, least squares and the seed's random search;
5. measured vs predicted targets (equation 2 on the database's chains);
6. the evaluation table and plot;
7. beyond the seed (its section 5): PCA of the corrected coil data vs the six parameters, and
   video lip width vs articulograph lip protrusion;
8. in demo mode, the check against the ground truth (demo_check.json);
9. the QA plots as a gallery of thumbnails linking to the full plots.

Everything may be missing or rejected: a section says what is missing instead of failing.
"""

from __future__ import annotations

import base64
import html
import io
import json
import logging
import os
from pathlib import Path

import numpy as np

from pipeline.inventory import (CONSONANT_IDS, PARAM_RANGE, PARAMETERS, PATTERN_IDS, VISEME_IDS,
                                VOWEL_IDS, VOWELS)

log = logging.getLogger("pipeline.report")

STAGE_ORDER = ("ingest", "headcorrect", "lipwidth", "segments", "parameters", "targets")
#: Issue 6 tolerances for the demo check.
TOL_DB_RMSE = 0.02
TOL_HEAD_RMS_MM = 0.25
TOL_LIPW_MEDIAN_PX = 1.0
#: At most this many samples per sweep enter the PCA (every k-th sample).
PCA_SAMPLES_PER_SWEEP = 150


# ---------------------------------------------------------------------------------------------
# small helpers


def esc(x) -> str:
    return html.escape(str(x), quote=True)


def fmt(x, nd: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        if not np.isfinite(x):
            return "–"
        return f"{x:.{nd}g}" if abs(x) >= 1e4 or (x and abs(x) < 1e-3) else f"{x:.{nd}f}"
    return esc(x)


def fig_to_data_uri(fig, dpi: int = 72) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def png_file_to_data_uri(path, max_width: int | None = None, thumbnail: bool = False
                         ) -> str | None:
    """A PNG file as a data URI, downscaled to ``max_width`` px when given (cv2).

    thumbnail: decode at a quarter size when that is still wide enough and embed as JPEG: the
    135 QA thumbnails took 4 s as full decodes plus PNG encodes, 1.5 s this way.
    """
    p = Path(path)
    if not p.is_file():
        return None
    data = p.read_bytes()
    if max_width:
        import cv2

        buf = np.frombuffer(data, np.uint8)
        img = None
        if thumbnail:
            img = cv2.imdecode(buf, cv2.IMREAD_REDUCED_COLOR_4)
            if img is not None and img.shape[1] < max_width:
                img = None
        if img is None:
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        if img is None:
            return None
        h, w = img.shape[:2]
        if w > max_width:
            img = cv2.resize(img, (max_width, int(round(h * max_width / w))),
                             interpolation=cv2.INTER_AREA)
        if thumbnail:
            ok, enc = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
            if not ok:
                return None
            return "data:image/jpeg;base64," + base64.b64encode(enc.tobytes()).decode("ascii")
        ok, enc = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 6])
        if not ok:
            return None
        data = enc.tobytes()
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _table(headers, rows, cls: str = "") -> str:
    out = [f'<table class="{cls}"><thead><tr>']
    out += [f"<th>{esc(h)}</th>" for h in headers]
    out.append("</tr></thead><tbody>")
    for r in rows:
        out.append("<tr>" + "".join(c if isinstance(c, str) and c.startswith("<td")
                                    else f"<td>{c}</td>" for c in r) + "</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _img(uri: str | None, alt: str, cls: str = "fig") -> str:
    if not uri:
        return f'<p class="missing">figure not available: {esc(alt)}</p>'
    return f'<img class="{cls}" src="{uri}" alt="{esc(alt)}">'


# ---------------------------------------------------------------------------------------------
# statuses and coverage


def sweep_statuses(derived, speaker: str) -> dict:
    """``{sweep: {stage: status dict}}`` from derived/<spk>/<stage>/*.h5 (unreadable files
    count as rejected with the read error as reason)."""
    from pipeline.errors import PipelineError
    from pipeline.sweep import read_status

    out: dict = {}
    base = Path(derived) / speaker
    for stage in STAGE_ORDER:
        for f in sorted((base / stage).glob("*.h5")):
            if f.name.startswith("."):
                continue
            try:
                st = read_status(f)
            except (PipelineError, OSError) as e:
                st = {"status": "rejected", "stage": stage, "reason": f"unreadable: {e}",
                      "name": f.stem, "info": {}}
            out.setdefault(f.stem, {})[stage] = st
    return out


def first_rejection(stages: dict):
    """``(stage, reason)`` of the first stage (in pipeline order) that rejected the sweep, or
    None. Lip width ``missing`` is not a rejection (the sweep goes on without LipW)."""
    for s in STAGE_ORDER:
        st = stages.get(s)
        if st is not None and st["status"] == "rejected":
            return s, st.get("reason", "")
    return None


def _patterns_from_sessions(statuses: dict, derived=None) -> dict:
    """sweep -> pattern from the session.yaml named in the records' input hashes (relative
    paths are the workflow's: tried as given, then beside the derived folder)."""
    from pipeline.session import load_session, sweep_sheet

    seen, out = set(), {}
    for stages in statuses.values():
        for st in stages.values():
            for p in (st.get("info") or {}).get("inputs", {}) or {}:
                if str(p).endswith("session.yaml") and p not in seen:
                    seen.add(p)
                    path = Path(p)
                    if not path.is_file() and derived is not None and not path.is_absolute():
                        path = Path(derived).resolve().parent / p
                    try:
                        for r in sweep_sheet(load_session(path)):
                            if r.get("pattern"):
                                out[r["sweep"]] = r["pattern"]
                    except Exception as e:  # a moved or changed session must not stop the report
                        log.debug("session %s: %s", p, e)
    return out


def sweep_patterns(derived, speaker: str, statuses: dict, db=None, sessions=None) -> dict:
    """sweep -> pattern id, from (first found) the targets/segments attrs, the pattern DB's
    sweep table, the session file(s), a pattern id inside the sweep id."""
    from pipeline.errors import PipelineError
    from pipeline.sweep import read_stage_h5

    out = {}
    base = Path(derived) / speaker
    for sw, stages in statuses.items():
        pat = next((st.get("info", {}).get("pattern") for st in stages.values()
                    if (st.get("info") or {}).get("pattern") in PATTERN_IDS), None)
        if pat:
            out[sw] = pat
            continue
        for stage in ("targets", "segments"):
            if stages.get(stage, {}).get("status") == "ok":
                try:
                    data, _ = read_stage_h5(base / stage / f"{sw}.h5")
                    pat = (data or {}).get("attrs", {}).get("pattern")
                except (PipelineError, OSError):
                    pat = None
                if pat in PATTERN_IDS:
                    out[sw] = pat
                    break
    if db is not None:
        for ci in range(len(CONSONANT_IDS)):
            for vi in range(len(VOWEL_IDS)):
                s = str(db.sweep[ci, vi])
                if s and s not in out:
                    out[s] = f"{CONSONANT_IDS[ci]}-{VOWEL_IDS[vi]}"
    rest = [s for s in statuses if s not in out]
    if rest:
        from_sessions = sessions if sessions is not None else \
            _patterns_from_sessions(statuses, derived)
        by_len = sorted(PATTERN_IDS, key=len, reverse=True)
        for s in rest:
            if from_sessions.get(s) in PATTERN_IDS:
                out[s] = from_sessions[s]
                continue
            toks = s.replace(".", "_").split("_")
            hit = next((p for p in by_len if p in toks), None)
            if hit:
                out[s] = hit
    return out


def coverage(statuses: dict, patterns: dict, db=None) -> dict:
    """Grid state per pattern and the rejection and warning lists.

    ``grid[c][v]`` is ``present`` (a usable sweep), ``rejected`` (recorded, every sweep
    rejected), ``absent`` (not recorded); ``hole`` when the DB lists it as a hole."""
    grid = {p: "absent" for p in PATTERN_IDS}
    rejections, warnings = [], []
    for sw in sorted(statuses):
        stages = statuses[sw]
        pat = patterns.get(sw, "")
        rej = first_rejection(stages)
        if rej:
            rejections.append({"sweep": sw, "pattern": pat, "stage": rej[0], "reason": rej[1]})
            if pat in grid and grid[pat] == "absent":
                grid[pat] = "rejected"
        else:
            complete = all(stages.get(s, {}).get("status") == "ok"
                           for s in ("headcorrect", "segments", "parameters", "targets"))
            if pat in grid and complete:
                grid[pat] = "present"
            lw = stages.get("lipwidth")
            if lw is None or lw["status"] == "missing":
                warnings.append({"sweep": sw, "pattern": pat,
                                 "reason": (lw or {}).get("reason", "no lip width output")})
    if db is not None:
        for ci, c in enumerate(CONSONANT_IDS):
            for vi, v in enumerate(VOWEL_IDS):
                p = f"{c}-{v}"
                if db.present[ci, vi] and grid[p] == "absent":
                    grid[p] = "present"
                elif not db.present[ci, vi] and grid[p] == "present":
                    grid[p] = "hole"  # all stages ok but the DB did not take it
    return {"grid": grid, "rejections": rejections, "warnings": warnings,
            "n_sweeps": len(statuses),
            "n_present": sum(v == "present" for v in grid.values()),
            "n_rejected": sum(v == "rejected" for v in grid.values()),
            "n_absent": sum(v == "absent" for v in grid.values())}


def sweep_flags(derived, speaker: str) -> list[dict]:
    """What was repaired or flagged in sweeps that were not rejected (issue 7): reader
    warnings, head correction's repairs (spikes, lost-coil codes), filled and left gaps, lip
    width warnings. ``[{"sweep", "stage", "what"}]``, one row per finding."""
    import json

    import h5py

    rows = []
    base = Path(derived) / speaker
    for f in sorted((base / "headcorrect").glob("*.h5")):
        if f.name.startswith("."):
            continue
        try:
            with h5py.File(f, "r") as h:
                if h.attrs.get("status") != "ok":
                    continue
                attrs = json.loads(h.attrs.get("attrs_json", "{}"))
                qc = json.loads(h["qc"].attrs.get("qc_json", "{}")) if "qc" in h else {}
        except (OSError, ValueError, KeyError):
            continue
        for w in attrs.get("warnings") or []:
            rows.append({"sweep": f.stem, "stage": "ingest", "what": str(w)})
        by = {}
        for r in qc.get("repairs") or []:
            by.setdefault((r["kind"], r["role"]), []).append(r)
        for (kind, role), rs in by.items():
            times = ", ".join(f"{r['start_s']:.3f}-{r['end_s']:.3f} s" for r in rs[:6])
            what = {"spike": f"{len(rs)} spike(s) on {role} removed and filled",
                    "zeros": f"{role} read (0, 0) (lost coil): masked",
                    "constant": f"{role} frozen at a constant code (lost coil): masked"}.get(
                        kind, f"{kind} on {role}")
            rows.append({"sweep": f.stem, "stage": "headcorrect", "what": f"{what}: {times}"})
        if qc.get("gaps_filled"):
            rows.append({"sweep": f.stem, "stage": "headcorrect",
                         "what": f"{qc['gaps_filled']} gap(s) filled "
                                 f"({qc.get('gap_samples_filled', '?')} samples)"})
        for g in qc.get("gaps_left_list") or []:
            rows.append({"sweep": f.stem, "stage": "headcorrect",
                         "what": f"gap left on {g['role']}: {g['start_s']:.3f}-"
                                 f"{g['end_s']:.3f} s (longer than max_gap_s)"})
    for f in sorted((base / "lipwidth").glob("*.h5")):
        if f.name.startswith("."):
            continue
        try:
            with h5py.File(f, "r") as h:
                if h.attrs.get("status") != "ok":
                    continue
                attrs = json.loads(h.attrs.get("attrs_json", "{}"))
        except (OSError, ValueError):
            continue
        for w in attrs.get("warnings") or []:
            rows.append({"sweep": f.stem, "stage": "lipwidth", "what": str(w)})
    return rows


def sweep_flags_html(rows: list[dict]) -> str:
    if not rows:
        return "<p>Nothing was repaired or flagged in the sweeps kept.</p>"
    return (f"<h4>Repaired or flagged, kept ({len(rows)})</h4>"
            + _table(["sweep", "stage", "what"],
                     [[esc(r["sweep"]), esc(r["stage"]), esc(r["what"])] for r in rows], "list"))


def coverage_html(cov: dict, db=None, qa_links: dict | None = None) -> str:
    qa_links = qa_links or {}
    reasons = {}
    for r in cov["rejections"]:
        reasons.setdefault(r["pattern"], r["stage"])
    lip_warn = {w["pattern"] for w in cov["warnings"]}
    out = ['<table class="grid"><thead><tr><th></th>']
    out += [f'<th title="{esc(VOWELS[v][0])}">{esc(v)}</th>' for v in VOWEL_IDS]
    out.append("</tr></thead><tbody>")
    for c in CONSONANT_IDS:
        out.append(f"<tr><th>{esc(c)}</th>")
        for v in VOWEL_IDS:
            p = f"{c}-{v}"
            state = cov["grid"][p]
            label = {"present": "ok", "rejected": reasons.get(p, "rej"), "absent": "·",
                     "hole": "hole"}[state]
            if state == "present" and p in lip_warn:
                label = "ok, no LipW"
                state = "warn"
            title = p + (f": {db.holes[p]}" if db is not None and p in db.holes else "")
            cell = esc(label)
            if p in qa_links:
                cell = f'<a href="{esc(qa_links[p])}">{cell}</a>'
            out.append(f'<td class="{state}" title="{esc(title)}">{cell}</td>')
        out.append("</tr>")
    out.append("</tbody></table>")
    out.append('<p class="legend"><span class="present">ok</span> usable sweep '
               '<span class="warn">ok, no LipW</span> no lip width '
               '<span class="rejected">stage</span> every sweep rejected (first rejecting stage) '
               '<span class="hole">hole</span> not in the database '
               '<span class="absent">·</span> not recorded</p>')
    out.append(f"<p>{cov['n_sweeps']} sweeps; {cov['n_present']} of 135 patterns present, "
               f"{cov['n_rejected']} rejected, {cov['n_absent']} not recorded.</p>")
    if cov["rejections"]:
        by_stage = {}
        for r in cov["rejections"]:
            by_stage[r["stage"]] = by_stage.get(r["stage"], 0) + 1
        out.append(f"<h4>Rejected sweeps ({len(cov['rejections'])}: "
                   + ", ".join(f"{n} at {esc(s)}" for s, n in by_stage.items()) + ")</h4>")
        out.append(_table(["sweep", "pattern", "first rejecting stage", "reason"],
                          [[esc(r["sweep"]), esc(r["pattern"]), esc(r["stage"]),
                            esc(r["reason"])] for r in cov["rejections"]], "list"))
    else:
        out.append("<p>No sweep was rejected.</p>")
    if cov["warnings"]:
        # many sweeps usually share one reason (no video at all): one row per reason
        groups: dict = {}
        for w in cov["warnings"]:
            groups.setdefault(w["reason"], []).append(w["sweep"])
        out.append(f"<h4>Warnings: sweeps without lip width ({len(cov['warnings'])})</h4>")
        out.append(_table(["reason", "sweeps", "which"],
                          [[esc(reason), str(len(sw)), esc(", ".join(sw))]
                           for reason, sw in groups.items()], "list"))
    return "".join(out)


# ---------------------------------------------------------------------------------------------
# normalisation


def normalisation_html(norm: dict | None) -> str:
    if not norm:
        return '<p class="missing">normalisation.json missing or unreadable.</p>'
    params = norm.get("parameters", norm)
    rows = []
    for p in PARAMETERS:
        m = params.get(p) if isinstance(params, dict) else None
        if not isinstance(m, dict):
            rows.append([esc(p), '<td class="missing" colspan="5">no mapping</td>'])
            continue
        anchors = m.get("raw_at", {})
        if isinstance(anchors, dict):
            a = ", ".join(f"{k}: {fmt(v)}" for k, v in
                          sorted(anchors.items(), key=lambda kv: float(kv[0])))
        else:
            a = esc(anchors)
        set_by = m.get("set_by", {})
        sb = ", ".join(f"{k}: {v}" for k, v in sorted(set_by.items())) \
            if isinstance(set_by, dict) else ""
        bad = "" if m.get("usable", True) else f' <b>unusable: {esc(m.get("reason", ""))}</b>'
        rows.append([esc(p), esc(m.get("scheme", "")), esc(m.get("units", "")), a,
                     fmt(m.get("neutral")), esc(sb) + bad])
    return _table(["parameter", "scheme", "raw units", "raw value at normalised anchor",
                   "neutral (raw)", "set by sweeps"], rows, "list")


# ---------------------------------------------------------------------------------------------
# pattern database, models, predictions


def db_heatmaps_uri(db) -> str:
    """Two 9 x 15 heat maps per parameter (P(C|V), P(V|C)) on the parameter's fixed range."""
    plt = _plt()
    fig, axes = plt.subplots(3, 4, figsize=(17, 10.5))
    fig.subplots_adjust(left=0.04, right=0.97, top=0.92, bottom=0.06, hspace=0.45, wspace=0.25)
    cmap = plt.get_cmap("viridis").with_extremes(bad="#dddddd")
    for i, p in enumerate(PARAMETERS):
        lo, hi = PARAM_RANGE[p]
        pair = axes[i // 2, 2 * (i % 2):2 * (i % 2) + 2]
        for ax, (tab, name) in zip(pair, ((db.P_CV, "P(C|V)"), (db.P_VC, "P(V|C)"))):
            im = ax.imshow(np.ma.masked_invalid(tab[p]), cmap=cmap, vmin=lo, vmax=hi,
                           aspect="auto")
            ax.set_title(f"{p}  {name}", fontsize=10)
            ax.set_xticks(range(len(VOWEL_IDS)), VOWEL_IDS, fontsize=7, rotation=90)
            ax.set_yticks(range(len(CONSONANT_IDS)), CONSONANT_IDS, fontsize=7)
        fig.colorbar(im, ax=list(pair), shrink=0.9, pad=0.02, label=f"{p} (normalised)")
    fig.suptitle(f"pattern database of {db.speaker}: rows consonant, columns vowel "
                 "(grey: hole)")
    return fig_to_data_uri(fig)


def _by_viseme(x, visemes):
    """A per-viseme vector in VISEME_IDS order from a list (in ``visemes`` order) or a dict."""
    if isinstance(x, dict):
        return np.array([np.nan if x.get(v) is None else float(x[v]) for v in VISEME_IDS])
    x = np.asarray(x, float)
    if len(x) != len(visemes):
        return None
    pos = {v: i for i, v in enumerate(visemes)}
    return np.array([x[pos[v]] if v in pos else np.nan for v in VISEME_IDS])


def load_model_doc(path) -> dict | None:
    """``{param: {"I": (24,), "D": (24,), "identifiable": (24,) or None, "rmse", "sse", ...}}``
    in VISEME_IDS order. Reads with ``pipeline.fit.load_model`` (the HDF5, else its JSON
    twin); falls back to the plain JSON twin (``dominance.h5`` -> ``dominance.json``)."""
    p = Path(path)
    cands = [c for c in (p, p.with_suffix(".json")) if c.is_file()]
    try:
        from pipeline.fit import load_model
    except ImportError:
        load_model = None
    if load_model is not None:
        for cand in cands:
            try:
                m = load_model(cand)
            except Exception as e:  # not a model file: try the next form
                log.warning("%s: %s", cand, e)
                continue
            out = {}
            for prm in PARAMETERS:
                if prm not in m.I:
                    continue
                rec = {k: v for k, v in (m.fits.get(prm) or {}).items()
                       if not isinstance(v, (list, dict, np.ndarray))}
                ident = (m.fits.get(prm) or {}).get("identifiable")
                rec.update(I=np.asarray(m.I[prm], float), D=np.asarray(m.D[prm], float),
                           identifiable=None if ident is None else np.asarray(ident, bool))
                out[prm] = rec
            if out:
                return out
    for cand in cands:
        if cand.suffix != ".json":
            continue
        try:
            doc = json.loads(cand.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            log.warning("%s: %s", cand, e)
            continue
        params = doc.get("parameters", doc) if isinstance(doc, dict) else {}
        visemes = list(doc.get("visemes", VISEME_IDS))
        out = {}
        for prm in PARAMETERS:
            m = params.get(prm) if isinstance(params, dict) else None
            if not isinstance(m, dict) or "I" not in m or "D" not in m:
                continue
            I, D = _by_viseme(m["I"], visemes), _by_viseme(m["D"], visemes)
            if I is None or D is None:
                continue
            ident = m.get("identifiable")
            ident = _by_viseme(ident, visemes) if ident is not None else None
            out[prm] = {**{k: v for k, v in m.items() if not isinstance(v, (list, dict))},
                        "I": I, "D": D,
                        "identifiable": None if ident is None else ident.astype(bool)}
        if out:
            return out
    return None


def predict_db(db, I, D, param: str):
    """``(measured, predicted, role)`` for the database's targets of ``param``: equation 2 on
    each pattern's chain [C, V] * 4 at the syllable's C and V positions."""
    from pipeline.dominance import dominance_targets

    c, v, role, y = db.targets(param)
    if y.size == 0:
        return y, y, role
    nc = len(CONSONANT_IDS)
    chains = np.empty((c.size, 8), int)
    chains[:, 0::2] = c[:, None]
    chains[:, 1::2] = nc + v[:, None]
    pos = 2 * (int(db.syllable) - 1) + role
    T = dominance_targets(chains, I, D)
    return y, T[np.arange(c.size), pos], role


def models_uri(models: dict) -> str:
    """Bars of I and D per viseme and parameter, one colour per fit."""
    plt = _plt()
    fig, axes = plt.subplots(6, 2, figsize=(14, 14))
    fig.subplots_adjust(left=0.05, right=0.99, top=0.98, bottom=0.04, hspace=0.6, wspace=0.12)
    names = list(models)
    width = 0.8 / max(1, len(names))
    x = np.arange(len(VISEME_IDS))
    colours = ["#1f77b4", "#ff7f0e", "#2ca02c"]
    for i, p in enumerate(PARAMETERS):
        for j, key in enumerate(("I", "D")):
            ax = axes[i, j]
            for k, n in enumerate(names):
                m = models[n].get(p) if models[n] else None
                if m is None:
                    continue
                bars = ax.bar(x + (k - (len(names) - 1) / 2) * width, m[key], width, label=n,
                              color=colours[k % 3])
                ident = m.get("identifiable")
                if key == "D" and ident is not None and len(ident) == len(bars):
                    for b, ok in zip(bars, ident):
                        if not ok:  # the data do not pin this dominance down
                            b.set_alpha(0.35)
                            b.set_hatch("//")
            ax.axvline(len(CONSONANT_IDS) - 0.5, color="#999", lw=0.8)
            ax.set_xticks(x, VISEME_IDS, fontsize=7, rotation=90)
            ax.set_title(f"{p}: {'ideal I' if key == 'I' else 'dominance D'}", fontsize=10)
            ax.set_ylim(*((-0.05, 1.05) if key == "D" else
                          (PARAM_RANGE[p][0] - 0.3, PARAM_RANGE[p][1] + 0.3)))
            ax.grid(True, axis="y", lw=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=8)
    return fig_to_data_uri(fig)


def models_table(models: dict) -> str:
    rows = []
    for p in PARAMETERS:
        row = [esc(p)]
        for n, m in models.items():
            mm = (m or {}).get(p, {})
            row += [fmt(mm.get("rmse")), fmt(mm.get("sse"))]
        rows.append(row)
    heads = ["parameter"] + [f"{n} {k}" for n in models for k in ("RMSE", "SSE")]
    return _table(heads, rows, "list")


def measured_vs_predicted(db, models: dict):
    """``(uri, rows)``: scatter per parameter and RMSE / r per model."""
    from pipeline.pca import pearson

    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(13, 8.5))
    fig.subplots_adjust(left=0.06, right=0.98, top=0.95, bottom=0.07, hspace=0.3, wspace=0.3)
    rows = []
    marks = {0: "o", 1: "^"}
    colours = ["#1f77b4", "#ff7f0e", "#2ca02c"]
    for ax, p in zip(axes.ravel(), PARAMETERS):
        lo, hi = PARAM_RANGE[p]
        ax.plot([lo, hi], [lo, hi], color="#999", lw=0.8)
        row = [esc(p)]
        for k, (n, m) in enumerate(models.items()):
            if not m or p not in m:
                row += ["–", "–"]
                continue
            y, t, role = predict_db(db, m[p]["I"], m[p]["D"], p)
            ok = np.isfinite(y) & np.isfinite(t)
            rmse = float(np.sqrt(np.mean((y[ok] - t[ok]) ** 2))) if ok.any() else np.nan
            r, _ = pearson(y, t)
            row += [fmt(rmse), fmt(r)]
            for rl in (0, 1):
                s = ok & (role == rl)
                ax.scatter(y[s], t[s], s=10, marker=marks[rl], color=colours[k % 3], alpha=0.7,
                           label=f"{n} {'C' if rl == 0 else 'V'}")
        ax.set_xlim(lo - 0.1, hi + 0.1)
        ax.set_ylim(lo - 0.1, hi + 0.1)
        ax.set_aspect("equal")
        ax.set_title(p)
        ax.set_xlabel("measured (database)")
        ax.set_ylabel("predicted (equation 2)")
        rows.append(row)
    axes.ravel()[0].legend(fontsize=7)
    return fig_to_data_uri(fig), rows


# ---------------------------------------------------------------------------------------------
# evaluation


def evaluation_html(derived, reports, speaker: str) -> str:
    d = Path(derived) / speaker
    out = []
    csv = d / "evaluation.csv"
    try:  # the evaluation says why it has no rows (nothing left to evaluate)
        no_data = json.loads((d / "evaluation.json").read_text(encoding="utf-8")).get("no_data")
    except (OSError, ValueError, AttributeError):
        no_data = None
    if no_data:
        out.append(f'<p class="missing">Evaluation: {esc(no_data)}.</p>')
    if csv.is_file():
        try:
            import pandas as pd

            df = pd.read_csv(csv)
            cols = {c.lower(): c for c in df.columns}
            piv = None
            pcol = cols.get("param") or cols.get("parameter")
            mcol = cols.get("model")
            vcol = cols.get("rmse")
            if pcol and mcol and vcol:
                idx = [pcol] + [c for c in df.columns
                                if c.lower() in ("scheme", "cv", "fold_scheme")]
                try:
                    piv = df.pivot_table(index=idx, columns=mcol, values=vcol, aggfunc="mean")
                except (ValueError, TypeError):
                    piv = None
            if piv is not None:
                out.append("<p>RMSE (normalised units) per parameter and model on held-out "
                           "patterns:</p>")
                icol = cols.get("in_sample")
                if icol is not None:
                    scol = cols.get("scheme")
                    sch = df[scol] if scol else [""] * len(df)
                    ins = sorted({f"{m} ({s})" if s else str(m)
                                  for m, s, f in zip(df[mcol], sch, df[icol])
                                  if str(f).lower() in ("true", "1")})
                    if ins:
                        out.append(f"<p>In-sample (not held out, evaluated as fitted): "
                                   f"{esc(', '.join(ins))}.</p>")
                out.append(piv.to_html(float_format=lambda v: f"{v:.4f}", classes="list",
                                       border=0))
            show = df if len(df) <= 300 else df.head(300)
            out.append(f"<details><summary>evaluation.csv ({len(df)} rows)</summary>"
                       + show.to_html(index=False, classes="list", border=0,
                                      float_format=lambda v: f"{v:.4g}") + "</details>")
        except Exception as e:  # a malformed CSV: say so
            out.append(f'<p class="missing">evaluation.csv unreadable: {esc(e)}</p>')
    else:
        out.append('<p class="missing">evaluation.csv missing.</p>')
    png = Path(reports) / "figures" / speaker / "evaluation.png"
    out.append(_img(png_file_to_data_uri(png, max_width=1200), f"evaluation plot {png}"))
    return "".join(out)


# ---------------------------------------------------------------------------------------------
# beyond the seed: PCA and lip width vs protrusion


def gather_coil_samples(derived, speaker: str, statuses: dict, norm: dict | None) -> dict:
    """Samples of the head-corrected coils with the parameters at the same times, and the lip
    width / lip x pairs at the LipW target frames. Only sweeps whose stages are ok."""
    from pipeline.errors import PipelineError
    from pipeline.pca import coil_features
    from pipeline.qa import normalise_values
    from pipeline.sweep import read_stage_h5, read_sweep

    base = Path(derived) / speaker
    X, P, names = [], {p: [] for p in PARAMETERS}, None
    lw_t, ulx_t, llx_t, lipw_norm_t = [], [], [], []
    lw_s, ulx_s, llx_s = [], [], []
    n_sweeps = 0
    for sw, stages in sorted(statuses.items()):
        if any(stages.get(s, {}).get("status") != "ok" for s in ("headcorrect", "parameters")):
            continue
        try:
            sweep, _ = read_sweep(base / "headcorrect" / f"{sw}.h5")
            par, _ = read_stage_h5(base / "parameters" / f"{sw}.h5")
        except (PipelineError, OSError, KeyError):
            continue
        if sweep is None or par is None or "t_s" not in par:
            continue
        Xs, nm = coil_features(sweep.pos_mm, sweep.roles, sweep.valid)
        if names is None:
            names = nm
        if nm != names:  # another coil set: keep the PCA to one layout
            continue
        n_sweeps += 1
        t = sweep.t_s
        step = max(1, len(t) // PCA_SAMPLES_PER_SWEEP)
        sel = np.arange(0, len(t), step)
        X.append(Xs[sel])
        pt = np.asarray(par["t_s"], float)
        for p in PARAMETERS:
            raw = np.asarray(par.get(p, np.full(len(pt), np.nan)), float)
            if len(raw) != len(pt) or len(pt) < 2:
                P[p].append(np.full(len(sel), np.nan))
                continue
            vv = par.get(f"valid_{p}")
            if vv is not None and len(vv) == len(raw):
                raw = np.where(np.asarray(vv).astype(bool), raw, np.nan)
            vals = np.interp(t[sel], pt, raw, left=np.nan, right=np.nan)
            nv = normalise_values(p, vals, norm)
            P[p].append(nv if nv is not None else vals)
        none = np.full(len(t), np.nan)
        ul = sweep.coil("upper_lip")[:, 0] if sweep.has_role("upper_lip") else none
        ll = sweep.coil("lower_lip")[:, 0] if sweep.has_role("lower_lip") else none
        if "LipW" in par and len(par["LipW"]) == len(pt):
            w = np.interp(t[sel], pt, np.asarray(par["LipW"], float), left=np.nan, right=np.nan)
            lw_s.append(w)
            ulx_s.append(ul[sel])
            llx_s.append(ll[sel])
        if stages.get("targets", {}).get("status") == "ok":
            try:
                tg, _ = read_stage_h5(base / "targets" / f"{sw}.h5")
            except (PipelineError, OSError):
                tg = None
            if tg and "time_LipW" in tg and "value_LipW" in tg:
                tt = np.asarray(tg["time_LipW"], float)
                vv = np.asarray(tg["value_LipW"], float)
                ok = np.isfinite(tt)
                idx = np.clip(np.rint((tt[ok] - sweep.t0_s) * sweep.fs_hz).astype(int), 0,
                              len(t) - 1)
                lw_t.append(vv[ok])
                ulx_t.append(ul[idx])
                llx_t.append(ll[idx])
                nv = normalise_values("LipW", vv[ok], norm)
                lipw_norm_t.append(nv if nv is not None else np.full(ok.sum(), np.nan))
    cat = lambda a: np.concatenate(a) if a else np.empty(0)  # noqa: E731
    return {"X": np.vstack(X) if X else np.empty((0, 0)), "names": names or [],
            "params": {p: cat(P[p]) for p in PARAMETERS}, "n_sweeps": n_sweeps,
            "targets": {"width_px": cat(lw_t), "upper_lip_x": cat(ulx_t),
                        "lower_lip_x": cat(llx_t), "LipW": cat(lipw_norm_t)},
            "samples": {"width_px": cat(lw_s), "upper_lip_x": cat(ulx_s),
                        "lower_lip_x": cat(llx_s)}}


def pca_html(samples: dict) -> str:
    from pipeline.pca import component_parameter_correlation, components_for, pca

    X = samples["X"]
    if X.size == 0:
        return '<p class="missing">No head-corrected sweep with parameters: no PCA.</p>'
    try:
        res = pca(X)
    except ValueError as e:
        return f'<p class="missing">PCA not possible: {esc(e)}</p>'
    r, pnames = component_parameter_correlation(res["scores"], samples["params"])
    k95 = components_for(res["explained_ratio"], 0.95)
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.5), gridspec_kw={"width_ratios": [1, 1.3, 1.2]})
    fig.subplots_adjust(left=0.05, right=0.99, top=0.92, bottom=0.25, wspace=0.3)
    ratio = res["explained_ratio"]
    ax = axes[0]
    ax.bar(np.arange(1, len(ratio) + 1), ratio, color="#1f77b4")
    ax.plot(np.arange(1, len(ratio) + 1), np.cumsum(ratio), "o-", color="#d62728", ms=3,
            label="cumulative")
    ax.axhline(0.95, color="#999", ls="--", lw=0.8)
    ax.set_xlabel("component")
    ax.set_ylabel("explained variance ratio")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=8)
    ax.set_title(f"{k95} components explain 95 %")
    nshow = min(6, r.shape[0])
    ax = axes[1]
    im = ax.imshow(r[:nshow], cmap="RdBu_r", vmin=-1, vmax=1, aspect="auto")
    for (i, j), val in np.ndenumerate(r[:nshow]):
        if np.isfinite(val):
            ax.text(j, i, f"{val:.2f}", ha="center", va="center", fontsize=8,
                    color="w" if abs(val) > 0.6 else "k")
    ax.set_xticks(range(len(pnames)), pnames, fontsize=8, rotation=30, ha="right")
    ax.set_yticks(range(nshow), [f"PC{i + 1}" for i in range(nshow)])
    ax.set_title("Pearson r: components vs parameters")
    fig.colorbar(im, ax=ax, shrink=0.8)
    ax = axes[2]
    comps = res["components"][:min(3, len(ratio))]
    xx = np.arange(len(samples["names"]))
    for i, cvec in enumerate(comps):
        ax.bar(xx + (i - 1) * 0.27, cvec, 0.27, label=f"PC{i + 1}")
    ax.set_xticks(xx, samples["names"], rotation=90, fontsize=7)
    ax.set_title("loadings (unit vectors, mm)")
    ax.legend(fontsize=8)
    uri = fig_to_data_uri(fig)
    best = []
    for j, p in enumerate(pnames):
        col = np.abs(r[:, j])
        if np.isfinite(col).any():
            k = int(np.nanargmax(col))
            # components are uncorrelated: R^2 over a set of them is the sum of their r^2
            best.append([esc(p), f"PC{k + 1}", fmt(r[k, j]),
                         fmt(float(np.sqrt(np.nansum(r[:k95, j] ** 2)))),
                         fmt(float(np.sqrt(np.nansum(r[:, j] ** 2))))])
    cum = np.cumsum(ratio)
    return (f"<p>{res['n_used']} complete samples of {samples['n_sweeps']} sweeps "
            f"({len(samples['names'])} coordinates: {esc(', '.join(samples['names']))}); "
            f"covariance PCA in mm. Explained variance: "
            + ", ".join(f"PC{i + 1} {ratio[i]:.1%}" for i in range(min(6, len(ratio))))
            + f"; {k95} components reach 95 % "
              f"(cumulative after 6: {cum[min(5, len(cum) - 1)]:.1%}).</p>"
            + _img(uri, "PCA of the coil data")
            + f"<p>How well each parameter is carried by the components: the strongest "
              f"component, its r, and the multiple correlation R with the first {k95} "
              f"components (those reaching 95 %) and with all (the parameters are nearly linear "
              f"in the coil coordinates, so R over all components is close to 1 by "
              f"construction; R with the first few says whether the coil data's main "
              f"dimensions are the seed's parameters).</p>"
            + _table(["parameter", "best component", "r", f"R (first {k95})", "R (all)"], best,
                     "list"))


def lip_protrusion_html(samples: dict) -> str:
    from pipeline.pca import width_protrusion_correlation

    tg = samples["targets"]
    ss = samples["samples"]
    n_pairs = int((np.isfinite(tg["width_px"]) & np.isfinite(tg["upper_lip_x"])).sum()
                  + (np.isfinite(ss["width_px"]) & np.isfinite(ss["upper_lip_x"])).sum())
    if n_pairs < 3:
        return ('<p class="missing">No lip width (video) together with head-corrected lip coils '
                'in any usable sweep: the correlation cannot be computed. See the lip width '
                'warnings in the coverage section.</p>')
    ct = width_protrusion_correlation(tg["width_px"], tg["upper_lip_x"], tg["lower_lip_x"])
    cs = width_protrusion_correlation(ss["width_px"], ss["upper_lip_x"], ss["lower_lip_x"])
    rows = []
    for k in ("upper_lip_x", "lower_lip_x", "mean_lip_x"):
        rows.append([esc(k), fmt(ct[k]["r"]), fmt(ct[k]["n"]), fmt(cs[k]["r"]), fmt(cs[k]["n"])])
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    fig.subplots_adjust(left=0.07, right=0.98, top=0.9, bottom=0.13, wspace=0.25)
    for ax, k in zip(axes, ("upper_lip_x", "lower_lip_x")):
        ok = np.isfinite(tg["width_px"]) & np.isfinite(tg[k])
        ax.scatter(tg[k][ok], tg["width_px"][ok], s=10, alpha=0.7)
        if ok.sum() >= 3:
            a, b = np.polyfit(tg[k][ok], tg["width_px"][ok], 1)
            xs = np.linspace(tg[k][ok].min(), tg[k][ok].max(), 10)
            ax.plot(xs, a * xs + b, color="#d62728")
        ax.set_xlabel(f"{k.replace('_', ' ')} (mm, anterior = protruded)")
        ax.set_ylabel("lip width (px, video)")
        ax.set_title(f"at the LipW target frames: r = {fmt(ct[k]['r'])}")
    uri = fig_to_data_uri(fig)
    r = ct["mean_lip_x"]["r"] if np.isfinite(ct["mean_lip_x"]["r"]) else cs["mean_lip_x"]["r"]
    verdict = ("supports" if np.isfinite(r) and r < -0.3 else
               "does not support" if np.isfinite(r) and r > 0 else "is inconclusive on")
    return (f"<p>The seed assumed that spreading and protrusion are negatively correlated "
            f"(wide lips retracted, narrow lips protruded). Here r(width, mean lip x) = "
            f"{fmt(r)}: the data {verdict} that assumption.</p>"
            + _table(["lip coil x", "r at targets", "n", "r over all samples", "n"], rows, "list")
            + _img(uri, "lip width vs lip protrusion"))


# ---------------------------------------------------------------------------------------------
# demo check (ground truth of the virtual speaker)


def _read_truth(path) -> dict:
    """Ground truth as plain arrays: targets, dominance, per-sweep head-fixed coils, widths."""
    import h5py

    from pipeline.errors import InputError

    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise InputError(path, "file", "the virtual speaker's ground_truth.h5", str(e)) from None
    out = {"targets": {}, "dominance": {}, "sweeps": {}}
    with f:
        for p in PARAMETERS:
            g = f.get(f"targets/{p}")
            if isinstance(g, h5py.Group) and "P_CV" in g and "P_VC" in g:
                out["targets"][p] = (g["P_CV"][()], g["P_VC"][()])
            elif "targets" in f and "P_CV" in f["targets"] and p in f["targets/P_CV"]:
                out["targets"][p] = (f["targets/P_CV"][p][()], f["targets/P_VC"][p][()])
            g = f.get(f"dominance/{p}")
            if isinstance(g, h5py.Group) and "I" in g and "D" in g:
                out["dominance"][p] = (g["I"][()], g["D"][()])
        coils = f.attrs.get("coils")
        coils = json.loads(coils) if isinstance(coils, str) else None
        sw = f.get("sweeps")
        if isinstance(sw, h5py.Group):
            for name, g in sw.items():
                d = {}
                if "headfixed_pos_mm" in g:
                    d["pos"] = g["headfixed_pos_mm"][()]
                if "lipw_px" in g:
                    d["lipw"] = g["lipw_px"][()]
                if "roles" in g:
                    d["roles"] = [x.decode() if isinstance(x, bytes) else str(x)
                                  for x in g["roles"][()]]
                elif "roles" in g.attrs:
                    d["roles"] = list(json.loads(g.attrs["roles"])) if isinstance(
                        g.attrs["roles"], str) else [str(x) for x in g.attrs["roles"]]
                if "roles" not in d and coils:
                    d["roles"] = list(coils)
                out["sweeps"][name] = d
    return out


def _rms(x) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def head_error_mm(sweep, truth_pos, truth_roles=None) -> dict:
    """RMS over valid samples and articulator coils of |corrected - true head-fixed| in mm,
    also after the best single rigid alignment (separates a frame convention from noise)."""
    from pipeline.sweep import ROLES

    truth_pos = np.asarray(truth_pos, float)
    roles_t = list(truth_roles) if truth_roles else list(ROLES[:truth_pos.shape[1]])
    n = min(sweep.n_samples, truth_pos.shape[0])
    est, tru = [], []
    for r in roles_t:
        if r in ("nose", "upper_incisor") or not sweep.has_role(r):
            continue
        c = sweep.index(r)
        e = sweep.pos_mm[:n, c].copy()
        e[~sweep.valid[:n, c]] = np.nan
        est.append(e)
        tru.append(truth_pos[:n, roles_t.index(r)])
    if not est:
        return {"rms_mm": float("nan"), "rms_aligned_mm": float("nan"), "n": 0}
    E = np.concatenate(est)
    T = np.concatenate(tru)
    ok = np.isfinite(E).all(axis=1) & np.isfinite(T).all(axis=1)
    err = np.linalg.norm(E[ok] - T[ok], axis=1)
    rms = _rms(err)
    aligned = float("nan")
    if ok.sum() >= 3:
        a, b = E[ok] - E[ok].mean(0), T[ok] - T[ok].mean(0)
        u, _, vt = np.linalg.svd(a.T @ b)
        R = u @ vt
        aligned = _rms(np.linalg.norm(a @ R - b, axis=1))
    return {"rms_mm": rms, "rms_aligned_mm": aligned, "n": int(ok.sum())}



def _with_truth(paths, read, truth: dict, key: str, per: dict, missing_note: str):
    """``(name, data, truth entry)`` of each readable, usable output whose sweep has ``key``
    in the ground truth; the others get a note in ``per``."""
    from pipeline.errors import PipelineError

    for path in paths:
        try:
            data, st = read(path)
        except PipelineError as e:
            per[Path(path).stem] = {"note": str(e)}
            continue
        name = st.get("name") or Path(path).stem
        if data is None:
            per[name] = {"note": f"{st['status']}: {st['reason']}"}
            continue
        t = truth["sweeps"].get(name) or truth["sweeps"].get(Path(path).stem)
        if not t or key not in t:
            per[name] = {"note": missing_note}
            continue
        yield name, data, t

def demo_check(db_path, model_path, truth_path, headcorrect=(), lipwidth=()) -> dict:
    """Compare the pipeline's outputs with the virtual speaker's ground truth (issue 6)."""
    from pipeline.errors import PipelineError
    from pipeline.patterndb import load_pattern_db
    from pipeline.sweep import read_stage_h5, read_sweep

    truth = _read_truth(truth_path)
    out = {"truth": str(truth_path), "tolerances": {"db_rmse": TOL_DB_RMSE,
                                                     "head_rms_mm": TOL_HEAD_RMS_MM,
                                                     "lipw_median_abs_px": TOL_LIPW_MEDIAN_PX},
           "db": {}, "dominance": {}, "head": {}, "lipwidth": {}, "notes": []}
    try:
        db = load_pattern_db(db_path)
    except PipelineError as e:  # reported as a failed check, not a crashed job
        db = None
        out["notes"].append(f"pattern database unreadable: {e}")
        out["db"] = {p: {"rmse": None, "n": 0, "pass": False, "note": str(e)} for p in PARAMETERS}
    if db is not None:
        for p in PARAMETERS:
            if p not in truth["targets"]:
                out["db"][p] = {"rmse": None, "n": 0, "pass": None, "note": "no truth"}
                continue
            tcv, tvc = truth["targets"][p]
            m = db.present
            diff = np.concatenate([(db.P_CV[p] - tcv)[m], (db.P_VC[p] - tvc)[m]])
            fin = diff[np.isfinite(diff)]
            if fin.size == 0:
                out["db"][p] = {"rmse": None, "n": 0, "pass": None,
                                "note": "no measured targets (LipW without video?)"}
                continue
            rmse = _rms(fin)
            # after the best affine map onto the truth: separates the target frames (this) from
            # the normalisation anchors (the rest), whose extremes a pattern subset cannot reach
            meas = np.concatenate([db.P_CV[p][m], db.P_VC[p][m]])
            true = np.concatenate([tcv[m], tvc[m]])
            ok = np.isfinite(meas) & np.isfinite(true)
            aff = float("nan")
            if ok.sum() >= 3 and np.ptp(meas[ok]) > 0:
                a, b = np.polyfit(meas[ok], true[ok], 1)
                aff = _rms(a * meas[ok] + b - true[ok])
            out["db"][p] = {"rmse": rmse, "rmse_affine": aff,
                            "max_abs": float(np.max(np.abs(fin))), "n": int(fin.size),
                            "pass": bool(rmse <= TOL_DB_RMSE)}
        n_present = int(db.present.sum())
        out["n_patterns"] = n_present
        if n_present < db.present.size:
            out["notes"].append(f"{n_present} of {db.present.size} patterns: the normalisation's "
                                "anchors come from this subset, so the direct DB RMSE is only "
                                "comparable with the truth on the full corpus (see rmse_affine)")
    model = load_model_doc(model_path) if model_path else None
    for p in PARAMETERS:
        if not model or p not in model or p not in truth["dominance"]:
            out["dominance"][p] = {"note": "no model or no truth"}
            continue
        ti, td = (np.asarray(a, float) for a in truth["dominance"][p])
        mi, md = model[p]["I"], model[p]["D"]
        out["dominance"][p] = {"I_rmse": _rms(mi - ti), "D_rmse": _rms(md - td),
                               "I_max_abs": float(np.nanmax(np.abs(mi - ti))),
                               "D_max_abs": float(np.nanmax(np.abs(md - td)))}
    per, all_err = {}, []
    for name, sweep, t in _with_truth(headcorrect, read_sweep, truth, "pos", per,
                                      "no truth for this sweep"):
        e = head_error_mm(sweep, t["pos"], t.get("roles"))
        per[name] = e
        if np.isfinite(e["rms_mm"]):
            all_err.append((e["rms_mm"] ** 2, e["n"], e["rms_aligned_mm"]))
    if all_err:
        tot_n = sum(n for _, n, _ in all_err)
        rms = float(np.sqrt(sum(s * n for s, n, _ in all_err) / tot_n))
        worst = max(np.sqrt(s) for s, _, _ in all_err)
        out["head"] = {"rms_mm": rms, "worst_sweep_rms_mm": float(worst),
                       "median_aligned_rms_mm": float(np.nanmedian([a for *_, a in all_err])),
                       "n_sweeps": len(all_err), "pass": bool(rms <= TOL_HEAD_RMS_MM),
                       "per_sweep": per}
    else:
        out["head"] = {"rms_mm": None, "pass": None, "n_sweeps": 0, "per_sweep": per}
    per, errs = {}, []
    for name, data, t in _with_truth(lipwidth, read_stage_h5, truth, "lipw", per,
                                     "no true lip width for this sweep"):
        w = np.asarray(data.get("width_px", []), float)
        v = np.asarray(data.get("valid", np.ones(len(w))), bool)
        tw = np.asarray(t["lipw"], float)
        n = min(len(w), len(tw))
        e = np.abs(np.where(v[:n], w[:n], np.nan) - tw[:n])
        e = e[np.isfinite(e)]
        if e.size:
            per[name] = {"median_abs_px": float(np.median(e)), "n": int(e.size)}
            errs.append(e)
        else:
            per[name] = {"note": "no valid frames"}
    if errs:
        e = np.concatenate(errs)
        med = float(np.median(e))
        out["lipwidth"] = {"median_abs_px": med, "p95_abs_px": float(np.percentile(e, 95)),
                           "n_frames": int(e.size), "n_sweeps": len(errs),
                           "pass": bool(med <= TOL_LIPW_MEDIAN_PX), "per_sweep": per}
    else:
        out["lipwidth"] = {"median_abs_px": None, "pass": None, "n_sweeps": 0, "per_sweep": per}
    checks = [v.get("pass") for v in out["db"].values()] + [out["head"].get("pass"),
                                                            out["lipwidth"].get("pass")]
    out["pass"] = bool(all(c is not False for c in checks) and any(c is True for c in checks))
    return out


def demo_check_html(path) -> str:
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        return f'<p class="missing">{esc(p)}: {esc(e)}</p>'

    def verdict(v):
        return ('<td class="present">pass</td>' if v is True else
                '<td class="rejected">FAIL</td>' if v is False else '<td class="absent">n/a</td>')

    rows = []
    for prm, d in doc.get("db", {}).items():
        rows.append([f"pattern DB {esc(prm)}: RMSE vs true targets", fmt(d.get("rmse"), 4),
                     f"&le; {fmt(doc['tolerances']['db_rmse'])}", verdict(d.get("pass"))])
    h = doc.get("head", {})
    rows.append(["head correction: RMS vs true head-fixed coils (mm)", fmt(h.get("rms_mm"), 4),
                 f"&le; {fmt(doc['tolerances']['head_rms_mm'])}", verdict(h.get("pass"))])
    lw = doc.get("lipwidth", {})
    rows.append(["lip width: median |error| (px)", fmt(lw.get("median_abs_px"), 4),
                 f"&le; {fmt(doc['tolerances']['lipw_median_abs_px'])}", verdict(lw.get("pass"))])
    for prm, d in doc.get("db", {}).items():
        if d.get("rmse_affine") is not None:
            rows[[r[0] for r in rows].index(f"pattern DB {esc(prm)}: RMSE vs true targets")][1] += \
                f" (after affine map: {fmt(d.get('rmse_affine'), 4)})"
    notes = "".join(f"<p class=\"missing\">{esc(n)}</p>" for n in doc.get("notes", []))
    dom = [[esc(k), fmt(v.get("I_rmse"), 4), fmt(v.get("D_rmse"), 4)]
           for k, v in doc.get("dominance", {}).items()]
    return (f"<p>Overall: <b>{'pass' if doc.get('pass') else 'FAIL'}</b> "
            f"({esc(p.name)}; head: {h.get('n_sweeps', 0)} sweeps, aligned median "
            f"{fmt(h.get('median_aligned_rms_mm'), 3)} mm; lip width: {lw.get('n_sweeps', 0)} "
            f"sweeps)</p>"
            + _table(["check", "value", "tolerance", "result"], rows, "list") + notes
            + "<p>Fitted dominance model vs the true one (RMSE over the 24 visemes; D is "
              "not identifiable where a viseme's dominance hardly changes the targets):</p>"
            + _table(["parameter", "I RMSE", "D RMSE"], dom, "list"))


# ---------------------------------------------------------------------------------------------
# the page

CSS = """
body{font-family:Helvetica,Arial,sans-serif;margin:1.5em auto;max-width:1400px;color:#222;
line-height:1.35;padding:0 1em}
h1{font-size:1.7em}h2{border-bottom:2px solid #444;padding-bottom:.2em;margin-top:1.8em}
h3{margin-top:1.4em}nav ul{columns:3}
table{border-collapse:collapse;margin:.5em 0;font-size:.85em}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:left;vertical-align:top}
table.grid td,table.grid th{text-align:center;min-width:3.2em;font-size:.9em}
td.present,span.present{background:#b7e1b0}td.warn,span.warn{background:#f9e0a0}
td.rejected,span.rejected{background:#f4a6a6}td.absent,span.absent{background:#eee;color:#888}
td.hole,span.hole{background:#d9c6f0}.legend span{padding:1px 6px;margin-right:4px}
img.fig{max-width:100%;border:1px solid #ddd;margin:.4em 0}
.missing{color:#a40;font-style:italic}
.gallery{display:flex;flex-wrap:wrap;gap:6px}.gallery figure{margin:0;width:244px;font-size:.75em}
.gallery img{width:240px;border:1px solid #ccc}
details{margin:.4em 0}code{background:#f4f4f4;padding:0 3px}
"""


def qa_thumbnails(paths) -> list:
    """Data URIs (JPEG, 240 px wide) of the QA plots for the report's gallery: the QA step's
    own ``<pattern>.thumb.jpg`` (written by the same job as the PNG), else made from the PNG."""
    out = []
    for p in paths:
        jpg = Path(p).with_suffix(".thumb.jpg")
        if jpg.is_file():
            out.append("data:image/jpeg;base64," + base64.b64encode(jpg.read_bytes()).decode())
        else:
            out.append(png_file_to_data_uri(p, max_width=240, thumbnail=True))
    return out


class _Done:
    """A finished result with the interface of a future (figures drawn in this process)."""

    def __init__(self, fn, *args):
        self._value = fn(*args)

    def result(self):
        return self._value


def _later(pool, fn, *args):
    return pool.submit(fn, *args) if pool is not None else _Done(fn, *args)


def speaker_section(derived, reports, speaker: str, qa_thumbs: bool = True,
                    pool=None) -> tuple[str, dict]:
    """The HTML of one speaker and a summary dict (counts) for the page header.

    pool: an executor for the database and model figures and the QA thumbnails, which are
    then made (3 s for 135 patterns) while this process reads the per-sweep files; None makes
    them here."""
    from pipeline.errors import PipelineError
    from pipeline.patterndb import load_pattern_db
    from pipeline.qa import load_normalisation_doc

    d = Path(derived) / speaker
    parts = [f'<h2 id="spk-{esc(speaker)}">Speaker {esc(speaker)}</h2>']
    db = None
    if (d / "pattern_db.h5").is_file():
        try:
            db = load_pattern_db(d / "pattern_db.h5")
        except PipelineError as e:
            parts.append(f'<p class="missing">pattern_db.h5 unreadable: {esc(e)}</p>')
    models = {}
    for label, fname in (("least squares", "dominance.h5"), ("random search (seed)",
                                                              "dominance_seed.h5")):
        m = load_model_doc(d / "models" / fname)
        if m:
            models[label] = m
    heat_fig = _later(pool, db_heatmaps_uri, db) if db is not None else None
    models_fig = _later(pool, models_uri, models) if models else None
    mvp_fig = _later(pool, measured_vs_predicted, db, models) if db is not None and models \
        else None
    qa_dir = Path(reports) / "qa" / speaker
    qa_links = {p: f"qa/{speaker}/{p}.png" for p in PATTERN_IDS if (qa_dir / f"{p}.png").is_file()}
    thumbs = _later(pool, qa_thumbnails, [qa_dir / f"{p}.png" for p in qa_links]) \
        if qa_thumbs and qa_links else None
    statuses = sweep_statuses(derived, speaker)
    patterns = sweep_patterns(derived, speaker, statuses, db)
    cov = coverage(statuses, patterns, db)
    norm = load_normalisation_doc(d / "normalisation.json")
    # this process's own long part first, while the pool draws the figures
    samples = gather_coil_samples(derived, speaker, statuses, norm)
    pca_part, lip_part = pca_html(samples), lip_protrusion_html(samples)

    parts.append(f'<h3 id="cov-{esc(speaker)}">Corpus coverage</h3>')
    parts.append(coverage_html(cov, db, qa_links))
    parts.append(sweep_flags_html(sweep_flags(derived, speaker)))

    parts.append("<h3>Normalisation ranges</h3>")
    parts.append("<p>Raw values (per-sweep parameter units) at the normalised anchors of each "
                 "parameter (seed 2.1); the mapping is piecewise linear through them.</p>")
    parts.append(normalisation_html(norm))

    parts.append("<h3>Pattern database</h3>")
    if db is not None:
        parts.append(f"<p>{int(db.present.sum())} of 135 patterns present; targets of syllable "
                     f"{db.syllable}. Holes: {len(db.holes)}.</p>")
        parts.append(_img(heat_fig.result(), "pattern database heat maps"))
    else:
        parts.append('<p class="missing">pattern_db.h5 missing.</p>')

    parts.append("<h3>Dominance model: ideal I and dominance D per viseme</h3>")
    if models:
        parts.append("<p>Left of the grey line the 9 consonant visemes, right the 15 vowels. "
                     "Hatched, pale D bars: not identifiable from the data (the fit's "
                     "profile standard error is too large).</p>")
        if all(int(r.get("n_targets") or 0) == 0 for m in models.values() if m
               for r in m.values()):
            parts.append('<p class="missing">Dominance model: no data: no pattern with targets '
                         'to fit (every sweep rejected or no pattern left; see the rejected '
                         'sweeps); the model files hold the start values.</p>')
        parts.append(models_table(models))
        parts.append(_img(models_fig.result(), "I and D per viseme"))
    else:
        parts.append('<p class="missing">No fitted model (models/dominance.json, '
                     'dominance_seed.json) found.</p>')

    parts.append("<h3>Measured vs predicted targets</h3>")
    if db is not None and models:
        uri, rows = mvp_fig.result()
        heads = ["parameter"] + [f"{n} {k}" for n in models for k in ("RMSE", "r")]
        parts.append("<p>Equation 2 with the fitted I, D on each pattern's chain "
                     "[C V]&times;4, at the C and V of the database's syllable, against the "
                     "measured targets (fit data, not held out: see the evaluation).</p>")
        parts.append(_table(heads, rows, "list"))
        parts.append(_img(uri, "measured vs predicted"))
    else:
        parts.append('<p class="missing">Needs the pattern database and a fitted model.</p>')

    parts.append("<h3>Evaluation</h3>")
    parts.append(evaluation_html(derived, reports, speaker))

    parts.append("<h3>Beyond the seed: principal components of the coil data</h3>")
    parts.append(pca_part)
    parts.append("<h3>Beyond the seed: lip width (video) vs lip protrusion (articulograph)</h3>")
    parts.append(lip_part)

    if qa_thumbs:
        parts.append(f"<h3>QA plots ({len(qa_links)})</h3>")
        if qa_links:
            figs = []
            for (p, rel), uri in zip(qa_links.items(), thumbs.result()):
                state = cov["grid"][p]
                sweeps = [sw for sw, pat in patterns.items() if pat == p]
                lw = " ".join(f'<a href="qa/{esc(speaker)}/lipwidth/{esc(sw)}.png">lip width '
                              f'{esc(sw)}</a>' for sw in sweeps
                              if (qa_dir / "lipwidth" / f"{sw}.png").is_file())
                figs.append(f'<figure><a href="{esc(rel)}">{_img(uri, p, "thumb")}</a>'
                            f'<figcaption>{esc(p)} ({esc(state)}) {lw}</figcaption></figure>')
            parts.append('<div class="gallery">' + "".join(figs) + "</div>")
        else:
            parts.append('<p class="missing">No QA plots found.</p>')
    return "".join(parts), {"speaker": speaker, **{k: v for k, v in cov.items()
                                                   if k.startswith("n_")}}


def _speaker_or_failure(derived, reports, spk: str, pool):
    try:
        return speaker_section(derived, reports, spk, pool=pool)
    except Exception as e:  # one speaker's broken files must not hide the others
        log.exception("speaker %s", spk)
        return (f'<h2>Speaker {esc(spk)}</h2><p class="missing">section failed: '
                f'{esc(type(e).__name__)}: {esc(e)}</p>', {"speaker": spk})


def build_report(derived, reports, speakers, demo_check_files=(), out=None,
                 threads: int = 1) -> str:
    """The whole page as a string; written atomically to ``out`` when given. ``threads`` > 1
    draws the matplotlib figures in a second process meanwhile (fork)."""
    import contextlib

    from pipeline import __version__
    from pipeline.atomic import write_text

    body, summaries = [], []
    with contextlib.ExitStack() as stack:
        pool = None
        if threads > 1 and os.name == "posix":
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            pool = stack.enter_context(ProcessPoolExecutor(
                max_workers=threads - 1, mp_context=mp.get_context("fork")))
        for spk in speakers:
            body_part, summ = _speaker_or_failure(derived, reports, spk, pool)
            body.append(body_part)
            summaries.append(summ)
    demo = [f for f in demo_check_files if f]
    if demo:
        body.append('<h2 id="demo">Check against the virtual speaker\'s ground truth</h2>')
        for f in demo:
            body.append(f"<h3>{esc(Path(f).parent.name)}</h3>" + demo_check_html(f))
    nav = "".join(f'<li><a href="#spk-{esc(s["speaker"])}">{esc(s["speaker"])}</a>: '
                  f'{s.get("n_present", "?")} patterns present, {s.get("n_rejected", "?")} '
                  f'rejected</li>' for s in summaries)
    if demo:
        nav += '<li><a href="#demo">demo check</a></li>'
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            "<title>MASSY articulation pipeline report</title>"
            f"<style>{CSS}</style></head><body>"
            "<h1>MASSY articulation pipeline: report</h1>"
            "<p>EMA and video to the pattern database and the dominance model of MASSY's "
            "visual articulation module (Fagel &amp; Clemens, AVSP 2003). "
            f"Code version {esc(__version__)}; derived data from <code>{esc(derived)}</code>.</p>"
            f"<nav><ul>{nav}</ul></nav>" + "".join(body) + "</body></html>\n")
    if out is not None:
        write_text(out, page)
    return page
