"""The check of the workflow's outputs against the virtual speaker's ground truth (demo mode).

``demo_check(db, model, truth, headcorrect, lipwidth)`` compares the pattern database, the
fitted dominance model, the head-corrected coils and the lip widths with what the virtual
speaker was made of (``ground_truth.h5``, written by ``pipeline.demo.simulate``) and gives
each a pass or fail against the tolerances below (docs/VIRTUAL_SPEAKER.md). Step
``demo-check``; the report shows the result (``pipeline.reporting.report``).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from pipeline.inventory import PARAMETERS

log = logging.getLogger("pipeline.reporting.demo_check")

#: Tolerances: RMSE of the database's targets (normalised units), RMS of the head-corrected
#: coil positions (mm), median absolute lip-width error (px).
TOL_DB_RMSE = 0.02
TOL_HEAD_RMS_MM = 0.25
TOL_LIPW_MEDIAN_PX = 1.0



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
    """Compare the pipeline's outputs with the virtual speaker's ground truth."""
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
    from pipeline.reporting.report import load_model_doc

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
