"""``python -m pipeline <step> ...``: a thin dispatcher over ``pipeline.steps``.

Each step lives in ``pipeline/steps/<step>.py`` with ``add_arguments(parser)`` and
``run(args) -> int``; modules are imported only when their step runs, so that a job pays
for the imports it needs and no more.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: step name -> (module, one-line help)
STEPS = {
    "simulate": ("pipeline.steps.simulate", "write the virtual speaker's demo corpus"),
    "consistency": ("pipeline.steps.consistency", "cross-sweep consistency of a session"),
    "ingest": ("pipeline.steps.ingest", "read one raw sweep into the canonical HDF5 sweep"),
    "reference-frame": ("pipeline.steps.reference_frame", "the session's head reference frame"),
    "headcorrect": ("pipeline.steps.headcorrect", "remove head motion from one sweep"),
    "calibrate": ("pipeline.steps.calibrate", "a speaker's calibration of eq. 3b-3e"),
    "fetch-model": ("pipeline.steps.fetch_model", "get the face-landmark model file"),
    "lipwidth": ("pipeline.steps.lipwidth", "measure lip width from one sweep's video"),
    "lipwidth-qa": ("pipeline.steps.lipwidth_qa", "lip width QA figure of one sweep"),
    "segment": ("pipeline.steps.segment", "phone segments of one sweep"),
    "parameters": ("pipeline.steps.parameters", "motion parameters (eq. 3a-e) of one sweep"),
    "targets": ("pipeline.steps.targets", "target frames and values of one sweep"),
    "process-sweep": ("pipeline.steps.process_sweep",
                      "one sweep's stages in order, ingest to targets and its lip-width QA"),
    "batch-manifest": ("pipeline.steps.batch_manifest",
                       "the record that a batch of sweeps is complete (sweeps_per_job > 1)"),
    "normalise": ("pipeline.steps.normalise", "corpus normalisation of the parameters"),
    "pattern-db": ("pipeline.steps.pattern_db", "the pattern database P(C|V), P(V|C)"),
    "tokens": ("pipeline.steps.tokens", "token table and token pattern database"),
    "token-fit": ("pipeline.steps.token_fit", "dominance model fitted to utterance chains"),
    "utterance-eval": ("pipeline.steps.utterance_eval", "k-fold evaluation over utterances"),
    "fit-dominance": ("pipeline.steps.fit_dominance", "fit the dominance model (one parameter)"),
    "merge-dominance": ("pipeline.steps.merge_dominance", "merge per-parameter fits into a model"),
    "cross-validate": ("pipeline.steps.cross_validate", "held-out errors of the refitted models"),
    "evaluate": ("pipeline.steps.evaluate", "cross-validated errors of both models"),
    "synthesize": ("pipeline.steps.synthesize", "parameter tracks from a phone chain"),
    "face-model": ("pipeline.steps.face_model", "the speaker's face model (displacers)"),
    "animate": ("pipeline.steps.animate", "render a phone chain or tracks as a face video"),
    "face-demo": ("pipeline.steps.face_demo", "render the demo phrases and a pattern sweep"),
    "qa": ("pipeline.steps.qa", "QA plot of one pattern"),
    "demo-check": ("pipeline.steps.demo_check", "the virtual speaker's outputs against its truth"),
    "report": ("pipeline.steps.report", "the HTML report"),
    "viewer": ("pipeline.steps.viewer", "the interactive sweep viewer of one speaker"),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m pipeline",
                                     description="MASSY articulation pipeline")
    sub = parser.add_subparsers(dest="step", metavar="<step>", required=True)
    if argv and argv[0] in STEPS:
        # build only the chosen step's parser: importing every step would cost every job
        name = argv[0]
        mod = importlib.import_module(STEPS[name][0])
        p = sub.add_parser(name, help=STEPS[name][1])
        mod.add_arguments(p)
        return int(mod.run(parser.parse_args(argv)) or 0)
    for name, (_, help_) in STEPS.items():
        sub.add_parser(name, help=help_, add_help=False)
    parser.parse_args(argv)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
