"""Midsagittal geometry of the virtual speaker: normalised parameters -> coil positions (mm).

Head-fixed frame (docs/ARCHITECTURE.md): upper incisor at the origin, x anterior, y superior.
The geometry is built so that equations 3a-e (``pipeline.parameters``, docs/TARGETS.md) with
the session's calibration constants recover each parameter exactly up to an affine map
(docs/VIRTUAL_SPEAKER.md):

- the jaw coil rotates about a condyle; the rotation angle is chosen so that jaw Y falls
  linearly with LJawH (eq. 3a is then exact in Y; its x movement is what 3a neglects);
- lower lip, tongue tip and dorsum ride on the jaw with the calibration gains
  (lower lip Y = lip_jaw * jaw Y + lip term, tip Y = tip_jaw * jaw Y + tip term, dorsum Y =
  dorsum_jaw * jaw Y + back term), so 3b, 3d and 3e cancel the jaw exactly;
- LipH closes the lips symmetrically (lower lip up, upper lip down);
- LLipR lifts both lips by the same amount (so LipH's raw value does not see it) and pulls
  the lower lip back; the eq. 3c product (lower lip Y + shift) * upper lip Y in cm exceeds the
  threshold only near labiodental targets;
- LipW moves both lips forward when rounding (protrusion grows with LipW, i.e. falls with the
  lip width in pixels).

Coil order: nose, upper_incisor, upper_lip, lower_lip, jaw, tongue_tip, tongue_blade,
tongue_dorsum (``sweep.ROLES``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

COILS = ("nose", "upper_incisor", "upper_lip", "lower_lip", "jaw", "tongue_tip",
         "tongue_blade", "tongue_dorsum")

#: Seed calibration constants (eq. 3a-e); the session file carries them too.
SEED_CALIBRATION = {"lip_jaw": 1.06, "llipr_shift_cm": 2.0, "llipr_threshold_cm2": 1.4,
                    "tip_jaw": 0.925, "dorsum_jaw": 0.581}


@dataclass(frozen=True)
class Geometry:
    """Positions in mm of the neutral (rest) pose and gains in mm per parameter unit."""

    nose_mm: tuple = (-4.0, 46.0)
    condyle_mm: tuple = (-85.0, 20.0)
    jaw_rest_mm: tuple = (-2.0, -14.0)
    jaw_open_mm: float = 15.0  # jaw Y drop at LJawH = 1
    lower_lip_rest_mm: tuple = (11.0, -7.0)
    upper_lip_rest_mm: tuple = (12.0, 9.0)
    lower_lip_close_mm: float = 4.0  # lower lip up per unit LipH
    upper_lip_close_mm: float = 3.0  # upper lip down per unit LipH
    lip_protrusion_mm: float = 2.5  # both lips forward per unit LipW (rounding)
    llipr_lift_mm: float = 4.0  # both lips up per unit LLipR (keeps LipH raw unchanged)
    llipr_retract_mm: float = 5.0  # lower lip back per unit LLipR
    tip_rest_mm: tuple = (-10.0, -11.0)
    tip_raise_mm: float = 15.0
    dorsum_rest_mm: tuple = (-42.0, -6.0)
    dorsum_raise_mm: float = 14.0
    blade_rest_mm: tuple = (-26.0, -5.5)

    def as_dict(self) -> dict:
        return asdict(self)


def jaw_position_mm(ljawh, geom: Geometry = Geometry()) -> np.ndarray:
    """(n, 2) jaw coil: rotation about the condyle such that Y = rest Y - open * LJawH."""
    ljawh = np.asarray(ljawh, float)
    cx, cy = geom.condyle_mm
    v0 = np.subtract(geom.jaw_rest_mm, geom.condyle_mm)
    r = float(np.hypot(*v0))
    y = geom.jaw_rest_mm[1] - geom.jaw_open_mm * ljawh
    beta = np.arcsin(np.clip((y - cy) / r, -1.0, 1.0))  # the coil stays in front of the condyle
    return np.column_stack([cx + r * np.cos(beta), y])


def coil_positions_mm(params: dict, calibration: dict | None = None,
                      geom: Geometry = Geometry()) -> np.ndarray:
    """(n, 8, 2) head-fixed coil positions from normalised parameter tracks (n,) each."""
    cal = {**SEED_CALIBRATION, **(calibration or {})}
    lipw = np.asarray(params["LipW"], float)
    n = lipw.shape[0]
    jaw = jaw_position_mm(params["LJawH"], geom)
    liph = np.asarray(params["LipH"], float)
    tth = np.asarray(params["TongueTipH"], float)
    tbh = np.asarray(params["TongueBackH"], float)
    llipr = np.asarray(params["LLipR"], float)
    jy0 = geom.jaw_rest_mm[1]
    jdx = jaw[:, 0] - geom.jaw_rest_mm[0]  # the jaw's backward swing on opening
    jdy = jaw[:, 1] - jy0

    out = np.empty((n, len(COILS), 2))
    out[:, 0] = geom.nose_mm
    out[:, 1] = 0.0
    # upper lip: independent of the jaw
    out[:, 2, 0] = geom.upper_lip_rest_mm[0] + geom.lip_protrusion_mm * lipw
    out[:, 2, 1] = (geom.upper_lip_rest_mm[1] - geom.upper_lip_close_mm * liph
                    + geom.llipr_lift_mm * llipr)
    # lower lip: rides on the jaw with gain lip_jaw in Y
    out[:, 3, 0] = (geom.lower_lip_rest_mm[0] + 0.9 * jdx + geom.lip_protrusion_mm * lipw
                    - geom.llipr_retract_mm * llipr)
    out[:, 3, 1] = (cal["lip_jaw"] * jaw[:, 1]
                    + (geom.lower_lip_rest_mm[1] - cal["lip_jaw"] * jy0)
                    + geom.lower_lip_close_mm * liph + geom.llipr_lift_mm * llipr)
    out[:, 4] = jaw
    tip_y = (cal["tip_jaw"] * jaw[:, 1] + (geom.tip_rest_mm[1] - cal["tip_jaw"] * jy0)
             + geom.tip_raise_mm * tth)
    dors_y = (cal["dorsum_jaw"] * jaw[:, 1] + (geom.dorsum_rest_mm[1] - cal["dorsum_jaw"] * jy0)
              + geom.dorsum_raise_mm * tbh)
    out[:, 5, 0] = geom.tip_rest_mm[0] + cal["tip_jaw"] * jdx + 3.0 * tth
    out[:, 5, 1] = tip_y
    out[:, 7, 0] = geom.dorsum_rest_mm[0] + cal["dorsum_jaw"] * jdx - 2.0 * tth
    out[:, 7, 1] = dors_y
    # blade: between tip and dorsum, raised by both
    out[:, 6, 0] = geom.blade_rest_mm[0] + 0.75 * jdx + 1.0 * tth
    out[:, 6, 1] = (geom.blade_rest_mm[1] + 0.75 * jdy + 0.5 * geom.tip_raise_mm * tth
                    + 0.5 * geom.dorsum_raise_mm * tbh)
    return out


def raw_parameters(head_pos_mm: np.ndarray, calibration: dict | None = None) -> dict:
    """Equations 3a-e on head-fixed positions (for checks; the ``parameters`` stage owns them).

    LLipR here is the untruncated product minus the threshold, in cm^2.
    """
    cal = {**SEED_CALIBRATION, **(calibration or {})}
    p = np.asarray(head_pos_mm, float)
    ul_y, ll_y, jaw_y = p[:, 2, 1], p[:, 3, 1], p[:, 4, 1]
    return {
        "LJawH": jaw_y,
        "LipH": ll_y - ul_y - cal["lip_jaw"] * jaw_y,
        "LLipR": (ll_y / 10.0 + cal["llipr_shift_cm"]) * (ul_y / 10.0)
        - cal["llipr_threshold_cm2"],
        "TongueTipH": p[:, 5, 1] - cal["tip_jaw"] * jaw_y,
        "TongueBackH": p[:, 7, 1] - cal["dorsum_jaw"] * jaw_y,
    }


def rotate_mm(pos_mm: np.ndarray, angle_rad: np.ndarray, translation_mm: np.ndarray):
    """Device positions ``R(angle) p + translation`` per sample; pos (n, coils, 2)."""
    c = np.cos(angle_rad)[:, None]
    s = np.sin(angle_rad)[:, None]
    out = np.empty_like(pos_mm)
    out[..., 0] = c * pos_mm[..., 0] - s * pos_mm[..., 1] + translation_mm[:, None, 0]
    out[..., 1] = s * pos_mm[..., 0] + c * pos_mm[..., 1] + translation_mm[:, None, 1]
    return out
