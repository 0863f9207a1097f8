"""``pattern-db``: the pattern database P(C|V), P(V|C) of one speaker (HDF5 + tidy CSV)."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import log, setup_logging, step_info

STAGE = "pattern_db"


def add_arguments(p):
    p.add_argument("--speaker", required=True)
    p.add_argument("--targets", required=True, nargs="+", type=Path,
                   help="every sweep's targets .h5, in corpus order")
    p.add_argument("--normalisation", required=True, type=Path, help="normalisation.json")
    p.add_argument("--out", required=True, type=Path, help="pattern_db.h5")
    p.add_argument("--csv", required=True, type=Path, help="tidy CSV")


def read_target_records(paths) -> list[dict]:
    """One record per targets file (see ``patterns.build_pattern_db``)."""
    from pipeline.sweep import read_stage_h5

    recs = []
    for path in paths:
        data, st = read_stage_h5(path)
        attrs = data["attrs"] if data is not None else {}
        recs.append({"sweep": st["name"] or Path(path).stem, "status": st["status"],
                     "reason": st["reason"], "table": data, "attrs": attrs,
                     "pattern": attrs.get("pattern") or st["info"].get("pattern", "")})
    return recs


def run(args) -> int:
    setup_logging()
    from pipeline.atomic import sha256_file
    from pipeline.normalise import load_normalisation
    from pipeline.patterndb import save_pattern_db
    from pipeline.patterns import build_pattern_db, write_csv

    norm = load_normalisation(args.normalisation)
    recs = read_target_records(args.targets)
    syl = next((int(r["attrs"]["syllable"]) for r in recs
                if r["status"] == "ok" and "syllable" in r["attrs"]), 3)
    prov = step_info("pattern_db", {"speaker": args.speaker},
                     [args.normalisation] + list(args.targets))
    attrs = {"normalisation_sha256": sha256_file(args.normalisation),
             "normalisation_file": str(args.normalisation), "code_version": prov["code_version"],
             "n_target_files": len(recs), "config_hash": prov["config_hash"],
             "inputs": prov["inputs"]}
    db = build_pattern_db(args.speaker, recs, norm, syllable=syl, attrs=attrs)
    db.attrs.update(n_present=int(db.present.sum()), n_holes=len(db.holes))
    save_pattern_db(args.out, db)
    write_csv(args.csv, db)
    log.info("pattern database of %s: %d of %d patterns present, %d holes", args.speaker,
             int(db.present.sum()), db.present.size, len(db.holes))
    return 0
