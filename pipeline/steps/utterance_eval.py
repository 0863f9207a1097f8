"""``utterance-eval``: k-fold evaluation over utterances of the three models (targets and
trajectories against the measured tracks), and its figure."""

from __future__ import annotations

import os
from pathlib import Path

from pipeline.steps._common import add_options_argument, log, parse_options, setup_logging, \
    step_info

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

STAGE = "utterance_eval"


def add_arguments(p):
    p.add_argument("--session", required=True, type=Path)
    p.add_argument("--targets", required=True, nargs="+", type=Path)
    p.add_argument("--parameters", required=True, nargs="+", type=Path,
                   help="every sweep's parameters .h5 (the measured tracks)")
    p.add_argument("--normalisation", required=True, type=Path)
    p.add_argument("--out", required=True, type=Path, help="utterance_eval.json")
    p.add_argument("--plot", type=Path, help="PNG of measured vs predicted tracks")
    p.add_argument("--threads", type=int, default=1)
    add_options_argument(p)


def read_tracks(paths, names, norm) -> dict:
    """sweep -> {"t_s", param: normalised track, "raw_<param>": raw track}."""
    import numpy as np

    from pipeline.inventory import PARAMETERS
    from pipeline.normalise import normalise
    from pipeline.sweep import read_stage_h5

    out = {}
    for path in paths:
        data, st = read_stage_h5(path)
        name = st["name"] or Path(path).stem
        if data is None or name not in names:
            continue
        tr = {"t_s": np.asarray(data["t_s"], float)}
        for p in PARAMETERS:
            if p in data:
                raw = np.asarray(data[p], float)
                tr[f"raw_{p}"] = raw
                tr[p] = np.asarray(normalise(p, raw, norm), float)
        out[name] = tr
    return out


def run(args) -> int:
    setup_logging()
    from pipeline.atomic import write_json
    from pipeline.steps.tokens import load_corpus
    from pipeline.uttereval import evaluate_utterances, literature_lines, plot_examples

    from pipeline.config import section_options

    opts = parse_options(args)  # {"fit": ..., "synthesis": ...}
    fit = section_options("fit", opts.get("fit"))
    syn = section_options("synthesis", opts.get("synthesis"))
    phoneset, utts, _, norm = load_corpus(args.session, args.targets, args.normalisation)
    tracks = read_tracks(args.parameters, {u["utterance"] for u in utts}, norm)
    doc = evaluate_utterances(utts, tracks, norm, phoneset, k=int(fit["eval_folds"]),
                              seed=int(fit["seed"]), starts=int(fit["token_starts"]),
                              processes=args.threads,
                              hold_fraction=float(syn["hold_fraction"]))
    doc["phones"] = phoneset.name
    doc["info"] = step_info(STAGE, opts, [args.session, args.normalisation])
    write_json(args.out, doc)
    if args.plot:
        plot_examples(doc, args.plot)
    for line in literature_lines(doc) or [doc.get("reason", "")]:
        log.info("%s", line)
    return 0
