"""``python -m pipeline <step> ...``: a thin dispatcher over ``pipeline.steps``.

Each step lives in ``pipeline/steps/<step>.py`` with ``add_arguments(parser)`` and
``run(args) -> int``; modules are imported only when their step runs, so that a job pays
for the imports it needs and no more.

``python -m pipeline A ... --then B ... --then C ...`` runs the steps A, B, C one after the
other in one process and stops at the first that fails: one workflow job for a sweep's chain of
cheap steps (each still reads and writes its own files), which saves a scheduler round and a
process per step.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: step name -> (module, one-line help)
STEPS = {
    "simulate": ("pipeline.steps.simulate", "write the virtual speaker's demo corpus"),
    "ingest": ("pipeline.steps.ingest", "read one raw sweep into the canonical HDF5 sweep"),
    "headcorrect": ("pipeline.steps.headcorrect", "remove head motion from one sweep"),
    "fetch-model": ("pipeline.steps.fetch_model", "get the face-landmark model file"),
    "lipwidth": ("pipeline.steps.lipwidth", "measure lip width from one sweep's video"),
    "lipwidth-qa": ("pipeline.steps.lipwidth_qa", "lip width QA figure of one sweep"),
    "segment": ("pipeline.steps.segment", "phone segments of one sweep"),
    "parameters": ("pipeline.steps.parameters", "motion parameters (eq. 3a-e) of one sweep"),
    "targets": ("pipeline.steps.targets", "target frames and values of one sweep"),
    "normalise": ("pipeline.steps.normalise", "corpus normalisation of the parameters"),
    "pattern-db": ("pipeline.steps.pattern_db", "the pattern database P(C|V), P(V|C)"),
    "fit-dominance": ("pipeline.steps.fit_dominance", "fit the dominance model (one parameter)"),
    "merge-dominance": ("pipeline.steps.fit_dominance", "merge per-parameter fits into one model"),
    "cross-validate": ("pipeline.steps.cross_validate", "held-out errors of the refitted models"),
    "evaluate": ("pipeline.steps.evaluate", "cross-validated errors of both models"),
    "synthesize": ("pipeline.steps.synthesize", "parameter tracks from a phone chain"),
    "qa": ("pipeline.steps.qa", "QA plot of one pattern"),
    "report": ("pipeline.steps.report", "the HTML report"),
    "viewer": ("pipeline.steps.viewer", "the interactive sweep viewer of one speaker"),
}


THEN = "--then"


def split_chain(argv: list[str]) -> list[list[str]]:
    """``[A, ..., --then, B, ...]`` -> ``[[A, ...], [B, ...]]``."""
    out = [[]]
    for a in argv:
        if a == THEN:
            out.append([])
        else:
            out[-1].append(a)
    return out


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if THEN in argv:
        for part in split_chain(argv):
            if not part:
                raise SystemExit(f"python -m pipeline: a step is missing around {THEN}")
            code = main_one(part)
            if code:
                return code
        return 0
    return main_one(argv)


def main_one(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipeline",
                                     description="MASSY articulation pipeline")
    sub = parser.add_subparsers(dest="step", metavar="<step>", required=True)
    if argv and argv[0] in STEPS:
        # build only the chosen step's parser: importing every step would cost every job
        name = argv[0]
        mod = importlib.import_module(STEPS[name][0])
        p = sub.add_parser(name, help=STEPS[name][1])
        mod.add_arguments(p) if name != "merge-dominance" else mod.add_merge_arguments(p)
        args = parser.parse_args(argv)
        runner = mod.run if name != "merge-dominance" else mod.run_merge
        return int(runner(args) or 0)
    for name, (_, help_) in STEPS.items():
        sub.add_parser(name, help=help_, add_help=False)
    parser.parse_args(argv)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
