"""The pattern database (seed 2.3, 4.1) from the per-sweep targets and the normalisation.

For every CV pair of the 9 x 15 corpus: P(C|V) (the consonant's target) and P(V|C) (the
vowel's) of the six parameters, normalised, with the raw values, target times, the sweep they
came from and QC flags. A pattern that was not recorded, or whose every sweep was rejected, is
a hole with a reason; a pattern recorded more than once takes its first valid sweep and flags
the others as duplicates.
"""

from __future__ import annotations

import numpy as np

from pipeline.inventory import CONSONANT_IDS, PARAM_RANGE, PARAMETERS, PATTERN_IDS, VOWEL_IDS
from pipeline.patterndb import SHAPE, PatternDB
from pipeline.normalise import normalise

ROLES = ("C", "V")


def _usable(rec: dict) -> bool:
    tab = rec.get("table")
    if rec.get("status") != "ok" or tab is None:
        return False
    return "C" in tab.get("role", []) and "V" in tab.get("role", [])


def build_pattern_db(speaker: str, sweeps: list[dict], norm: dict, syllable: int = 3,
                     attrs: dict | None = None) -> PatternDB:
    """PatternDB of ``speaker``.

    sweeps: in corpus order, one record per targets file: ``sweep`` (id), ``status``,
    ``reason``, ``pattern`` (id or ""), ``table`` (targets table when ok, else None) and
    ``attrs`` (the targets file's attrs). norm: the loaded normalisation."""
    tabs = {k: {p: np.full(SHAPE, np.nan) for p in PARAMETERS}
            for k in ("P_CV", "P_VC", "raw_CV", "raw_VC", "time_CV", "time_VC")}
    present = np.zeros(SHAPE, dtype=bool)
    sweep_of = np.full(SHAPE, "", dtype=object)
    flags_of = np.full(SHAPE, "", dtype=object)
    holes = {}
    by_pattern: dict[str, list[dict]] = {}
    for rec in sweeps:
        if rec.get("pattern") in PATTERN_IDS:
            by_pattern.setdefault(rec["pattern"], []).append(rec)
    unusable = [p for p in PARAMETERS if not norm["parameters"].get(p, {}).get("usable")]
    for pid in PATTERN_IDS:
        c_id, v_id = pid.split("-")
        ci, vi = CONSONANT_IDS.index(c_id), VOWEL_IDS.index(v_id)
        recs = by_pattern.get(pid, [])
        good = [r for r in recs if _usable(r)]
        if not good:
            if not recs:
                holes[pid] = "not recorded"
            else:
                holes[pid] = "; ".join(
                    f"{r['sweep']}: {r.get('reason') or r.get('status') or 'no C/V targets'}"
                    for r in recs)
            continue
        rec = good[0]
        tab = rec["table"]
        flags = []
        for other in recs:
            if other is not rec:
                flags.append(f"duplicate:{other['sweep']}" if _usable(other)
                             else f"also_rejected:{other['sweep']}")
        if (rec.get("attrs") or {}).get("source") == "auto":
            flags.append("auto_segments")
        for role, key in (("C", "CV"), ("V", "VC")):
            i = list(tab["role"]).index(role)
            fl = tab.get("flags", [""] * len(tab["role"]))[i]
            flags += [f"{role}:{f}" for f in fl.split(";") if f]
            for p in PARAMETERS:
                raw = float(np.asarray(tab[f"value_{p}"])[i])
                val = float(normalise(p, raw, norm))
                tabs[f"raw_{key}"][p][ci, vi] = raw
                tabs[f"P_{key}"][p][ci, vi] = val
                tabs[f"time_{key}"][p][ci, vi] = float(np.asarray(tab[f"time_{p}"])[i])
                lo, hi = PARAM_RANGE[p]
                if np.isfinite(val) and not (lo - 1e-6 <= val <= hi + 1e-6):
                    flags.append(f"{role}:out_of_range:{p}")
        flags += [f"norm_unusable:{p}" for p in unusable]
        present[ci, vi] = True
        sweep_of[ci, vi] = rec["sweep"]
        flags_of[ci, vi] = ";".join(flags)
    return PatternDB(speaker=speaker, P_CV=tabs["P_CV"], P_VC=tabs["P_VC"], present=present,
                     syllable=syllable, holes=holes, raw_CV=tabs["raw_CV"],
                     raw_VC=tabs["raw_VC"], time_CV=tabs["time_CV"], time_VC=tabs["time_VC"],
                     sweep=sweep_of, flags=flags_of, attrs=dict(attrs or {}))


def tidy_rows(db: PatternDB) -> list[dict]:
    """One row per pattern x role x parameter (holes included, with NaN and the reason)."""
    rows = []
    for ci, c in enumerate(CONSONANT_IDS):
        for vi, v in enumerate(VOWEL_IDS):
            pid = f"{c}-{v}"
            for role, key in (("C", "CV"), ("V", "VC")):
                for p in PARAMETERS:
                    hole = not db.present[ci, vi]
                    rows.append({
                        "speaker": db.speaker, "consonant": c, "vowel": v, "pattern": pid,
                        "role": role, "param": p,
                        "value": getattr(db, f"P_{key}")[p][ci, vi],
                        "raw": db.__dict__[f"raw_{key}"].get(p, np.full(SHAPE, np.nan))[ci, vi],
                        "time_s": db.__dict__[f"time_{key}"].get(p, np.full(SHAPE, np.nan))[ci, vi],
                        "sweep": db.sweep[ci, vi],
                        "flags": f"hole: {db.holes.get(pid, '')}" if hole else db.flags[ci, vi],
                    })
    return rows


def write_csv(path, db: PatternDB) -> None:
    """The tidy CSV of the database (atomic)."""
    import pandas as pd

    from pipeline.atomic import write_text

    df = pd.DataFrame(tidy_rows(db))
    write_text(path, df.to_csv(index=False, float_format="%.6g"))
