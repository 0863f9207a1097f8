"""``python -m pipeline merge-dominance``: one dominance model from the per-parameter fits."""

from __future__ import annotations

from pathlib import Path

from pipeline.steps._common import log, setup_logging


def add_arguments(p):
    p.add_argument("--inputs", required=True, nargs="+", type=Path,
                   help="per-parameter model files")
    p.add_argument("--out", required=True, type=Path, help="merged model (HDF5)")
    p.add_argument("--json", type=Path, default=None, help="merged model (JSON)")


def run(args) -> int:
    import sys

    from pipeline.errors import PipelineError
    from pipeline.fit import merge_models, save_model

    setup_logging()
    try:
        model = merge_models(args.inputs)
    except PipelineError as e:
        print(f"merge-dominance: {e}", file=sys.stderr)
        return 2
    save_model(args.out, model, json_path=args.json)
    log.info("merged %d parameters into %s", len(model.params), args.out)
    return 0
