"""The HTML report, from Jinja2 templates (``pipeline/reporting/templates/``).

``reports/index.html`` is one self-contained file: CSS inline, figures inlined as base64 PNG,
no scripts, no external URLs; the only links are anchors inside the page and relative links to
the full-size QA plots and the face model's videos beside it. Per speaker:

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
9. the face model: its fit's residuals and the demo videos (``pipeline.reporting.face_report``);
10. the QA plots as a gallery of thumbnails linking to the full plots.

Everything may be missing or rejected: a section says what is missing instead of failing.
"""

from __future__ import annotations

import base64
import io
import json
import logging
import os
from pathlib import Path

import numpy as np
from markupsafe import Markup

from pipeline.inventory import (CONSONANT_IDS, PARAM_RANGE, PARAMETERS, PATTERN_IDS, VISEME_IDS,
                                VOWEL_IDS, VOWELS)

log = logging.getLogger("pipeline.reporting.report")

STAGE_ORDER = ("ingest", "headcorrect", "lipwidth", "segments", "parameters", "targets")
#: At most this many samples per sweep enter the PCA (every k-th sample).
PCA_SAMPLES_PER_SWEEP = 150


# ---------------------------------------------------------------------------------------------
# small helpers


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
    return str(x)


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
            if (lw is None or lw["status"] == "missing") and \
                    "video: none" not in (lw or {}).get("reason", ""):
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
    """What was repaired or flagged in sweeps that were not rejected (docs/HARDENING.md): reader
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


def coverage_context(cov: dict, db=None, qa_links: dict | None = None,
                     flags: list[dict] = ()) -> dict:
    """The coverage section's template context: the 9 x 15 grid (cells linked to their QA
    plot), the rejected sweeps, the sweeps without lip width (one row per reason) and what was
    repaired or flagged in the sweeps kept."""
    qa_links = qa_links or {}
    reasons = {}
    for r in cov["rejections"]:
        reasons.setdefault(r["pattern"], r["stage"])
    lip_warn = {w["pattern"] for w in cov["warnings"]}
    grid = []
    for c in CONSONANT_IDS:
        cells = []
        for v in VOWEL_IDS:
            p = f"{c}-{v}"
            state = cov["grid"][p]
            label = {"present": "ok", "rejected": reasons.get(p, "rej"), "absent": "·",
                     "hole": "hole"}[state]
            if state == "present" and p in lip_warn:
                label, state = "ok, no LipW", "warn"
            cells.append({"state": state, "label": label, "href": qa_links.get(p),
                          "title": p + (f": {db.holes[p]}" if db is not None and p in db.holes
                                        else "")})
        grid.append({"consonant": c, "cells": cells})
    by_stage: dict = {}
    for r in cov["rejections"]:
        by_stage[r["stage"]] = by_stage.get(r["stage"], 0) + 1
    # many sweeps usually share one reason (no video at all): one row per reason
    groups: dict = {}
    for w in cov["warnings"]:
        groups.setdefault(w["reason"], []).append(w["sweep"])
    return {"cov": cov, "grid": grid, "by_stage": by_stage,
            "vowels": [{"id": v, "title": VOWELS[v][0]} for v in VOWEL_IDS],
            "rejection_rows": [[r["sweep"], r["pattern"], r["stage"], r["reason"]]
                               for r in cov["rejections"]],
            "warning_rows": [[reason, str(len(sw)), ", ".join(sw)]
                             for reason, sw in groups.items()],
            "flag_rows": [[r["sweep"], r["stage"], r["what"]] for r in flags]}


# ---------------------------------------------------------------------------------------------
# normalisation


def normalisation_rows(norm: dict | None) -> list | None:
    """Table rows of the normalisation anchors per parameter; None without a normalisation."""
    if not norm:
        return None
    params = norm.get("parameters", norm)
    rows = []
    for p in PARAMETERS:
        m = params.get(p) if isinstance(params, dict) else None
        if not isinstance(m, dict):
            rows.append([p, {"cls": "missing", "colspan": 5, "text": "no mapping"}])
            continue
        anchors = m.get("raw_at", {})
        if isinstance(anchors, dict):
            a = ", ".join(f"{k}: {fmt(v)}" for k, v in
                          sorted(anchors.items(), key=lambda kv: float(kv[0])))
        else:
            a = str(anchors)
        set_by = m.get("set_by", {})
        sb = ", ".join(f"{k}: {v}" for k, v in sorted(set_by.items())) \
            if isinstance(set_by, dict) else ""
        if not m.get("usable", True):
            sb = Markup("{} <b>unusable: {}</b>").format(sb, m.get("reason", ""))
        rows.append([p, m.get("scheme", ""), m.get("units", ""), a, fmt(m.get("neutral")), sb])
    return rows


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


def load_model_doc(path) -> dict | None:
    """``{param: {"I": (24,), "D": (24,), "identifiable": (24,) or None, "rmse", "sse", ...}}``
    in VISEME_IDS order, read with ``pipeline.fit.load_model`` (the HDF5, else its JSON twin
    ``dominance.h5`` -> ``dominance.json``); None when neither can be read."""
    from pipeline.errors import PipelineError
    from pipeline.fit import load_model

    p = Path(path)
    for cand in (c for c in (p, p.with_suffix(".json")) if c.is_file()):
        try:
            m = load_model(cand)
        except (PipelineError, OSError, ValueError, KeyError) as e:  # try the next form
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
    return None


def predict_db(db, I, D, param: str):
    """``(measured, predicted, role)`` for the database's targets of ``param``: equation 2 on
    the chains the fit uses (``pipeline.fit.problem_from_db``)."""
    from pipeline.fit import predict, problem_from_db

    prob = problem_from_db(db, param)
    role = prob.pos - 2 * (int(db.syllable) - 1)
    if prob.n == 0:
        return prob.y, prob.y, role
    return prob.y, predict(prob, I, D), role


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


def models_rows(models: dict) -> tuple[list, list]:
    """``(headers, rows)``: RMSE and SSE per parameter of each fitted model."""
    rows = []
    for p in PARAMETERS:
        row = [p]
        for m in models.values():
            mm = (m or {}).get(p, {})
            row += [fmt(mm.get("rmse")), fmt(mm.get("sse"))]
        rows.append(row)
    return ["parameter"] + [f"{n} {k}" for n in models for k in ("RMSE", "SSE")], rows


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
        row = [p]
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


def evaluation_context(derived, reports, speaker: str) -> dict:
    """The evaluation section: RMSE per parameter and model (held-out patterns), the whole
    evaluation.csv folded away, and the evaluation plot."""
    d = Path(derived) / speaker
    csv = d / "evaluation.csv"
    png = Path(reports) / "figures" / speaker / "evaluation.png"
    out = {"has_csv": csv.is_file(), "png": str(png),
           "uri": png_file_to_data_uri(png, max_width=1200)}
    try:  # the evaluation says why it has no rows (nothing left to evaluate)
        out["no_data"] = json.loads((d / "evaluation.json").read_text(encoding="utf-8")).get("no_data")
    except (OSError, ValueError, AttributeError):
        out["no_data"] = None
    if not csv.is_file():
        return out
    try:
        import pandas as pd

        df = pd.read_csv(csv)
        cols = {c.lower(): c for c in df.columns}
        piv = None
        pcol = cols.get("param") or cols.get("parameter")
        mcol = cols.get("model")
        vcol = cols.get("rmse")
        if pcol and mcol and vcol:
            idx = [pcol] + [c for c in df.columns if c.lower() in ("scheme", "cv", "fold_scheme")]
            try:
                piv = df.pivot_table(index=idx, columns=mcol, values=vcol, aggfunc="mean")
            except (ValueError, TypeError):
                piv = None
        if piv is not None:
            icol = cols.get("in_sample")
            if icol is not None:
                scol = cols.get("scheme")
                sch = df[scol] if scol else [""] * len(df)
                out["in_sample"] = sorted({f"{m} ({s})" if s else str(m)
                                           for m, s, f in zip(df[mcol], sch, df[icol])
                                           if str(f).lower() in ("true", "1")})
            # pandas writes escaped HTML tables
            out["pivot"] = Markup(piv.to_html(float_format=lambda v: f"{v:.4f}", classes="list",
                                              border=0))
        show = df if len(df) <= 300 else df.head(300)
        out["n_rows"] = len(df)
        out["full"] = Markup(show.to_html(index=False, classes="list", border=0,
                                          float_format=lambda v: f"{v:.4g}"))
    except Exception as e:  # a malformed CSV: say so
        out["error"] = f"evaluation.csv unreadable: {e}"
    return out


# ---------------------------------------------------------------------------------------------
# beyond the seed: PCA and lip width vs protrusion


def gather_coil_samples(derived, speaker: str, statuses: dict, norm: dict | None) -> dict:
    """Samples of the head-corrected coils with the parameters at the same times, and the lip
    width / lip x pairs at the LipW target frames. Only sweeps whose stages are ok."""
    from pipeline.errors import PipelineError
    from pipeline.pca import coil_features
    from pipeline.reporting.qa import normalise_values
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


def pca_context(samples: dict) -> dict:
    """The PCA section: explained variance, correlations with the parameters, loadings."""
    from pipeline.pca import component_parameter_correlation, components_for, pca

    X = samples["X"]
    if X.size == 0:
        return {"error": "No head-corrected sweep with parameters: no PCA."}
    try:
        res = pca(X)
    except ValueError as e:
        return {"error": f"PCA not possible: {e}"}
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
            best.append([p, f"PC{k + 1}", fmt(r[k, j]),
                         fmt(float(np.sqrt(np.nansum(r[:k95, j] ** 2)))),
                         fmt(float(np.sqrt(np.nansum(r[:, j] ** 2))))])
    cum = np.cumsum(ratio)
    return {"n_used": res["n_used"], "n_sweeps": samples["n_sweeps"], "names": samples["names"],
            "explained": [f"PC{i + 1} {ratio[i]:.1%}" for i in range(min(6, len(ratio)))],
            "k95": k95, "cum6": f"{cum[min(5, len(cum) - 1)]:.1%}", "uri": uri, "rows": best}


def lip_protrusion_context(samples: dict) -> dict:
    """Lip width (video) against lip protrusion (coil x), at the targets and overall."""
    from pipeline.pca import width_protrusion_correlation

    tg = samples["targets"]
    ss = samples["samples"]
    n_pairs = int((np.isfinite(tg["width_px"]) & np.isfinite(tg["upper_lip_x"])).sum()
                  + (np.isfinite(ss["width_px"]) & np.isfinite(ss["upper_lip_x"])).sum())
    if n_pairs < 3:
        return {"error": "No lip width (video) together with head-corrected lip coils in any "
                         "usable sweep: the correlation cannot be computed. See the lip width "
                         "warnings in the coverage section."}
    ct = width_protrusion_correlation(tg["width_px"], tg["upper_lip_x"], tg["lower_lip_x"])
    cs = width_protrusion_correlation(ss["width_px"], ss["upper_lip_x"], ss["lower_lip_x"])
    rows = []
    for k in ("upper_lip_x", "lower_lip_x", "mean_lip_x"):
        rows.append([k, fmt(ct[k]["r"]), fmt(ct[k]["n"]), fmt(cs[k]["r"]), fmt(cs[k]["n"])])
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
    return {"r": fmt(r), "verdict": verdict, "rows": rows, "uri": uri}


def demo_check_context(path) -> dict:
    """One demo_check.json as the demo section's table."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        return {"error": f"{p}: {e}"}

    def verdict(v):
        return ({"cls": "present", "text": "pass"} if v is True else
                {"cls": "rejected", "text": "FAIL"} if v is False else
                {"cls": "absent", "text": "n/a"})

    rows = []
    for prm, d in doc.get("db", {}).items():
        rows.append([f"pattern DB {prm}: RMSE vs true targets", fmt(d.get("rmse"), 4),
                     f"≤ {fmt(doc['tolerances']['db_rmse'])}", verdict(d.get("pass"))])
    h = doc.get("head", {})
    rows.append(["head correction: RMS vs true head-fixed coils (mm)", fmt(h.get("rms_mm"), 4),
                 f"≤ {fmt(doc['tolerances']['head_rms_mm'])}", verdict(h.get("pass"))])
    lw = doc.get("lipwidth", {})
    rows.append(["lip width: median |error| (px)", fmt(lw.get("median_abs_px"), 4),
                 f"≤ {fmt(doc['tolerances']['lipw_median_abs_px'])}", verdict(lw.get("pass"))])
    for prm, d in doc.get("db", {}).items():
        if d.get("rmse_affine") is not None:
            rows[[r[0] for r in rows].index(f"pattern DB {prm}: RMSE vs true targets")][1] += \
                f" (after affine map: {fmt(d.get('rmse_affine'), 4)})"
    dom = [[k, fmt(v.get("I_rmse"), 4), fmt(v.get("D_rmse"), 4)]
           for k, v in doc.get("dominance", {}).items()]
    return {"passed": bool(doc.get("pass")), "name": p.name, "head_sweeps": h.get("n_sweeps", 0),
            "head_median": fmt(h.get("median_aligned_rms_mm"), 3),
            "lip_sweeps": lw.get("n_sweeps", 0), "rows": rows, "notes": doc.get("notes", []),
            "dominance": dom}


# ---------------------------------------------------------------------------------------------
# the page: Jinja2 templates (pipeline/reporting/templates/), one per section


_ENV = []


def environment():
    """The templates' Jinja2 environment (autoescaped; ``fmt`` as a filter)."""
    if not _ENV:
        import jinja2

        env = jinja2.Environment(
            loader=jinja2.FileSystemLoader(str(Path(__file__).with_name("templates"))),
            autoescape=True, trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)
        env.filters["fmt"] = fmt
        _ENV.append(env)
    return _ENV[0]


def render(template: str, **context) -> str:
    return environment().get_template(template).render(**context)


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


class SpeakerData:
    """What the sections of one speaker read, loaded once (:func:`load_speaker`): the
    derived and reports folders, the pattern database, the fitted models, the sweep statuses
    and patterns, the coverage, the normalisation, the QA plots, and the figures being drawn
    (futures: ``.result()``)."""

    def __init__(self, **kw):
        self.__dict__.update(kw)


def load_speaker(derived, reports, speaker: str, qa_thumbs: bool = True,
                 pool=None) -> SpeakerData:
    """Read one speaker's outputs. pool: an executor for the database and model figures and
    the QA thumbnails, which are then made (3 s for 135 patterns) while this process reads the
    per-sweep files; None makes them here."""
    from pipeline.errors import PipelineError
    from pipeline.patterndb import load_pattern_db
    from pipeline.reporting.qa import load_normalisation_doc

    d = Path(derived) / speaker
    notes, db = [], None
    if (d / "pattern_db.h5").is_file():
        try:
            db = load_pattern_db(d / "pattern_db.h5")
        except PipelineError as e:
            notes.append(f"pattern_db.h5 unreadable: {e}")
    models = {}
    for label, fname in (("least squares", "dominance.h5"), ("random search (seed)",
                                                              "dominance_seed.h5")):
        m = load_model_doc(d / "models" / fname)
        if m:
            models[label] = m
    qa_dir = Path(reports) / "qa" / speaker
    qa_links = {p: f"qa/{speaker}/{p}.png" for p in PATTERN_IDS if (qa_dir / f"{p}.png").is_file()}
    s = SpeakerData(
        derived=derived, reports=reports, speaker=speaker, notes=notes, db=db, models=models,
        qa_dir=qa_dir, qa_links=qa_links, qa_thumbs=qa_thumbs,
        heat_fig=_later(pool, db_heatmaps_uri, db) if db is not None else None,
        models_fig=_later(pool, models_uri, models) if models else None,
        mvp_fig=_later(pool, measured_vs_predicted, db, models) if db is not None and models
        else None,
        thumbs=_later(pool, qa_thumbnails, [qa_dir / f"{p}.png" for p in qa_links])
        if qa_thumbs and qa_links else None)
    s.statuses = sweep_statuses(derived, speaker)
    s.patterns = sweep_patterns(derived, speaker, s.statuses, db)
    s.cov = coverage(s.statuses, s.patterns, db)
    s.norm = load_normalisation_doc(d / "normalisation.json")
    # this process's own long part first, while the pool draws the figures
    s.samples = gather_coil_samples(derived, speaker, s.statuses, s.norm)
    s.pca = pca_context(s.samples)
    s.lip_protrusion = lip_protrusion_context(s.samples)
    return s


# ---------------------------------------------------------------------------------------------
# the sections of a speaker: each a template and a function SpeakerData -> its context


class Section:
    """One section of a speaker: ``templates/<template>`` rendered with ``context(data)``
    (a dict; None leaves the section out), under the heading ``title``. ``anchor``: the
    heading's id, ``<anchor>-<speaker>``, for links into the page."""

    def __init__(self, template: str, title: str, context, anchor: str = ""):
        self.template, self.title, self.context, self.anchor = template, title, context, anchor


def _coverage(s: SpeakerData) -> dict:
    return coverage_context(s.cov, s.db, s.qa_links, sweep_flags(s.derived, s.speaker))


def _database(s: SpeakerData) -> dict:
    if s.db is None:
        return {"db": None}
    return {"db": {"n_present": int(s.db.present.sum()), "syllable": s.db.syllable,
                   "n_holes": len(s.db.holes)}, "uri": s.heat_fig.result()}


def _models(s: SpeakerData) -> dict:
    if not s.models:
        return {"rows": []}
    headers, rows = models_rows(s.models)
    no_data = all(int(r.get("n_targets") or 0) == 0 for m in s.models.values() if m
                  for r in m.values())
    return {"headers": headers, "rows": rows, "uri": s.models_fig.result(), "no_data": no_data}


def _predictions(s: SpeakerData) -> dict:
    if s.db is None or not s.models:
        return {"rows": []}
    uri, rows = s.mvp_fig.result()
    return {"headers": ["parameter"] + [f"{n} {k}" for n in s.models for k in ("RMSE", "r")],
            "rows": rows, "uri": uri}


def _gallery(s: SpeakerData) -> dict | None:
    if not s.qa_thumbs:
        return None
    figures = []
    uris = s.thumbs.result() if s.thumbs is not None else []
    for (p, rel), uri in zip(s.qa_links.items(), uris):
        sweeps = [sw for sw, pat in s.patterns.items() if pat == p]
        figures.append({"pattern": p, "href": rel, "uri": uri, "state": s.cov["grid"][p],
                        "lipwidth": [(sw, f"qa/{s.speaker}/lipwidth/{sw}.png") for sw in sweeps
                                     if (s.qa_dir / "lipwidth" / f"{sw}.png").is_file()]})
    return {"figures": figures}


#: The sections of every speaker, in page order. To add one: write its template in
#: pipeline/reporting/templates/, a function SpeakerData -> context dict in a module of its
#: own, and append a Section here (docs/REPORT.md).
def _tokens(s: SpeakerData) -> dict | None:
    from pipeline.reporting.tokenreport import token_section_html

    html_ = token_section_html(s.derived, s.reports, s.speaker)
    return {"html": Markup(html_)} if html_ else None


def _lipwidth_quality(s: SpeakerData) -> dict:
    from pipeline.reporting.lipwidth_quality import section

    return {"html": Markup(section(s.derived, s.speaker, draw=s.qa_thumbs)["html"])}


def _face(s: SpeakerData) -> dict | None:
    from pipeline.reporting.face_report import face_section_html

    html_ = face_section_html(s.derived, s.reports, s.speaker)
    return {"html": Markup(html_)} if html_ else None


def _setup(s: SpeakerData) -> dict:
    from pipeline.reporting.speaker_setup import speaker_setup, speaker_setup_html

    return {"html": Markup(speaker_setup_html(speaker_setup(s.derived, s.speaker)))}


SPEAKER_SECTIONS = [
    Section("fragment.html.j2", "Recording set-up and calibration", _setup, anchor="setup"),
    Section("coverage.html.j2", "Corpus coverage", _coverage, anchor="cov"),
    Section("fragment.html.j2", "Lip width quality per sweep", _lipwidth_quality, anchor="lwq"),
    Section("normalisation.html.j2", "Normalisation ranges",
            lambda s: {"rows": normalisation_rows(s.norm)}),
    Section("database.html.j2", "Pattern database", _database),
    Section("models.html.j2", "Dominance model: ideal I and dominance D per viseme", _models),
    Section("predictions.html.j2", "Measured vs predicted targets", _predictions),
    Section("evaluation.html.j2", "Evaluation",
            lambda s: evaluation_context(s.derived, s.reports, s.speaker)),
    Section("fragment.html.j2", "", _tokens),
    Section("pca.html.j2", "Beyond the seed: principal components of the coil data",
            lambda s: s.pca),
    Section("lip_protrusion.html.j2",
            "Beyond the seed: lip width (video) vs lip protrusion (articulograph)",
            lambda s: s.lip_protrusion),
    Section("fragment.html.j2", "", _face),
    Section("gallery.html.j2", "QA plots", _gallery),
]


def speaker_section(derived, reports, speaker: str, qa_thumbs: bool = True,
                    pool=None) -> tuple[str, dict]:
    """The HTML of one speaker and a summary dict (counts) for the page header."""
    s = load_speaker(derived, reports, speaker, qa_thumbs, pool)
    parts = []
    for sec in SPEAKER_SECTIONS:
        ctx = sec.context(s)
        if ctx is None:
            continue
        title = sec.title
        if sec.template == "gallery.html.j2":
            title = f"{title} ({len(ctx['figures'])})"
        parts.append({"title": title, "anchor": f"{sec.anchor}-{speaker}" if sec.anchor else "",
                      "html": Markup(render(sec.template, speaker=speaker, **ctx))})
    viewer = (Path(reports) / "viewer" / speaker / "index.html").is_file()
    html_ = render("speaker.html.j2", speaker=speaker, notes=s.notes, sections=parts,
                   viewer=viewer)
    return html_, {"speaker": speaker, **{k: v for k, v in s.cov.items() if k.startswith("n_")}}


def _speaker_or_failure(derived, reports, spk: str, pool):
    try:
        return speaker_section(derived, reports, spk, pool=pool)
    except Exception as e:  # one speaker's broken files must not hide the others
        log.exception("speaker %s", spk)
        return (render("failed_speaker.html.j2", speaker=spk,
                       error=f"{type(e).__name__}: {e}"), {"speaker": spk})


def build_report(derived, reports, speakers, demo_check_files=(), out=None,
                 threads: int = 1) -> str:
    """The whole page as a string; written atomically to ``out`` when given. ``threads`` > 1
    draws the matplotlib figures in a second process meanwhile (fork)."""
    import contextlib

    from pipeline import __version__
    from pipeline.atomic import write_text

    bodies, summaries = [], []
    with contextlib.ExitStack() as stack:
        pool = None
        if threads > 1 and os.name == "posix":
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            pool = stack.enter_context(ProcessPoolExecutor(
                max_workers=threads - 1, mp_context=mp.get_context("fork")))
        for spk in speakers:
            body, summ = _speaker_or_failure(derived, reports, spk, pool)
            bodies.append(Markup(body))
            summaries.append(summ)
    demo = [{"name": Path(f).parent.name,
             "html": Markup(render("demo_check.html.j2", **demo_check_context(f)))}
            for f in demo_check_files if f]
    page = render("page.html.j2", version=__version__, derived=str(derived),
                  summaries=summaries, speakers=bodies, demo=demo)
    if out is not None:
        write_text(out, page)
    return page
