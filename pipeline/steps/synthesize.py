"""Step ``synthesize``: motion parameter tracks from an MBROLA .pho or a phone list."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import add_options_argument, parse_options


def add_arguments(p):
    p.add_argument("--model", required=True, choices=("pattern", "dominance"))
    p.add_argument("--db", required=True, type=Path, help="pattern_db.h5")
    p.add_argument("--dominance", type=Path, default=None,
                   help="dominance.h5 (or .json); needed with --model dominance")
    p.add_argument("--normalisation", type=Path, default=None,
                   help="normalisation.json of the database (recorded in the output)")
    p.add_argument("--input", required=True,
                   help="MBROLA .pho or 'phone duration_ms' lines; '-' reads stdin")
    p.add_argument("--rate", type=float, default=None, help="frame rate in Hz (default 100)")
    p.add_argument("--hold-fraction", type=float, default=None,
                   help="fraction of each phone its target is held (default 0.6)")
    p.add_argument("--pause-symbols", nargs="*", default=[], metavar="SYMBOL",
                   help="a voice's own pause, breath or noise symbols, read as pauses")
    p.add_argument("--out", required=True, type=Path, help="tracks: .csv or .tsv")
    p.add_argument("--json", type=Path, default=None, help="targets, fallbacks and settings")
    add_options_argument(p)


def _work(args, opts) -> dict:
    import sys

    from pipeline.atomic import sha256_file
    from pipeline.errors import InputError
    from pipeline.patterndb import load_pattern_db
    from pipeline.phonechain import read_phone_file

    rate = float(args.rate if args.rate is not None else opts["frame_rate_hz"])
    if not rate > 0:
        raise InputError("--rate", "value", "a positive frame rate in Hz", repr(rate))
    hold = args.hold_fraction if args.hold_fraction is not None else \
        opts["hold_fraction_per_param"] or opts["hold_fraction"]
    if isinstance(hold, dict):
        hold = {k: float(v) for k, v in hold.items()}
        hold_default = float(opts["hold_fraction"])
        from pipeline.inventory import PARAMETERS
        hold = {p: hold.get(p, hold_default) for p in PARAMETERS}
        bad = [v for v in hold.values() if not 0 <= v <= 1]
    else:
        hold = float(hold)
        bad = [] if 0 <= hold <= 1 else [hold]
    if bad:
        raise InputError("--hold-fraction", "value", "a fraction in [0, 1]", repr(bad[0]))
    suffix = args.out.suffix.lower()
    if suffix not in (".csv", ".tsv"):
        raise InputError(args.out, "file name", "a .csv or .tsv output", repr(suffix))
    if args.input == "-":
        chain = read_phone_file("<stdin>", sys.stdin.read(), args.pause_symbols)
    else:
        chain = read_phone_file(args.input, pauses=args.pause_symbols)
    from pipeline.synthesize import check_frames

    check_frames(chain.duration_s, rate, args.input)
    db = load_pattern_db(args.db)
    if args.model == "dominance":
        if args.dominance is None:
            raise InputError("--dominance", "argument", "a dominance model file with "
                             "--model dominance", "none")
        from pipeline.fit import load_model
        from pipeline.synthesize import synthesize

        dom = load_model(args.dominance)
        missing = [p for p in db.parameters if p not in dom.I]
        if missing:
            raise InputError(args.dominance, "parameters", "all six parameters",
                             f"no {', '.join(missing)}")
        syn = synthesize(chain, "dominance", dominance=dom, rate_hz=rate, hold_fraction=hold,
                         abort=opts["abort"])
    else:
        from pipeline.patternmodel import PatternModel
        from pipeline.synthesize import synthesize

        syn = synthesize(chain, "pattern", pattern_model=PatternModel(db), rate_hz=rate,
                         hold_fraction=hold)
    norm = None
    if args.normalisation is not None:
        import json
        try:
            json.loads(Path(args.normalisation).read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise InputError(args.normalisation, "file", "a normalisation JSON", str(e)) \
                from None
        norm = {"path": str(args.normalisation), "sha256": sha256_file(args.normalisation)}
    return {"syn": syn, "rate": rate, "hold": hold, "norm": norm,
            "db_sha256": sha256_file(args.db)}


def _write(args, res) -> None:
    import numpy as np

    from pipeline import __version__
    from pipeline.atomic import write_json, write_text
    from pipeline.inventory import PARAMETERS
    from pipeline.synthesize import targets_record, tracks_table

    syn = res["syn"]
    sep = "\t" if args.out.suffix.lower() == ".tsv" else ","
    table = tracks_table(syn)
    body = "\n".join(sep.join(f"{x:.6g}" for x in row) for row in table.tolist()) \
        if len(table) < 2000 else None
    if body is None:  # savetxt is much faster for long tracks
        import io
        buf = io.StringIO()
        np.savetxt(buf, table, fmt="%.6g", delimiter=sep)
        body = buf.getvalue().rstrip("\n")
    write_text(args.out, sep.join(("t_s",) + PARAMETERS) + "\n" + body + ("\n" if body else ""))
    if args.json is not None:
        write_json(args.json, {
            "model": args.model, "input": str(args.input), "rate_hz": res["rate"],
            "hold_fraction": res["hold"], "units": "normalised", "duration_s":
                syn.chain.duration_s, "n_frames": int(syn.t_s.size),
            "parameters": list(PARAMETERS), "visemes": targets_record(syn),
            "fallbacks": syn.warnings, "normalisation": res["norm"],
            "db": str(args.db), "db_sha256": res["db_sha256"],
            "dominance": str(args.dominance) if args.dominance else None,
            "code_version": __version__})


def run(args) -> int:
    import sys

    from pipeline.errors import PipelineError

    try:
        opts = parse_options(args, "synthesis")
        res = _work(args, opts)
        _write(args, res)
    except PipelineError as e:
        print(f"synthesize: {e}", file=sys.stderr)
        return 2
    for w in res["syn"].warnings:
        print(f"synthesize: warning: {w['message']}", file=sys.stderr)
    return 0
