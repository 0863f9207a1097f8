"""``normalise``: the corpus normalisation of one speaker (aggregate over all sweeps)."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import log, setup_logging, step_info

STAGE = "normalise"


def add_arguments(p):
    p.add_argument("--parameters", required=True, nargs="+", type=Path,
                   help="every sweep's parameters .h5")
    p.add_argument("--targets", required=True, nargs="+", type=Path,
                   help="every sweep's targets .h5")
    p.add_argument("--segments", nargs="*", default=[], type=Path,
                   help="every sweep's segments .h5 (their pauses give the neutral positions "
                        "when there are no rest trials)")
    p.add_argument("--out", required=True, type=Path, help="normalisation.json")


def neutral_values(params: list[tuple[str, dict]], edge_s: float,
                   segments: dict | None = None) -> tuple[dict, str, bool]:
    """``(param -> (median raw rest value, [sweeps]), source, flagged)``.

    The neutral (rest) position comes from, in this order: rest trials (whole sweeps); still
    samples inside the sweeps' pause segments (``segments``: sweep -> table), where the
    parameter moves at less than a fifth of its sweep's 95th-percentile speed; else the first
    and last ``edge_s`` of every sweep, flagged (a speaker may already move there). LipW
    falls back to the lip-width stage's per-sweep neutral widths."""
    import numpy as np

    from pipeline.inventory import PARAMETERS
    from pipeline.normalise import pause_values, rest_values

    rest = [(s, d) for s, d in params if d["attrs"].get("kind") in ("rest",)]
    with_pauses = [(s, d) for s, d in params if segments and s in segments
                   and "pause" in list(segments[s].get("kind", []))]
    if rest:
        source, flagged = "rest trials", False
    elif with_pauses:
        source, flagged = "still samples in the pauses of the sweeps' labels", False
    else:
        source, flagged = f"first/last {edge_s} s of every sweep (no rest trials, no pauses)", True
    out = {}
    for p in PARAMETERS:
        vals, sw = [], []
        for sid, d in (rest or with_pauses or params):
            if p not in d:
                continue
            if rest:
                v = rest_values(d["t_s"], d[p], edge_s, True)
            elif with_pauses:
                seg = segments[sid]
                v = pause_values(d["t_s"], d[p], seg["start_s"], seg["end_s"], seg["kind"])
            else:
                v = rest_values(d["t_s"], d[p], edge_s, False)
            if len(v):
                vals.append(v)
                sw.append(sid)
        if not vals and p == "LipW":
            nv = [(s, d["attrs"].get("lipw_neutral_px", np.nan)) for s, d in params]
            nv = [(s, float(v)) for s, v in nv if v is not None and np.isfinite(float(v))]
            if nv:
                out[p] = (float(np.median([v for _, v in nv])), [s for s, _ in nv])
                continue
        out[p] = (float(np.median(np.concatenate(vals))), sw) if vals else (np.nan, [])
    return out, source, flagged


def run(args) -> int:
    setup_logging()
    from pipeline.atomic import sha256_file, write_json
    from pipeline.normalise import REST_EDGE_S, build_normalisation
    from pipeline.sweep import read_stage_h5

    params, targets, estimates, skipped = [], [], {}, {}
    calibration = None
    for path in args.parameters:
        data, st = read_stage_h5(path)
        sid = st["name"] or Path(path).stem
        if data is None:
            skipped[sid] = f"parameters {st['status']}: {st['reason']}"
            continue
        params.append((sid, data))
        estimates[sid] = data["attrs"].get("estimates", {})
        calibration = calibration or data["attrs"].get("calibration")
    for path in args.targets:
        data, st = read_stage_h5(path)
        sid = st["name"] or Path(path).stem
        if data is None:
            skipped.setdefault(sid, f"targets {st['status']}: {st['reason']}")
            continue
        if len(data.get("role", [])):
            targets.append((sid, data))
    segments = {}
    for path in args.segments:
        data, st = read_stage_h5(path)
        if data is not None:
            segments[st["name"] or Path(path).stem] = data
    neutrals, neutral_source, neutral_flagged = neutral_values(params, REST_EDGE_S, segments)
    doc = build_normalisation(targets, neutrals, estimates, calibration)
    doc["skipped"] = skipped
    doc["neutral_source"] = neutral_source
    lipw_units = {d["attrs"].get("lipw_units", "px") for _, d in params
                  if d["attrs"].get("lipw_status") == "ok"}
    if lipw_units == {"mm"}:  # LipW from lip-corner coils throughout
        doc["parameters"]["LipW"]["units"] = "mm"
    elif len(lipw_units) > 1:
        doc["flags"].append("LipW mixes video (px) and lip-corner coils (mm) across sweeps: "
                            "its normalisation is not meaningful")
    if neutral_flagged:
        doc["flags"].append(f"neutral positions from the {neutral_source}: the speaker may "
                            "already move there (record rest trials or label pauses)")
    doc["provenance"] = step_info("normalise", {}, list(args.parameters) + list(args.targets))
    doc["inputs"] = doc["provenance"]["inputs"]
    doc["code_version"] = doc["provenance"]["code_version"]
    for f in doc["flags"]:
        log.warning("normalisation: %s", f)
    write_json(args.out, doc)
    log.info("normalisation from %d sweeps with targets (%d skipped)", len(targets), len(skipped))
    return 0
