"""``targets``: target frames (minimum motion) and values of one sweep."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import (add_options_argument, log, parse_options, rejecting,
                                    setup_logging, step_info, upstream_rejected)

STAGE = "targets"


def add_arguments(p):
    p.add_argument("--parameters", required=True, type=Path, help="parameters .h5")
    p.add_argument("--segments", required=True, type=Path, help="segments .h5")
    p.add_argument("--out", required=True, type=Path, help="targets .h5")
    add_options_argument(p)


def targets_of(params: dict, segs: dict, opts: dict, source: str = ""):
    """``(targets table, attrs)`` from the loaded parameters and segments files."""
    import numpy as np

    from pipeline.targets import pick_targets, target_rows

    sattrs = segs.get("attrs", {})
    pattrs = params.get("attrs", {})
    syllable = int(opts["syllable"])
    mode = opts["mode"] or sattrs.get("mode", "pattern")
    attrs = {"pattern": sattrs.get("pattern", ""), "syllable": syllable, "mode": mode,
             "source": sattrs.get("source", ""), "kind": sattrs.get("kind", "pattern"),
             "lipw_status": pattrs.get("lipw_status", "")}
    table = {"start_s": np.asarray(segs["start_s"]), "end_s": np.asarray(segs["end_s"]),
             "phone": segs["phone"], "viseme": segs["viseme"], "kind": segs["kind"],
             "syllable": np.asarray(segs["syllable"])}
    rows = [] if mode == "rest" else target_rows(table, mode, syllable)
    out = pick_targets(params, table, rows,
                       smoothing_s=float(opts["velocity_smoothing_s"]),
                       flat_tolerance=float(opts["flat_tolerance"]),
                       lipw_neutral_px=float(pattrs.get("lipw_neutral_px", np.nan)),
                       source=source,
                       lipw_core_fraction=float(opts["lipw_core_fraction"]),
                       core_fraction=float(opts["core_fraction"]))
    if mode == "all":
        # every labelled utterance: the tokens' chain and contexts (pipeline/tokens.py)
        from pipeline.tokens import token_columns

        cols, chain = token_columns(table, rows)
        out.update(cols)
        out.update(chain)
        attrs["phones"] = sattrs.get("phones", "")
        attrs["unmapped"] = sattrs.get("unmapped", [])
        attrs["n_tokens"] = int((cols["token"] >= 0).sum())
    return out, attrs


def run(args) -> int:
    setup_logging()
    from pipeline.sweep import read_stage_h5, read_status, write_stage_h5

    opts = parse_options(args, "targets")
    info = step_info(STAGE, opts, [args.parameters, args.segments])
    pst, sst = read_status(args.parameters), read_status(args.segments)
    for key in ("pattern", "kind"):
        info[key] = sst["info"].get(key, pst["info"].get(key, ""))
    for st in (pst, sst):
        if st["status"] != "ok":
            return upstream_rejected(st, STAGE, args.out, info)

    def work():
        params, _ = read_stage_h5(args.parameters)
        segs, _ = read_stage_h5(args.segments)
        out, attrs = targets_of(params, segs, opts, source=str(args.segments))
        log.info("sweep %s: %d targets (pattern %r)", pst["name"], len(out["role"]),
                 attrs["pattern"])
        write_stage_h5(args.out, STAGE, out, attrs=attrs, name=pst["name"],
                       speaker=pst["speaker"], info=info)

    return rejecting(STAGE, args.out, name=pst["name"], speaker=pst["speaker"], info=info)(work)
