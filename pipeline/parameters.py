"""Motion parameters from head-corrected coil heights (seed 4.1, equations 3a-e).

Inputs are Y coordinates in mm in the head frame (upper incisor at the origin, y up). Raw
parameters keep their physical units: LJawH, LipH, TongueTipH, TongueBackH in mm, LLipR in
cm^2 (equation 3c is evaluated in cm, as in the seed: the shift of 2 and the threshold of 1.4
are only plausible there), LipW in px. The corpus normalisation (``pipeline.normalise``) maps
them to the seed's ranges.

LLipR is kept untruncated here: ``(lower lip Y_cm + shift) * upper lip Y_cm - threshold``,
so labiodental targets are > 0 and the truncation happens once, in the normalisation.
"""

from __future__ import annotations

import numpy as np

#: the seed speaker's constants (defaults of the session's ``calibration``)
SEED_CALIBRATION = {"lip_jaw": 1.06, "llipr_shift_cm": 2.0, "llipr_threshold_cm2": 1.4,
                    "tip_jaw": 0.925, "dorsum_jaw": 0.581}
UNITS = {"LJawH": "mm", "LipH": "mm", "LLipR": "cm2", "TongueTipH": "mm", "TongueBackH": "mm",
         "LipW": "px"}
#: coil roles each equation reads
ROLES_OF = {"LJawH": ("jaw",), "LipH": ("lower_lip", "upper_lip", "jaw"),
            "LLipR": ("lower_lip", "upper_lip"), "TongueTipH": ("tongue_tip", "jaw"),
            "TongueBackH": ("tongue_dorsum", "jaw")}
EMA_PARAMETERS = tuple(ROLES_OF)


def ljawh_mm(jaw_y_mm):
    """Equation 3a: the jaw coil's height (lower = more open)."""
    return np.asarray(jaw_y_mm, dtype=float).copy()


def liph_mm(lower_lip_y_mm, upper_lip_y_mm, jaw_y_mm, lip_jaw=1.06):
    """Equation 3b: lip height independent of the jaw (higher = more closed)."""
    return (np.asarray(lower_lip_y_mm, float) - np.asarray(upper_lip_y_mm, float)
            - lip_jaw * np.asarray(jaw_y_mm, float))


def llipr_cm2(lower_lip_y_mm, upper_lip_y_mm, shift_cm=2.0, threshold_cm2=1.4):
    """Equation 3c in cm: ``(ll_cm + shift) * ul_cm - threshold``; > 0 for labiodentals.

    Not truncated (see :func:`llipr_truncate`)."""
    ll_cm = np.asarray(lower_lip_y_mm, float) / 10.0
    ul_cm = np.asarray(upper_lip_y_mm, float) / 10.0
    return (ll_cm + shift_cm) * ul_cm - threshold_cm2


def llipr_truncate(llipr_raw_cm2):
    """The seed's truncation below the threshold: negative raw values -> 0 (NaN stays NaN)."""
    x = np.asarray(llipr_raw_cm2, dtype=float)
    return np.where(x < 0, 0.0, x)


def tonguetiph_mm(tongue_tip_y_mm, jaw_y_mm, tip_jaw=0.925):
    """Equation 3d: tongue-tip height relative to the jaw."""
    return np.asarray(tongue_tip_y_mm, float) - tip_jaw * np.asarray(jaw_y_mm, float)


def tonguebackh_mm(tongue_dorsum_y_mm, jaw_y_mm, dorsum_jaw=0.581):
    """Equation 3e: tongue-back height relative to the jaw."""
    return np.asarray(tongue_dorsum_y_mm, float) - dorsum_jaw * np.asarray(jaw_y_mm, float)


def calibration_with_defaults(calibration: dict | None) -> dict:
    cal = dict(SEED_CALIBRATION)
    cal.update({k: float(v) for k, v in (calibration or {}).items() if k in SEED_CALIBRATION})
    return cal


def motion_parameters(y_mm: dict, valid: dict, calibration: dict | None = None):
    """Raw LJawH, LipH, LLipR, TongueTipH, TongueBackH tracks (equations 3a-e).

    y_mm: role -> (n,) Y in mm; valid: role -> (n,) bool. A parameter whose coils are absent is
    all NaN. Returns ``(tracks, valid_tracks)``: param -> (n,) float / bool; samples where any
    coil is invalid or NaN are NaN and invalid."""
    cal = calibration_with_defaults(calibration)
    n = len(next(iter(y_mm.values())))
    tracks, ok = {}, {}
    for p, roles in ROLES_OF.items():
        if not all(r in y_mm for r in roles):
            tracks[p] = np.full(n, np.nan)
            ok[p] = np.zeros(n, dtype=bool)
            continue
        y = {r: np.where(valid[r], y_mm[r], np.nan) for r in roles}
        if p == "LJawH":
            x = ljawh_mm(y["jaw"])
        elif p == "LipH":
            x = liph_mm(y["lower_lip"], y["upper_lip"], y["jaw"], cal["lip_jaw"])
        elif p == "LLipR":
            x = llipr_cm2(y["lower_lip"], y["upper_lip"], cal["llipr_shift_cm"],
                          cal["llipr_threshold_cm2"])
        elif p == "TongueTipH":
            x = tonguetiph_mm(y["tongue_tip"], y["jaw"], cal["tip_jaw"])
        else:
            x = tonguebackh_mm(y["tongue_dorsum"], y["jaw"], cal["dorsum_jaw"])
        ok[p] = np.isfinite(x)
        tracks[p] = np.where(ok[p], x, np.nan)
    return tracks, ok


# ---------------------------------------------------------------------------------------------
# coefficient estimates from the data (reported beside the configured constants)


def _slope(x, y, min_n: int = 10):
    ok = np.isfinite(x) & np.isfinite(y)
    n = int(ok.sum())
    if n < min_n or np.ptp(x[ok]) <= 0:
        return None
    A = np.vstack([x[ok], np.ones(n)]).T
    (k, c), *_ = np.linalg.lstsq(A, y[ok], rcond=None)
    resid = y[ok] - (k * x[ok] + c)
    ss = float(np.sum((y[ok] - y[ok].mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid ** 2)) / ss if ss > 0 else 0.0
    return {"slope": float(k), "intercept_mm": float(c), "r2": r2, "n": n}


def estimate_lip_jaw(lower_lip_y_mm, upper_lip_y_mm, jaw_y_mm, closure_tol_mm: float = 1.0):
    """Slope of lower-lip Y on jaw Y during bilabial closure: samples whose lip aperture
    (upper - lower lip Y) is within ``closure_tol_mm`` of the sweep's 2nd percentile (the
    closure). None when too few samples or no jaw movement. Meaningful for bilabial sweeps."""
    ll = np.asarray(lower_lip_y_mm, float)
    ul = np.asarray(upper_lip_y_mm, float)
    jaw = np.asarray(jaw_y_mm, float)
    ap = ul - ll
    if not np.isfinite(ap).any():
        return None
    closed = ap <= np.nanpercentile(ap, 2) + closure_tol_mm
    est = _slope(jaw[closed], ll[closed])
    if est is not None:
        est["closure_tol_mm"] = closure_tol_mm
    return est


def estimate_tongue_jaw(tongue_y_mm, jaw_y_mm):
    """Slope of a tongue coil's Y on jaw Y over the sweep (least squares), or None."""
    return _slope(np.asarray(jaw_y_mm, float), np.asarray(tongue_y_mm, float))


# ---------------------------------------------------------------------------------------------
# LipW on the EMA time base


def resample_lipw(t_s, frame_t_s, width_px, frame_valid, max_gap_frames: float = 1.5):
    """Lip width in px from video frames onto EMA sample times: linear between valid frames,
    NaN outside the frames and across gaps of more than ``max_gap_frames`` frame periods."""
    t = np.asarray(t_s, float)
    ft = np.asarray(frame_t_s, float)
    w = np.asarray(width_px, float)
    ok = np.asarray(frame_valid, bool) & np.isfinite(w) & np.isfinite(ft)
    out = np.full(t.shape, np.nan)
    if ok.sum() < 2:
        return out
    ft, w = ft[ok], w[ok]
    out = np.interp(t, ft, w, left=np.nan, right=np.nan)
    period = np.median(np.diff(np.asarray(frame_t_s, float))) if len(frame_t_s) > 1 else np.inf
    k = np.clip(np.searchsorted(ft, t), 1, len(ft) - 1)
    gap = ft[k] - ft[k - 1]
    out[gap > max_gap_frames * period] = np.nan
    return out
