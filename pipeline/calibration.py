"""A speaker's calibration of equations 3b-3e from the speaker's own sweeps.

The seed measured its constants geometrically on one speaker (1.06, 2, 1.4, 0.925, 0.581);
another speaker needs its own. They are estimated from *tokens*: one per labelled consonant or
vowel segment of a pattern sweep, the coils' median Y (head frame, mm) over the segment's
central 40 %.

Jaw-compensation coefficients (3b lip_jaw, 3d tip_jaw, 3e dorsum_jaw). The equations model an
articulator's height as ``k * jaw Y + own``: the articulator rides on the jaw with gain k and
adds its own movement. Over a whole sweep the own movement goes with the jaw (a consonant
raises both, a vowel lowers both), so a plain regression on the jaw mixes the two (it gave
half the lip gain and a negative dorsum gain for a speaker unlike the seed's). At the
articulator's own constriction its own part is the constriction's target, the same whatever
the context, while the jaw's height there still varies with the neighbouring vowel
(coarticulation). So k is the slope of the articulator on the jaw *within* the tokens of its
constrictions, each viseme with its own intercept (a fixed-effects regression):

- lip_jaw: lower lip Y - upper lip Y at bilabials (``p``);
- tip_jaw: tongue tip Y at alveolars (``t``, ``s``, ``l``);
- dorsum_jaw: tongue dorsum Y at velars and palatals (``k``, ``ch``).

Its spread is the standard error and the range of leave-one-sweep-out estimates. Too few
tokens (< 8) or too little jaw variation among them (sd < 0.4 mm): the seed's value, flagged.

LLipR (3c): ``(lower lip Y_cm + shift) * upper lip Y_cm - threshold``. The seed's shift puts
the lower lip's minimum at 0: shift = -(1st percentile of lower lip Y over the tokens) in cm.
The threshold separates labiodental (``f``) tokens from all others: it is set a quarter of the
way from the others' maximum product to the labiodentals' minimum (labiodentals clearly above,
the rest at 0 after truncation). When they overlap, the threshold is the others' 99th
percentile and the calibration is flagged; without labiodentals it is above every token
(LLipR 0 throughout), flagged as such.

Numbers in the session's ``calibration`` always win over estimates.
"""

from __future__ import annotations

import numpy as np

from pipeline.parameters import SEED_CALIBRATION

#: the constriction visemes whose tokens estimate each coefficient, and the articulator signal
CONSTRICTIONS = {"lip_jaw": ("p",), "tip_jaw": ("t", "s", "l"), "dorsum_jaw": ("k", "ch")}
LABIODENTAL = ("f",)
MIN_TOKENS = 8
MIN_JAW_SD_MM = 0.4
CORE = 0.4  # central share of a segment whose median is the token


def tokens_of_sweep(sweep, table: dict) -> list[dict]:
    """One token per C or V segment of a head-corrected sweep: ``{"sweep", "viseme", "kind",
    "<role>_y_mm"...}`` (NaN where a coil is absent or invalid in the segment's core)."""
    roles = ("jaw", "upper_lip", "lower_lip", "tongue_tip", "tongue_dorsum")
    t = sweep.t_s
    ys = {r: np.where(sweep.valid[:, sweep.index(r)], sweep.coil(r)[:, 1], np.nan)
          for r in roles if sweep.has_role(r)}
    out = []
    for a, b, vis, kind in zip(table["start_s"], table["end_s"], table["viseme"], table["kind"]):
        if kind not in ("C", "V") or not vis or vis in ("pause", "?"):
            continue
        mid, half = 0.5 * (a + b), 0.5 * CORE * (b - a)
        sel = (t >= mid - half) & (t <= mid + half)
        if not sel.any():
            continue
        tok = {"sweep": sweep.name, "viseme": str(vis), "kind": str(kind)}
        for r in roles:
            v = ys[r][sel] if r in ys else np.array([np.nan])
            v = v[np.isfinite(v)]
            tok[f"{r}_y_mm"] = float(np.median(v)) if v.size else float("nan")
        out.append(tok)
    return out


def _column(tokens, key):
    return np.array([t.get(key, np.nan) for t in tokens], float)


def _signal(tokens, coefficient):
    if coefficient == "lip_jaw":
        return _column(tokens, "lower_lip_y_mm") - _column(tokens, "upper_lip_y_mm")
    if coefficient == "tip_jaw":
        return _column(tokens, "tongue_tip_y_mm")
    return _column(tokens, "tongue_dorsum_y_mm")


def _within_slope(x, y, groups):
    """Slope of y on x with one intercept per group (demeaned within groups); (slope, se, n,
    sd of the demeaned x)."""
    xd, yd = np.empty_like(x), np.empty_like(y)
    for g in set(groups):
        m = groups == g
        xd[m] = x[m] - x[m].mean()
        yd[m] = y[m] - y[m].mean()
    sxx = float(xd @ xd)
    n = len(x)
    if sxx <= 0 or n < 3:
        return None
    k = float(xd @ yd) / sxx
    dof = max(1, n - 1 - len(set(groups)))
    se = float(np.sqrt(float(np.sum((yd - k * xd) ** 2)) / dof / sxx))
    return k, se, n, float(np.sqrt(sxx / n))


def estimate_coefficient(tokens: list[dict], coefficient: str) -> dict:
    """Estimate of one jaw coefficient from tokens (module docstring)."""
    vis = CONSTRICTIONS[coefficient]
    sel = [t for t in tokens if t["viseme"] in vis and t["kind"] == "C"]
    x = _column(sel, "jaw_y_mm")
    y = _signal(sel, coefficient)
    ok = np.isfinite(x) & np.isfinite(y)
    groups = np.array([t["viseme"] for t in sel])[ok] if sel else np.array([])
    sweeps = np.array([t["sweep"] for t in sel])[ok] if sel else np.array([])
    x, y = x[ok], y[ok]
    base = {"visemes": list(vis), "n_tokens": int(ok.sum()),
            "seed": SEED_CALIBRATION[coefficient]}
    if len(x) < MIN_TOKENS:
        return {**base, "value": None,
                "reason": f"{len(x)} tokens of {'/'.join(vis)} (need {MIN_TOKENS})"}
    fit = _within_slope(x, y, groups)
    if fit is None or fit[3] < MIN_JAW_SD_MM:
        sd = fit[3] if fit else 0.0
        return {**base, "value": None, "reason": f"jaw varies by sd {sd:.2f} mm among the "
                f"{'/'.join(vis)} tokens (need {MIN_JAW_SD_MM} mm)"}
    k, se, n, sd = fit
    loo = []
    for s in sorted(set(sweeps)):
        m = sweeps != s
        f = _within_slope(x[m], y[m], groups[m]) if m.sum() >= 3 else None
        if f is not None:
            loo.append(f[0])
    return {**base, "value": k, "se": se, "jaw_sd_mm": sd,
            "loo_range": [float(min(loo)), float(max(loo))] if loo else None,
            "n_sweeps": int(len(set(sweeps)))}


def calibrate_llipr(tokens: list[dict]) -> dict:
    """Shift (cm) and threshold (cm^2) of equation 3c from labiodental and other tokens."""
    ll = _column(tokens, "lower_lip_y_mm") / 10.0
    ul = _column(tokens, "upper_lip_y_mm") / 10.0
    ok = np.isfinite(ll) & np.isfinite(ul)
    base = {"seed_shift_cm": SEED_CALIBRATION["llipr_shift_cm"],
            "seed_threshold_cm2": SEED_CALIBRATION["llipr_threshold_cm2"],
            "n_tokens": int(ok.sum())}
    if ok.sum() < MIN_TOKENS:
        return {**base, "shift_cm": None, "threshold_cm2": None,
                "reason": f"{int(ok.sum())} tokens with both lips (need {MIN_TOKENS})"}
    flags = []
    if np.median(ul[ok]) <= 0:
        flags.append("the upper lip is below the frame's origin (no upper-incisor origin?): "
                     "equation 3c's product is not meaningful")
    shift = -float(np.percentile(ll[ok], 1))
    prod = (ll + shift) * ul
    lab = ok & np.isin([t["viseme"] for t in tokens], LABIODENTAL)
    oth = ok & ~lab
    out = {**base, "shift_cm": shift, "n_labiodental": int(lab.sum()),
           "n_other": int(oth.sum())}
    if not lab.any():
        thr = float(np.max(prod[oth])) * 1.05 + 0.01
        flags.append("no labiodental tokens: the threshold is above every token (LLipR 0)")
    else:
        lo_lab, hi_oth = float(np.min(prod[lab])), float(np.max(prod[oth]))
        out.update(labiodental_min_cm2=lo_lab, other_max_cm2=hi_oth,
                   labiodental_median_cm2=float(np.median(prod[lab])))
        if lo_lab > hi_oth:
            thr = hi_oth + 0.25 * (lo_lab - hi_oth)
        else:
            thr = float(np.percentile(prod[oth], 99))
            flags.append(f"labiodental and other tokens overlap (labiodental min "
                         f"{lo_lab:.3f}, others max {hi_oth:.3f} cm2)")
        out["separation"] = float(np.mean(prod[lab] > thr))
    out["threshold_cm2"] = float(thr)
    out["flags"] = flags
    return out


def speaker_calibration(tokens: list[dict], session_calibration) -> dict:
    """The calibration document (``calibration.json``): ``values`` used by equations 3a-e,
    ``source`` per key (session / estimate / seed), the estimates and flags.

    session_calibration: the session's ``calibration``: ``"estimate"`` (default), ``"seed"``,
    or a mapping whose numbers win (missing keys are estimated)."""
    given = session_calibration if isinstance(session_calibration, dict) else {}
    mode = "seed" if session_calibration == "seed" else "estimate"
    values, source, flags = {}, {}, []
    estimates = {}
    need_est = mode == "estimate" and any(k not in given for k in SEED_CALIBRATION)
    if need_est:
        for c in CONSTRICTIONS:
            estimates[c] = estimate_coefficient(tokens, c)
        estimates["llipr"] = calibrate_llipr(tokens)
    for k, seed in SEED_CALIBRATION.items():
        if k in given:
            values[k], source[k] = float(given[k]), "session"
            continue
        est = None
        if need_est:
            if k in CONSTRICTIONS:
                est = estimates[k].get("value")
                if est is None:
                    flags.append(f"{k}: seed value kept ({estimates[k]['reason']})")
            else:
                key = "shift_cm" if k == "llipr_shift_cm" else "threshold_cm2"
                est = estimates["llipr"].get(key)
                if est is None:
                    flags.append(f"{k}: seed value kept ({estimates['llipr']['reason']})")
        if est is None:
            values[k], source[k] = float(seed), "seed"
        else:
            values[k], source[k] = float(est), "estimate"
    if "llipr" in estimates:
        flags += [f"LLipR: {f}" for f in estimates["llipr"].get("flags", [])]
    return {"format": "massy-calibration", "mode": mode, "values": values, "source": source,
            "seed": dict(SEED_CALIBRATION), "estimates": estimates, "flags": flags,
            "n_tokens": len(tokens), "n_sweeps": len({t["sweep"] for t in tokens})}
