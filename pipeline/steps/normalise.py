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


def run(args) -> int:
    setup_logging()
    from pipeline.atomic import write_json
    from pipeline.normalise import REST_EDGE_S, build_normalisation, neutral_values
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
