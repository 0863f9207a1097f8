"""``face-model``: the speaker's face model (neutral shape and six displacers, frontal and
midsagittal) from every sweep's lip-width, parameter and head-corrected files.

A sweep whose files are rejected or missing is left out; a speaker without any usable video
gets the midsagittal part only (the file says why in ``frontal_reason``).
"""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import log, setup_logging, step_info

STAGE = "face_model"


def add_arguments(p):
    p.add_argument("--speaker", required=True)
    p.add_argument("--parameters", required=True, nargs="+", type=Path,
                   help="every sweep's parameters .h5")
    p.add_argument("--lipwidth", required=True, nargs="+", type=Path,
                   help="every sweep's lipwidth .h5 (same order)")
    p.add_argument("--headcorrect", required=True, nargs="+", type=Path,
                   help="every sweep's head-corrected .h5 (same order)")
    p.add_argument("--normalisation", required=True, type=Path, help="normalisation.json")
    p.add_argument("--out", required=True, type=Path, help="face_model.h5")


def normalised_values(par: dict, norm: dict):
    """(n_samples, 6) normalised parameter values of a parameters file's tracks."""
    import numpy as np

    from pipeline.inventory import PARAMETERS
    from pipeline.normalise import normalise

    cols = []
    for p in PARAMETERS:
        raw = np.asarray(par.get(p, np.full(par["t_s"].shape, np.nan)), float)
        valid = par.get(f"valid_{p}")
        if valid is not None:
            raw = np.where(np.asarray(valid, bool), raw, np.nan)
        cols.append(normalise(p, raw, norm))
    return np.column_stack(cols)


def read_sets(parameters, lipwidth, headcorrect, norm):
    """Per-sweep inputs of ``facemodel.build_frontal`` and ``build_midsagittal``, and the
    reasons sweeps were left out of the frontal part."""
    import numpy as np

    from pipeline.facemodel import interpolate_values
    from pipeline.sweep import read_stage_h5, read_sweep

    frontal, side, why = [], [], {}
    for pp, lp, hp in zip(parameters, lipwidth, headcorrect):
        par, st = read_stage_h5(pp)
        if par is None:
            why[Path(pp).stem] = st["reason"] or st["status"]
            continue
        values = normalised_values(par, norm)
        sweep, _ = read_sweep(hp)
        if sweep is not None:
            side.append({"roles": list(sweep.roles),
                         "pos_mm": np.where(sweep.valid[..., None], sweep.pos_mm, np.nan),
                         "values": interpolate_values(par["t_s"], values, sweep.t_s),
                         "nose_mm": np.nanmedian(sweep.coil("nose"), axis=0)
                         if sweep.has_role("nose") else None})
        lw, st = read_stage_h5(lp)
        if lw is None:
            why[Path(lp).stem] = st["reason"] or st["status"]
            continue
        if "landmarks_px" not in lw:
            why[Path(lp).stem] = "no face-mesh landmarks in the lip-width file"
            continue
        frontal.append({"landmarks_px": lw["landmarks_px"], "corners_px": lw["corners_px"],
                        "valid": lw["valid"],
                        "values": interpolate_values(par["t_s"], values, lw["frame_t_s"])})
    return frontal, side, why


def run(args) -> int:
    setup_logging()
    import numpy as np

    from pipeline.facemodel import build_frontal, build_midsagittal, save_face_model
    from pipeline.inventory import PARAMETERS
    from pipeline.normalise import load_normalisation

    if not (len(args.parameters) == len(args.lipwidth) == len(args.headcorrect)):
        raise SystemExit("face-model: --parameters, --lipwidth and --headcorrect need one file "
                         "per sweep each, in the same order")
    norm = load_normalisation(args.normalisation)
    frontal_sets, side_sets, why = read_sets(args.parameters, args.lipwidth, args.headcorrect,
                                             norm)
    frontal = build_frontal(frontal_sets)
    reason = ""
    if frontal is None:
        reason = ("no sweep with face-mesh landmarks" if not frontal_sets else
                  "too few frames with a face mesh and all parameters")
        if why:
            reason += f" ({len(why)} sweeps without: e.g. {next(iter(why.values()))})"
    side = build_midsagittal(side_sets) if side_sets else None
    info = step_info(STAGE, {"speaker": args.speaker}, [args.normalisation])
    info["n_sweeps"] = len(args.parameters)
    save_face_model(args.out, {"speaker": args.speaker, "parameters": PARAMETERS,
                               "frontal": frontal, "midsagittal": side,
                               "frontal_reason": reason, "info": info})
    if frontal is not None:
        r = frontal["residual_px"]
        log.info("frontal: %d frames of %d sweeps, residual median %.2f px, max %.2f px",
                 frontal["attrs"]["n_frames_total"], frontal["attrs"]["n_sweeps"],
                 float(np.nanmedian(r)), float(np.nanmax(r)))
    else:
        log.info("frontal: none (%s)", reason)
    if side is not None:
        log.info("midsagittal: %s, residual %s mm", side["roles"],
                 np.round(side["residual_mm"], 2).tolist())
    return 0
