"""``token-fit``: the dominance model fitted to the tokens in their utterance chains."""

from __future__ import annotations

import os
from pathlib import Path

from pipeline.steps._common import add_options_argument, log, parse_options, setup_logging, \
    step_info

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread per worker process

STAGE = "token_fit"


def add_arguments(p):
    p.add_argument("--session", required=True, type=Path)
    p.add_argument("--targets", required=True, nargs="+", type=Path)
    p.add_argument("--normalisation", required=True, type=Path)
    p.add_argument("--out", required=True, type=Path, help="token_dominance.json")
    p.add_argument("--threads", type=int, default=1)
    add_options_argument(p)


def run(args) -> int:
    setup_logging()
    from pipeline.atomic import write_json
    from pipeline.steps.tokens import load_corpus
    from pipeline.tokenfit import fit_all, fits_to_json

    opts = parse_options(args, "fit")
    phoneset, utts, _, _ = load_corpus(args.session, args.targets, args.normalisation)
    fits = fit_all(utts, phoneset.visemes, starts=int(opts["token_starts"]),
                   abort=opts["token_abort"], processes=args.threads)
    meta = {"phones": phoneset.name, "consonants": list(phoneset.consonants),
            "vowels": list(phoneset.vowels), "n_utterances": len(utts),
            "info": step_info(STAGE, opts, [args.session, args.normalisation])}
    doc = fits_to_json(fits, meta)
    # a parameter without any measured token (LipW without video) is not a model's defect
    measured = {p: f for p, f in fits.items() if f.n_tokens}
    bad = sorted({f.reason for f in measured.values() if not f.determined})
    doc["determined"] = bool(measured) and not bad
    doc["reason"] = "; ".join(bad) if measured else "no tokens with a finite target"
    doc["unmeasured"] = sorted(set(fits) - set(measured))
    write_json(args.out, doc)
    for p, f in fits.items():
        log.info("%s: RMSE %.4f over %d tokens, %d of %d D identifiable%s", p, f.rmse,
                 f.n_tokens, int(f.identifiable.sum()), int(f.observed.sum()),
                 "" if f.determined else f" (underdetermined: {f.reason})")
    return 0
