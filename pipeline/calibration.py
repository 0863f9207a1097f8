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
articulator's own full closure its own part is the closure's target, nearly the same whatever
the context, while the jaw's height there still varies with the neighbouring vowels
(coarticulation). So k is estimated within the tokens of the articulator's stop closure:

- lip_jaw: lower lip Y - upper lip Y at bilabial stops (viseme ``p``);
- tip_jaw: tongue tip Y at alveolar stops (``t``);
- dorsum_jaw: tongue dorsum Y at velar stops (``k``).

The regression has one intercept per viseme and, as a second covariate, the own component of
the neighbouring vowels (``A - k * jaw Y`` of the tokens before and after, in the same sweep):
what is left of coarticulation in the articulator's own part at the closure. It depends on k,
so the fit is iterated from k = 0 until k changes by less than 1e-4. (Fricatives and laterals
leave the articulator freer: on the second virtual speaker they moved the estimates by 5-40 %;
docs/VIRTUAL_SPEAKER.md.) Its spread is the standard error and the range of
leave-one-sweep-out estimates. Too few tokens (< 8) or too little jaw variation among them
(sd < 0.4 mm): the seed's value, flagged.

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
CONSTRICTIONS = {"lip_jaw": ("p",), "tip_jaw": ("t",), "dorsum_jaw": ("k",)}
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


def _within_fit(x, y, z, groups):
    """Least squares of y on x and z with one intercept per group (demeaned within groups):
    ``(slope of x, se, n, sd of the demeaned x)`` or None."""
    X = np.column_stack([x, z])
    Xd, yd = X.copy(), np.array(y, float)
    for g in set(groups):
        m = groups == g
        Xd[m] -= Xd[m].mean(axis=0)
        yd[m] -= yd[m].mean()
    n = len(x)
    sdx = float(np.sqrt(np.mean(Xd[:, 0] ** 2))) if n else 0.0
    if n < 4 or sdx <= 0:
        return None
    beta, *_ = np.linalg.lstsq(Xd, yd, rcond=None)
    dof = max(1, n - 2 - len(set(groups)))
    s2 = float(np.sum((yd - Xd @ beta) ** 2)) / dof
    cov = s2 * np.linalg.pinv(Xd.T @ Xd)
    return float(beta[0]), float(np.sqrt(max(cov[0, 0], 0.0))), n, sdx


def _closure_rows(tokens, coefficient):
    """Per closure token: (index, jaw Y, articulator signal, neighbour-vowel indices)."""
    vis = CONSTRICTIONS[coefficient]
    A = _signal(tokens, coefficient)
    J = _column(tokens, "jaw_y_mm")
    rows = []
    for i, t in enumerate(tokens):
        if t["viseme"] not in vis or t["kind"] != "C" or not (np.isfinite(A[i])
                                                              and np.isfinite(J[i])):
            continue
        nb = [j for j in (i - 1, i + 1) if 0 <= j < len(tokens)
              and tokens[j]["sweep"] == t["sweep"] and tokens[j]["kind"] == "V"
              and np.isfinite(A[j]) and np.isfinite(J[j])]
        rows.append((i, nb))
    return A, J, rows


def _coarticulated_slope(A, J, rows, groups, iterations: int = 50):
    k = 0.0
    fit = None
    x = np.array([J[i] for i, _ in rows])
    y = np.array([A[i] for i, _ in rows])
    for _ in range(iterations):
        own = A - k * J
        z = np.array([np.mean(own[nb]) if nb else 0.0 for _, nb in rows])
        fit = _within_fit(x, y, z, groups)
        if fit is None:
            return None
        if abs(fit[0] - k) < 1e-4:
            break
        k = fit[0]
    return fit


def estimate_coefficient(tokens: list[dict], coefficient: str) -> dict:
    """Estimate of one jaw coefficient from tokens (module docstring)."""
    vis = CONSTRICTIONS[coefficient]
    A, J, rows = _closure_rows(tokens, coefficient)
    base = {"visemes": list(vis), "n_tokens": len(rows),
            "seed": SEED_CALIBRATION[coefficient], "method": "within-closure regression "
            "with the neighbouring vowels' own component"}
    if len(rows) < MIN_TOKENS:
        return {**base, "value": None,
                "reason": f"{len(rows)} tokens of {'/'.join(vis)} (need {MIN_TOKENS})"}
    groups = np.array([tokens[i]["viseme"] for i, _ in rows])
    sweeps = np.array([tokens[i]["sweep"] for i, _ in rows])
    fit = _coarticulated_slope(A, J, rows, groups)
    if fit is None or fit[3] < MIN_JAW_SD_MM:
        sd = fit[3] if fit else 0.0
        return {**base, "value": None, "reason": f"jaw varies by sd {sd:.2f} mm among the "
                f"{'/'.join(vis)} tokens (need {MIN_JAW_SD_MM} mm)"}
    k, se, n, sd = fit
    loo = []
    for s in sorted(set(sweeps)):
        m = sweeps != s
        if m.sum() >= MIN_TOKENS:
            f = _coarticulated_slope(A, J, [r for r, keep in zip(rows, m) if keep], groups[m])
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
