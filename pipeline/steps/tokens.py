"""``tokens``: the corpus token table (CSV) and the token pattern database (JSON) of one
speaker, from every sweep's targets."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import log, setup_logging, step_info

STAGE = "tokens"


def add_arguments(p):
    p.add_argument("--speaker", required=True)
    p.add_argument("--session", required=True, type=Path, help="session.yaml (its phones:)")
    p.add_argument("--targets", required=True, nargs="+", type=Path,
                   help="every sweep's targets .h5, in corpus order")
    p.add_argument("--normalisation", required=True, type=Path, help="normalisation.json")
    p.add_argument("--csv", required=True, type=Path, help="tokens.csv")
    p.add_argument("--out", required=True, type=Path, help="token_db.json")


def load_corpus(session_path, targets, normalisation):
    """``(phone set, utterances, records, normalisation)`` of a speaker's targets files."""
    from pipeline.normalise import load_normalisation
    from pipeline.phonesets import session_phoneset
    from pipeline.session import load_session
    from pipeline.steps.pattern_db import read_target_records
    from pipeline.tokens import utterances_from_targets

    phoneset = session_phoneset(load_session(session_path))
    norm = load_normalisation(normalisation)
    recs = read_target_records(targets)
    return phoneset, utterances_from_targets(recs, norm), recs, norm


def sweep_notes(recs) -> list[dict]:
    """Per sweep of mode ``all`` (or rejected): its tokens, unmapped labels, status."""
    out = []
    for r in recs:
        a = r.get("attrs") or {}
        if r["status"] == "ok" and a.get("mode") != "all":
            continue
        if r["status"] != "ok" and r.get("pattern"):
            continue  # a rejected pattern sweep: the pattern database lists it
        out.append({"sweep": r["sweep"], "status": r["status"], "reason": r.get("reason", ""),
                    "n_tokens": int(a.get("n_tokens", 0)), "phones": a.get("phones", ""),
                    "unmapped": list(a.get("unmapped", []))})
    return out


def run(args) -> int:
    setup_logging()
    import pandas as pd

    from pipeline.atomic import write_json, write_text
    from pipeline.tokens import build_token_db, token_db_to_json, token_rows

    phoneset, utts, recs, norm = load_corpus(args.session, args.targets, args.normalisation)
    rows = token_rows(args.speaker, utts)
    cols = ["speaker", "utterance", "token", "phone", "viseme", "role", "start_s", "end_s",
            "chain_pos", "left_vowel", "right_vowel", "left_consonant", "right_consonant",
            "dist_left", "dist_right"]
    df = pd.DataFrame(rows) if rows else pd.DataFrame(columns=cols)
    write_text(args.csv, df.to_csv(index=False, float_format="%.6g"))
    db = token_db_to_json(build_token_db(utts, phoneset))
    db.update(speaker=args.speaker, sweeps=sweep_notes(recs),
              info=step_info(STAGE, {"speaker": args.speaker},
                             [args.session, args.normalisation]))
    write_json(args.out, db)
    log.info("tokens of %s: %d tokens in %d utterances (phone set %s)", args.speaker,
             len(rows), len(utts), phoneset.name)
    return 0
