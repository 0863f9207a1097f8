# Everything computed at parse time: config validation, speakers, sweep sheets, input functions.

import json
import os
import re
from pathlib import Path

from snakemake.utils import validate

from pipeline.session import find_sessions, load_session, sweep_inputs, sweep_sheet
from pipeline.inventory import PARAMETERS, PATTERN_IDS

validate(config, workflow.source_path("../schemas/config.schema.yaml"))

DERIVED = config["derived"]
REPORTS = config["reports"]
DEMO = config["demo"]
DEMO_MODE = bool(DEMO["enabled"]) and Path(config["raw"]) == Path(DEMO["folder"])


def _demo_sessions():
    from pipeline.simulate import demo_sessions

    return demo_sessions(DEMO)  # {speaker: session doc}; the files appear when simulated


def _load_sessions():
    """speaker -> (session.yaml path, Session, sheet rows)."""
    from pipeline.session import Session

    out = {}
    if DEMO_MODE:
        for spk, (rel, doc) in _demo_sessions().items():
            path = Path(DEMO["folder"]) / rel
            s = Session(path, doc)
            out[spk] = (path, s, sweep_sheet(s))
    else:
        for path in find_sessions(config["raw"]):
            s = load_session(path)
            if s.speaker in out:
                raise ValueError(f"{path}: speaker {s.speaker!r} also in {out[s.speaker][0]}")
            out[s.speaker] = (path, s, sweep_sheet(s))
    if not out:
        raise ValueError(f"{config['raw']}: no session.yaml found (nor in its sub-folders)")
    return out


SESSIONS = _load_sessions()
SPEAKERS = sorted(SESSIONS)
SWEEPS = {spk: [r["sweep"] for r in rows] for spk, (_, _, rows) in SESSIONS.items()}
ROWS = {(spk, r["sweep"]): r for spk, (_, _, rows) in SESSIONS.items() for r in rows}


def _alternation(values):
    return "|".join(sorted({v.replace(".", r"\.") for v in values})) or "^$"


wildcard_constraints:
    speaker=_alternation(SPEAKERS),
    sweep=_alternation([s for v in SWEEPS.values() for s in v]),
    param=_alternation(PARAMETERS),
    pattern=_alternation(PATTERN_IDS),


_JOB_SERVER = {}


def start_job_server():
    """Imports once for all jobs of this run (pipeline/server.py); jobs fall back without it."""
    if config["fork_server"] and os.name == "posix":
        from pipeline.server import start

        _JOB_SERVER["proc"], _JOB_SERVER["path"] = start(
            sessions=[str(path) for path, _, _ in SESSIONS.values()])


def stop_job_server():
    from pipeline.server import stop

    stop(_JOB_SERVER.pop("proc", None), _JOB_SERVER.pop("path", None))


def opts(section):
    """A config section as JSON, passed to steps as --options (changes re-run the rule).

    A constant string, not a function: Snakemake inspects a function's signature for every job.
    It fills wildcards into string params, so a '{' that could read as one (only inside a JSON
    string) is written as the JSON escape \\u007b.
    """
    text = json.dumps(config.get(section, {}), sort_keys=True)
    return re.sub(r"\{(?=\s*[.\w])", r"\\u007b", text)


def session_file(wc):
    return str(SESSIONS[wc.speaker][0])


def raw_inputs(wc):
    """The sweep's raw files that exist (missing ones are the reader's to report) + session."""
    path, sess, _ = SESSIONS[wc.speaker]
    entry = sess.sweep_entry(wc.sweep)
    files = [str(path)] + [str(p) for p in sweep_inputs(sess, entry, existing_only=True)]
    row = ROWS[(wc.speaker, wc.sweep)]
    return files


def labels_input(wc):
    p = ROWS[(wc.speaker, wc.sweep)]["labels"]
    return [p] if p and Path(p).exists() else []


def video_input(wc):
    p = ROWS[(wc.speaker, wc.sweep)]["video"]
    return [p] if p and Path(p).exists() else []


def per_sweep(template, speaker, kinds=None):
    rows = SESSIONS[speaker][2]
    return [template.format(speaker=speaker, sweep=r["sweep"]) for r in rows
            if kinds is None or r["kind"] in kinds]


def patterns_of(speaker):
    """Pattern ids recorded for a speaker (those with at least one pattern sweep)."""
    return sorted({r["pattern"] for r in SESSIONS[speaker][2]
                   if r["kind"] == "pattern" and r["pattern"] in PATTERN_IDS})


def sweeps_of_pattern(speaker, pattern):
    return [r["sweep"] for r in SESSIONS[speaker][2]
            if r["kind"] == "pattern" and r["pattern"] == pattern]


def final_outputs():
    out = []
    for spk in SPEAKERS:
        out += [
            f"{DERIVED}/{spk}/pattern_db.h5",
            f"{DERIVED}/{spk}/pattern_db.csv",
            f"{DERIVED}/{spk}/models/dominance.h5",
            f"{DERIVED}/{spk}/models/dominance.json",
            f"{DERIVED}/{spk}/models/dominance_seed.h5",
            f"{DERIVED}/{spk}/evaluation.csv",
        ]
    out.append(f"{REPORTS}/index.html")  # its inputs bring every QA plot
    return out


# input functions of the stage rules (kept here: .smk files of rules hold only rules)


def reference_inputs(wc):
    """The ingested sweeps that set the session's reference angle (bite plate or rest trials)."""
    path, sess, rows = SESSIONS[wc.speaker]
    bite = sess.doc.get("reference", {}).get("bite_plate")
    kinds = ["bite_plate"] if config["headmotion"]["reference_angle"] == "bite_plate" else ["rest", "bite_plate"]
    chosen = [r["sweep"] for r in rows if r["kind"] in kinds]
    if bite:
        from pipeline.session import safe_sweep_id

        chosen = [safe_sweep_id(bite)]
    return [f"{DERIVED}/{wc.speaker}/ingest/{s}.h5" for s in chosen]


def qa_inputs(wc):
    sweeps = sweeps_of_pattern(wc.speaker, wc.pattern)
    d = f"{DERIVED}/{wc.speaker}"
    return {
        "headcorrect": [f"{d}/headcorrect/{s}.h5" for s in sweeps],
        "parameters": [f"{d}/parameters/{s}.h5" for s in sweeps],
        "segments": [f"{d}/segments/{s}.h5" for s in sweeps],
        "targets": [f"{d}/targets/{s}.h5" for s in sweeps],
        "lipwidth": [f"{d}/lipwidth/{s}.h5" for s in sweeps],
        # ancient: a plot is redrawn when its own sweep changes, not every time another sweep
        # moves the corpus normalisation (docs/WORKFLOW.md; --forcerun qa_pattern redraws all)
        "normalisation": ancient(f"{d}/normalisation.json"),
    }


def report_inputs(wildcards):
    d = DERIVED
    inp = {
        "qa": [f"{REPORTS}/qa/{s}/{p}.png" for s in SPEAKERS for p in patterns_of(s)],
        "qa_thumbnails": [f"{REPORTS}/qa/{s}/{p}.thumb.jpg" for s in SPEAKERS
                          for p in patterns_of(s)],
        "lipwidth_qa": [f"{REPORTS}/qa/{s}/lipwidth/{w}.png" for s in SPEAKERS for w in SWEEPS[s]],
        "db": [f"{d}/{s}/pattern_db.h5" for s in SPEAKERS],
        "normalisation": [f"{d}/{s}/normalisation.json" for s in SPEAKERS],
        "model": [f"{d}/{s}/models/dominance.h5" for s in SPEAKERS],
        "seed_model": [f"{d}/{s}/models/dominance_seed.h5" for s in SPEAKERS],
        "evaluation": [f"{d}/{s}/evaluation.json" for s in SPEAKERS],
        # a sweep's last stage: every earlier stage's file is upstream of it, and the report
        # reads them all by their layout (one input per sweep instead of six: a cheaper DAG)
        "stages": [f"{d}/{s}/targets/{w}.h5" for s in SPEAKERS for w in SWEEPS[s]],
    }
    if DEMO_MODE:
        inp["demo_check"] = [f"{d}/{s}/demo_check.json" for s in SPEAKERS]
    return inp
