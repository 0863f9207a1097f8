"""``parameters``: raw motion parameters (equations 3a-e, LipW) of one sweep."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import (add_sweep_arguments, log, rejecting, setup_logging,
                                    step_info, upstream_rejected)

STAGE = "parameters"
COIL_ROLES = ("jaw", "upper_lip", "lower_lip", "tongue_tip", "tongue_dorsum")


def add_arguments(p):
    add_sweep_arguments(p)
    p.add_argument("--sweep-file", required=True, type=Path, help="head-corrected sweep (.h5)")
    p.add_argument("--lipwidth", required=True, type=Path,
                   help="lip width stage output (.h5; status 'missing' -> LipW all NaN)")
    p.add_argument("--calibration", type=Path,
                   help="the speaker's calibration.json (else the session's numbers, then the "
                        "seed's)")
    p.add_argument("--out", required=True, type=Path, help="parameters .h5")


def session_calibration(session, path) -> tuple[dict, dict]:
    """``(values, source per key)``: calibration.json's values when given, else the session's
    numbers over the seed's."""
    import json

    from pipeline.parameters import SEED_CALIBRATION

    if path is not None:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
        return dict(doc["values"]), dict(doc.get("source", {}))
    given = session.doc.get("calibration")
    given = given if isinstance(given, dict) else {}
    return ({k: float(given.get(k, v)) for k, v in SEED_CALIBRATION.items()},
            {k: "session" if k in given else "seed" for k in SEED_CALIBRATION})


def compute(sweep, calibration: dict, lipw: dict | None, entry: dict):
    """``(datasets, attrs)`` of the parameters file for one head-corrected sweep."""
    import numpy as np

    from pipeline import parameters as pm
    from pipeline.errors import DataError

    t = sweep.t_s
    y = {r: sweep.coil(r)[:, 1] for r in COIL_ROLES if sweep.has_role(r)}
    valid = {r: sweep.valid[:, sweep.index(r)] for r in y}
    if not y:
        raise DataError(f"sweep {sweep.name!r}: expected coils {COIL_ROLES}, found roles "
                        f"{sweep.roles}")
    cal = pm.calibration_with_defaults(calibration)
    tracks, ok = pm.motion_parameters(y, valid, cal)
    if not any(v.any() for v in ok.values()):
        raise DataError(f"sweep {sweep.name!r}: no valid sample for any of the parameters "
                        f"{list(tracks)} (coils {sorted(y)})")
    yv = {r: np.where(valid[r], y[r], np.nan) for r in y}
    est = {}
    pattern = entry.get("pattern", "")
    if pattern.startswith("p-") and {"jaw", "upper_lip", "lower_lip"} <= set(yv):
        est["lip_jaw"] = pm.estimate_lip_jaw(yv["lower_lip"], yv["upper_lip"], yv["jaw"])
    if {"jaw", "tongue_tip"} <= set(yv):
        est["tip_jaw"] = pm.estimate_tongue_jaw(yv["tongue_tip"], yv["jaw"])
    if {"jaw", "tongue_dorsum"} <= set(yv):
        est["dorsum_jaw"] = pm.estimate_tongue_jaw(yv["tongue_dorsum"], yv["jaw"])
    ds = {"t_s": t}
    for p in pm.EMA_PARAMETERS:
        ds[p] = tracks[p]
        ds[f"valid_{p}"] = ok[p].astype(np.uint8)
    attrs = {"calibration": cal, "units": pm.UNITS, "estimates": est, "fs_hz": sweep.fs_hz,
             "kind": entry.get("kind", "pattern"), "pattern": pattern,
             "llipr": "untruncated: (ll_cm + shift) * ul_cm - threshold"}
    if lipw is not None and lipw.get("data") is not None:
        d = lipw["data"]
        ft = np.asarray(d["frame_t_s"], float)
        fw = np.asarray(d["width_px"], float)
        fv = np.asarray(d.get("valid", np.isfinite(fw)), bool) & np.isfinite(fw)
        ds["LipW"] = pm.resample_lipw(t, ft, fw, fv)
        ds["lipw_frame_t_s"] = ft
        ds["lipw_frame_px"] = np.where(fv, fw, np.nan)
        ds["lipw_frame_valid"] = fv.astype(np.uint8)
        la = d.get("attrs", {})
        attrs.update(lipw_status="ok", lipw_reason="", lipw_method=la.get("method", ""),
                     lipw_neutral_px=float(la.get("neutral_width_px", np.nan)))
    else:
        from pipeline.lipwidth_coils import lip_width_from_coils

        st = (lipw or {}).get("status", {})
        width_mm, how = lip_width_from_coils(sweep)
        if width_mm is not None:
            ds["LipW"] = width_mm
            attrs.update(lipw_status="ok", lipw_reason=how, lipw_method="coils",
                         lipw_units="mm", lipw_neutral_px=float("nan"))
        else:
            ds["LipW"] = np.full(len(t), np.nan)
            attrs.update(lipw_status=st.get("status", "missing"),
                         lipw_reason=st.get("reason", ""), lipw_neutral_px=float("nan"),
                         lipw_coils=how)
    attrs["lipw_source"] = ("video" if attrs.get("lipw_method") not in (None, "coils")
                            and attrs["lipw_status"] == "ok" else
                            "coils" if attrs.get("lipw_method") == "coils" else "none")
    ds["valid_LipW"] = np.isfinite(ds["LipW"]).astype(np.uint8)
    return ds, attrs


def run(args) -> int:
    setup_logging()
    from pipeline.session import load_session
    from pipeline.sweep import read_stage_h5, read_status, read_sweep, write_stage_h5

    session = load_session(args.session)
    entry = session.sweep_entry(args.sweep)
    cal, cal_source = session_calibration(session, args.calibration)
    info = step_info(STAGE, cal, [args.session, args.sweep_file, args.lipwidth]
                     + ([args.calibration] if args.calibration else []))
    info.update(pattern=entry.get("pattern", ""), kind=entry.get("kind", "pattern"))
    status = read_status(args.sweep_file)
    if status["status"] != "ok":
        return upstream_rejected(status, STAGE, args.out, info)

    def work():
        from pipeline.parameters import UNITS

        from pipeline.errors import InputError

        sweep, _ = read_sweep(args.sweep_file)
        try:
            data, lst = read_stage_h5(args.lipwidth)
        except InputError as e:  # an unreadable lip-width file costs LipW, not the sweep
            data, lst = None, {"status": "missing", "reason": str(e)}
        if lst["status"] != "ok":
            log.info("sweep %s: no LipW (%s: %s)", args.sweep, lst["status"], lst["reason"])
        ds, attrs = compute(sweep, cal, {"data": data, "status": lst}, entry)
        attrs["calibration_source"] = cal_source
        units = {"t_s": "s", **UNITS, "lipw_frame_t_s": "s", "lipw_frame_px": "px"}
        if attrs.get("lipw_units"):
            units["LipW"] = attrs["lipw_units"]
        write_stage_h5(args.out, STAGE, ds, attrs=attrs, name=args.sweep,
                       speaker=session.speaker, info=info, units=units)

    return rejecting(STAGE, args.out, name=args.sweep, speaker=session.speaker, info=info)(work)
