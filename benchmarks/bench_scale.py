"""Scale: N speakers x M read sentences of the virtual speaker (default 10 x 500 = 5000 sweeps).

    python benchmarks/bench_scale.py [--speakers 10] [--utterances 500] [--small 100]
                                     [--keep DIR [--reuse]] [--batch 10,50] [--no-rerun]
                                     [--run-jobs]

Copies the tracked project into a folder per corpus size (``--speakers`` x ``--small`` and
``--speakers`` x ``--utterances`` read sentences, each speaker with its two rest trials; by
default 1 020 and 5 020 sweeps) and for each size measures:

1. generating the raw corpus (``snakemake --until simulate_demo``: AG100 files, TextGrids,
   session.yaml, ground_truth.h5; not part of any goal, printed per sweep). With ``--keep DIR
   --reuse`` a corpus that an earlier run wrote into DIR for the same configuration is used
   as it is (the slow part on a shared machine: 28 min for 5 020 sweeps under load);
2. the DAG build of the whole workflow with the raw files present (``snakemake --rulegraph``,
   which builds every job), wall and CPU, with one job per sweep and with each of the
   ``--batch`` sizes of sweeps per job (config ``sweeps_per_job``, rules/batches.smk), and
   their ratio; start-up and parse alone (``--list-rules``); a dry run. Snakemake's own floor
   in the same run, for each: a trivial workflow of the same job count (one one-file job per
   sweep or per batch, one aggregate per speaker), and a stand-in of the same jobs and files
   (``standin_snakefile``). Goal: <= 15 s at 5000 sweeps;
3. at the small size (unless ``--no-rerun``), what one changed file of one sweep re-runs,
   with one job per sweep and in batches of each size (``incremental``): the jobs of
   ``snakemake -n`` per rule, the sweep chains among them, and the CPU of the sweep's own job
   and of its batches' jobs, run for real with the fork server (and the sweep's job and the
   smallest batch without it);
4. the EMA stages, ingest (session reader: AG100 decode, SHA-256, protocol) and head
   correction, in this process on every sweep of the corpus: CPU seconds against seconds of
   recording, the multiple of real time per core (goal >= 1000x); and with each step's HDF5
   output written for one speaker's sweeps into one folder (as the workflow does);
5. with ``--run-jobs``: Snakemake's execution cost per job, on the stand-in workflow, run for
   real with ``--cores 2`` at both sizes, with one job per sweep and with each batch size.
   Slow on a shared machine (about 60 ms of CPU per job): off by default.

Then per step the cost per sweep at both sizes and their ratio (1.0 = linear; a step that
grows faster than linearly shows a ratio well above 1). The machine is a shared VM whose pace
drifts: the speed loop (``bench_workflow.machine_speed_s``, 1.2 s at the usual pace) is run
before each size's DAG figures and EMA figures and printed beside them, with the load; the
goals are judged on the figures as measured, and the ratios to Snakemake's floor measured in
the same minutes are the robust ones.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from bench_workflow import (  # noqa: E402
    baseline_snakefile, copy_project, machine_speed_s, sh)


def speed() -> tuple[float, float]:
    """The speed loop's wall and CPU seconds, one run."""
    c = time.process_time()
    w = machine_speed_s()
    return w, time.process_time() - c


def children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def scale_config(work: Path, speakers: int, utterances: int) -> str:
    name = f"scale_{speakers}x{utterances}.yaml"
    # without the fork server every job is a child of Snakemake: its CPU time is counted
    (work / name).write_text(
        "fork_server: false\n"
        "demo:\n"
        f"  speakers: {speakers}\n"
        "  corpus: sentences\n"
        f"  utterances: {utterances}\n"
        "  video: false\n")
    return f"--configfile config/config.yaml {name}"


USUAL_PACE_S = 1.2  # the speed loop on the quiet machine


def at_usual_pace(seconds: float, speed_s: float) -> float:
    """A time measured while the speed loop took ``speed_s``, scaled to the usual pace."""
    return seconds * USUAL_PACE_S / speed_s


def corpus_key(work: Path, cfg: str) -> str:
    """What the raw corpus depends on: the demo's config and the simulator's code."""
    h = hashlib.sha256()
    for f in [work / f for f in cfg.split() if f.endswith(".yaml")] + sorted(
            (work / "pipeline" / "demo").glob("*.py")):
        h.update(f.read_bytes())
    return h.hexdigest()


def generate(work: Path, cfg: str) -> tuple[float, float]:
    """Wall and CPU seconds of writing the raw corpus through the workflow's own rule."""
    shutil.rmtree(work / "raw", ignore_errors=True)
    shutil.rmtree(work / ".snakemake", ignore_errors=True)
    c0 = children_cpu_s()
    dt, _ = sh(f"{sys.executable} -m snakemake --cores 2 --quiet rules {cfg} "
               "--until simulate_demo", work)
    return dt, children_cpu_s() - c0


def timed(cmd: str, cwd: Path) -> tuple[float, float, str]:
    """Wall and CPU seconds of a command (its children's CPU time) and its output."""
    c0 = children_cpu_s()
    dt, log = sh(cmd, cwd)
    return dt, children_cpu_s() - c0, log


def dag(work: Path, cfg: str, batches: list[int], dry: bool = True) -> dict:
    """The rule graph (every job built) with one job per sweep and with each of ``batches``
    sweeps per job (``sweeps_per_job``), wall and CPU; start-up and parse alone; a dry run."""
    out = {}
    for k in (1, *batches):
        out[f"rulegraph{k}"], out[f"rulegraph{k}_cpu"], _ = timed(
            f"{sys.executable} -m snakemake --rulegraph dot {cfg} "
            f"--config sweeps_per_job={k} -- all", work)
    out["rulegraph"] = out["rulegraph1"]
    out["parse"], out["parse_cpu"], _ = timed(f"{sys.executable} -m snakemake --list-rules {cfg}",
                                              work)
    if dry:
        out["dry"], out["dry_cpu"], _ = timed(
            f"{sys.executable} -m snakemake -n --cores 2 --quiet rules {cfg} -- all", work)
    return out


def floor_dag(text: str, raw: tuple[int, int] | None = None) -> tuple[float, float]:
    """Wall and CPU seconds of the rule graph of a workflow given as the Snakefile's text;
    ``raw``: (speakers, sweeps) of the stand-in's raw files to write first."""
    with tempfile.TemporaryDirectory(prefix="massy-floor-") as tmp:
        Path(tmp, "Snakefile").write_text(text)
        if raw:
            standin_raw(Path(tmp), *raw)
        dt, cpu, _ = timed(f"{sys.executable} -m snakemake --rulegraph dot --cores 1", Path(tmp))
    return dt, cpu


STAGES = ("ingest", "headcorrect", "lipwidth", "segments", "parameters", "targets", "qa")


def standin_snakefile(speakers: int, sweeps: int, batch: int = 1) -> str:
    """A workflow shaped like ours: per speaker a consistency-like job that reads every
    sweep's two raw files; with one job per sweep (``process_sweep``) a job of three raw
    inputs, the reference and the model, and seven outputs; in batches (rules/batches.smk) a
    job of its sweeps' labels files, the reference and the model, that declares a manifest
    and one QA plot a sweep; one aggregate per speaker over the sweeps' jobs."""
    text = (f"SPK = [f's{{k}}' for k in range({speakers})]\n"
            f"SW = [f'w{{k:05d}}' for k in range({sweeps})]\n"
            f"B = {batch}\n"
            f"STAGES = {list(STAGES)!r}\n"
            "BATCHES = [SW[i:i + B] for i in range(0, len(SW), B)]\n"
            "rule all:\n    input: expand('o/{spk}/report.txt', spk=SPK)\n"
            "rule ref:\n    input: expand('raw/{{spk}}/{w}.{e}', w=SW, e=('0', '1'))\n"
            "    output: 'o/{spk}/reference.json'\n    shell: 'touch {output}'\n"
            "rule model:\n    output: 'o/model'\n    shell: 'touch {output}'\n")
    if batch == 1:
        text += ("rule sweep:\n"
                 "    input: 'raw/{spk}/{w}.0', 'raw/{spk}/{w}.1', 'raw/{spk}/{w}.TextGrid',"
                 " ref='o/{spk}/reference.json', model='o/model'\n"
                 "    output: [f'o/{{spk}}/{s}/{{w}}.h5' for s in STAGES]\n"
                 "    log: 'logs/{spk}/{w}.log'\n"
                 "    threads: 1\n    resources: mem_mb=1000, runtime=10\n"
                 "    shell: 'touch {output} > {log}'\n"
                 "rule report:\n    input: expand('o/{{spk}}/targets/{w}.h5', w=SW)\n"
                 "    output: 'o/{spk}/report.txt'\n    shell: 'touch {output}'\n")
    else:
        text += ("for _spk in SPK:\n"
                 "  for _b, _ws in enumerate(BATCHES):\n"
                 "    rule:\n"
                 "        name: f'batch_{_spk}_{_b}'\n"
                 "        input: [f'raw/{_spk}/{w}.TextGrid' for w in _ws],"
                 " ref=f'o/{_spk}/reference.json', model='o/model'\n"
                 "        output: f'o/{_spk}/batches/{_b}.json',"
                 " [f'o/{_spk}/qa/{w}.png' for w in _ws]\n"
                 "        log: f'logs/{_spk}/batch{_b}.log'\n"
                 "        threads: 1\n        resources: mem_mb=1000, runtime=10\n"
                 "        shell: 'touch {output} > {log}'\n"
                 "rule report:\n"
                 "    input: expand('o/{{spk}}/batches/{b}.json', b=range(len(BATCHES)))\n"
                 "    output: 'o/{spk}/report.txt'\n    shell: 'touch {output}'\n")
    return text


def standin_raw(folder: Path, speakers: int, sweeps: int) -> None:
    """The stand-in workflow's raw files: three a sweep."""
    for s in range(speakers):
        d = folder / "raw" / f"s{s}"
        d.mkdir(parents=True)
        for k in range(sweeps):
            for e in (".0", ".1", ".TextGrid"):
                (d / f"w{k:05d}{e}").touch()


def run_standin(speakers: int, sweeps: int, batch: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="massy-standin-") as tmp:
        tmp = Path(tmp)
        (tmp / "Snakefile").write_text(standin_snakefile(speakers, sweeps, batch))
        standin_raw(tmp, speakers, sweeps)
        c0 = children_cpu_s()
        dt, _ = sh(f"{sys.executable} -m snakemake --cores 2 --quiet rules", tmp)
        cpu = children_cpu_s() - c0
        n_out = sum(1 for p in (tmp / "o").rglob("*") if p.is_file())
        # an incremental rerun: one sweep's labels file changes; the sweeps' files that a
        # job declares, one a sweep (the targets, or in batches the QA plots)
        outs = sorted((tmp / "o" / "s0" / ("targets" if batch == 1 else "qa")).iterdir())
        before = [p.stat().st_mtime_ns for p in outs]
        time.sleep(1.0)
        (tmp / "raw" / "s0" / "w00000.TextGrid").write_text("x")
        c1 = children_cpu_s()
        dt1, _ = sh(f"{sys.executable} -m snakemake --cores 2 --quiet rules", tmp)
        cpu1 = children_cpu_s() - c1
        reran = sum(p.stat().st_mtime_ns != t for p, t in zip(outs, before))
    return {"wall_s": dt, "cpu_s": cpu, "outputs": n_out, "rerun_wall_s": dt1,
            "rerun_cpu_s": cpu1, "rerun_sweeps": reran}


def dry_jobs(log: str) -> list[dict]:
    """The jobs of a dry run's output: rule, inputs, outputs, log and (with ``-p``) command."""
    jobs = []
    # a job's block starts with its time stamp, "[Thu Dec 17 20:58:00 2026]"
    for block in re.split(r"\n\s*\n|\n(?=\[\w{3} \w{3} [ \d]\d [\d:]{8} \d{4}\]\n)", log):
        m = re.search(r"^(?:local)?rule (\w+):\n", block, flags=re.M)
        if not m:
            continue
        body, job = block[m.end():], {"rule": m.group(1)}
        for key in ("input", "output", "log"):
            f = re.search(rf"^    {key}: (.*)$", body, flags=re.M)
            job[key] = f.group(1).split(", ") if f else []
        c = body.find("Shell command: ")
        job["shell"] = body[c + len("Shell command: "):].strip() if c >= 0 else ""
        jobs.append(job)
    return jobs


def per_rule(jobs: list[dict]) -> dict:
    """Jobs per rule, the batch rules (``process_sweeps_<n>``) counted together."""
    out = {}
    for j in jobs:
        name = "process_sweeps_*" if j["rule"].startswith("process_sweeps_") else j["rule"]
        out[name] = out.get(name, 0) + 1
    return out


def batch_sweeps(job: dict) -> list[str]:
    """The sweeps of a per-sweep job (its lip-width QA plot) or of a batch (its manifest
    step's ``--sweeps``, in the command that ``-p`` prints)."""
    if job["rule"] == "process_sweep":
        return [m.group(1) for o in job["output"]
                if (m := re.search(r"/lipwidth/([^/]+)\.png$", o))]
    m = re.search(r"batch-manifest .*?--sweeps (.+?) --layout", job["shell"])
    return m.group(1).split() if m else []


def chains(jobs: list[dict], batch_of: dict) -> int:
    """Sweeps whose per-sweep chain these jobs run (``batch_of``: batch rule -> its sweeps)."""
    return sum(len(batch_of[j["rule"]]) if j["rule"] in batch_of else len(batch_sweeps(j))
               for j in jobs if j["rule"].startswith("process_sweep"))


def served_cpu(cmds: list[str], work: Path, sessions: list[str]) -> list[float]:
    """CPU seconds of each command run with the fork server, as the workflow runs its jobs by
    default (pipeline/jobserver/: the imports paid once per run): the forked steps' own CPU
    (``$MASSY_JOB_TIMES``) plus the command's (bash, the thin client)."""
    from pipeline.jobserver.app import TIMES_ENV
    from pipeline.jobserver.server import start, stop

    times = work / "job_times.jsonl"
    os.environ[TIMES_ENV] = str(times)
    here = os.getcwd()
    os.chdir(work)  # the server runs `python -m pipeline`: the scratch copy's package
    try:
        proc, path = start(sessions=sessions)
    finally:
        os.chdir(here)
    t_end = time.monotonic() + 300  # its imports take a while on a loaded machine
    while not os.path.exists(path) and proc.poll() is None and time.monotonic() < t_end:
        time.sleep(0.1)
    if not os.path.exists(path):
        stop(proc, path)
        raise SystemExit("the fork server did not start")
    out = []
    try:
        for cmd in cmds:
            n0 = len(times.read_text().splitlines()) if times.exists() else 0
            _, cpu, _ = timed(cmd, work)
            steps = [json.loads(t) for t in times.read_text().splitlines()[n0:]]
            out.append(cpu + sum(r["cpu_s"] for r in steps))
    finally:
        stop(proc, path)
        os.environ.pop(TIMES_ENV, None)
    return out


def incremental(src: Path, cfg: str, batches: list[int]) -> dict:
    """What one changed file of one sweep re-runs, with one job per sweep and with each of
    ``batches`` sweeps a job. In a scratch copy of the project whose raw folder links to
    ``src``'s corpus (which is left as it is; the first speaker's folder is a copy, so that
    one of its files can change): every job's outputs present, as empty files, except the
    first speaker's consistency verdicts, reference and calibration and the chosen sweep's
    chain and its batches, computed for real by the jobs' own commands (their CPU is the work
    a re-run repeats): the sweep's job and the smallest batch alone and with the fork server,
    the larger batches with the fork server only (as the workflow runs them by default). Then
    the sweep's raw AG100 file, and separately its labels file, gets new content: the jobs of
    ``snakemake -n`` per rule (rerun trigger: modification times)."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="massy-rerun-") as tmp:
        work = Path(tmp)
        copy_project(work)
        for f in cfg.split():
            if f.endswith(".yaml") and not (work / f).exists():
                shutil.copy2(src / f, work / f)
        raw = work / "raw" / "demo"
        raw.mkdir(parents=True)
        speakers = sorted(d.name for d in (src / "raw" / "demo").iterdir() if d.is_dir())
        spk = speakers[0]
        for d in (src / "raw" / "demo").iterdir():
            if d.name != spk:
                (raw / d.name).symlink_to(d.resolve())
        # copied with their times (a session's files must resolve inside its folder)
        shutil.copytree((src / "raw" / "demo" / spk).resolve(), raw / spk)
        base = f"{sys.executable} -m snakemake {cfg} --rerun-triggers mtime --config"
        modes = (1, *batches)
        jobs = {k: dry_jobs(sh(f"{base} sweeps_per_job={k} -n -p -- all", work)[1])
                for k in modes}
        # the changed sweep: in the middle of the first speaker's second batch of the first
        # size (the larger batches hold it too, wherever it falls in them)
        def speaker_batches(k):
            return sorted((j for j in jobs[k] if j["rule"].startswith("process_sweeps_")
                           and f"/{spk}/" in j["output"][0]),
                          key=lambda j: int(j["rule"].rsplit("_", 1)[1]))

        first = speaker_batches(batches[0])
        ids = batch_sweeps(first[min(1, len(first) - 1)])
        sweep = ids[len(ids) // 2]
        job_1 = next(j for j in jobs[1] if j["rule"] == "process_sweep"
                     and f"/{spk}/" in j["output"][0] and batch_sweeps(j) == [sweep])
        job_k = {k: next(j for j in speaker_batches(k) if sweep in batch_sweeps(j))
                 for k in batches}
        raw_in = [f for f in job_1["input"] if f.startswith(f"raw/demo/{spk}/")]
        changed = {"raw AG100 file": next(f for f in raw_in if not f.endswith(
                       (".TextGrid", ".yaml"))),
                   "labels file": next(f for f in raw_in if f.endswith(".TextGrid"))}
        batch_of = {k: {j["rule"]: batch_sweeps(j) for j in jobs[k]
                        if j["rule"].startswith("process_sweeps_")} for k in batches}
        for k in modes:
            for j in jobs[k]:
                for f in j["output"] + j["log"]:
                    (work / f).parent.mkdir(parents=True, exist_ok=True)
        upstream = {r: next(j for j in jobs[1] if j["rule"] == r
                            and f"/{spk}/" in j["output"][0])
                    for r in ("consistency", "reference_frame", "calibrate")}
        c0 = children_cpu_s()
        for j in upstream.values():
            sh(j["shell"], work)
        out["upstream_cpu_s"] = children_cpu_s() - c0
        out["sweep"], out["speaker"] = sweep, spk
        out["batch_sweeps"] = {k: len(batch_sweeps(job_k[k])) for k in batches}
        _, out["chain_cpu_s"], _ = timed(job_1["shell"], work)
        _, out["batch_cpu_s"], _ = timed(job_k[batches[0]]["shell"], work)
        served = served_cpu([job_1["shell"]] + [job_k[k]["shell"] for k in batches], work,
                            [str(raw / spk / "session.yaml")])
        out["served_chain_cpu_s"] = served[0]
        out["served_batch_cpu_s"] = dict(zip(batches, served[1:]))
        t0 = time.time()
        for k in modes:
            for j in jobs[k]:
                for f in j["output"]:
                    p = work / f
                    if p.is_relative_to(raw):
                        continue  # the corpus's own files: never touched
                    if j["rule"].startswith("process_sweeps_") and f != j["output"][0]:
                        p.mkdir(parents=True, exist_ok=True)  # a batch's plots' folder
                    else:
                        p.touch()
                    os.utime(p, (t0, t0), follow_symlinks=False)
        out["cases"] = {}
        for what, f in {"nothing": None, **changed}.items():
            path = work / f if f else None
            if path:
                keep = path.read_bytes(), path.stat().st_mtime
                path.write_bytes(keep[0] + b"\n")  # new content
                os.utime(path, (t0 + 10, t0 + 10))
            case = out["cases"][what] = {}
            for k in modes:
                dt, cpu, log = timed(f"{base} sweeps_per_job={k} -n -- all", work)
                rerun = dry_jobs(log)
                case[k] = {"wall_s": dt, "cpu_s": cpu, "jobs": len(rerun),
                           "per_rule": per_rule(rerun),
                           "chains": chains(rerun, batch_of.get(k, {}))}
            if path:
                path.write_bytes(keep[0])
                os.utime(path, (keep[1], keep[1]))
    return out


def ema_stages(work: Path, speakers: int) -> dict:
    """Ingest + head correction of every sweep in this process (CPU s, recording s), and the
    same with both steps' HDF5 files written for the first speaker's sweeps."""
    from pipeline import headmotion as H
    from pipeline.io import read_session_sweep
    from pipeline.session import load_session
    from pipeline.sweep import write_sweep

    out = {"cpu_s": 0.0, "rec_s": 0.0, "n": 0, "io_cpu_s": 0.0, "io_rec_s": 0.0, "io_n": 0}
    folders = sorted((work / "raw" / "demo").glob("*/session.yaml"))[:speakers]
    for i, path in enumerate(folders):
        session = load_session(path)
        entries = session.doc["sweeps"]
        rest = [read_session_sweep(session, e) for e in entries if e["kind"] == "rest"]
        ref = H.reference_from_sweeps(rest)
        H.correct_sweep(read_session_sweep(session, entries[-1]), ref)  # warm-up: imports
        t = time.process_time()
        for e in entries:
            s = read_session_sweep(session, e)
            H.correct_sweep(s, ref)
            out["rec_s"] += s.duration_s
        out["cpu_s"] += time.process_time() - t
        out["n"] += len(entries)
        if i == 0:
            with tempfile.TemporaryDirectory(prefix="massy-ema-") as tmp:
                t = time.process_time()
                for e in entries:
                    s = read_session_sweep(session, e)
                    write_sweep(Path(tmp) / "ingest" / f"{e['id']}.h5", s, "ingest")
                    c, qc = H.correct_sweep(s, ref)
                    write_sweep(Path(tmp) / "headcorrect" / f"{e['id']}.h5", c, "headcorrect",
                                qc=qc)
                    out["io_rec_s"] += s.duration_s
                out["io_cpu_s"] = time.process_time() - t
                out["io_n"] = len(entries)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--speakers", type=int, default=10)
    ap.add_argument("--utterances", type=int, default=500)
    ap.add_argument("--small", type=int, default=100, help="utterances a speaker, small size")
    ap.add_argument("--keep", type=Path, help="work in this folder and keep it")
    ap.add_argument("--reuse", action="store_true",
                    help="with --keep: use a raw corpus written there by an earlier run")
    ap.add_argument("--run-jobs", action="store_true",
                    help="also run the stand-in workflow for Snakemake's cost per job")
    ap.add_argument("--batch", default="10,50",
                    help="sweeps per job of the batched DAGs, comma-separated (config "
                         "sweeps_per_job)")
    ap.add_argument("--no-rerun", action="store_true",
                    help="skip the incremental-rerun measurement (small size)")
    args = ap.parse_args()
    if args.reuse and not args.keep:
        ap.error("--reuse needs --keep DIR")
    batches = sorted({int(b) for b in args.batch.split(",")} - {1})
    if not batches:
        ap.error("--batch needs a size > 1")
    top = args.keep or Path(tempfile.mkdtemp(prefix="massy-scale-"))
    speed0 = machine_speed_s()
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; speed loop "
          f"{speed0:.2f} s ({USUAL_PACE_S} s at its usual pace); work folder {top}", flush=True)

    res = {}
    for m in (args.small, args.utterances):
        n = args.speakers * (m + 2)
        work = top / f"{args.speakers}x{m}"
        work.mkdir(parents=True, exist_ok=True)
        copy_project(work)
        cfg = scale_config(work, args.speakers, m)
        r = res[m] = {"sweeps": n}
        stamp = work / "corpus.sha256"  # the corpus's key, written once it is complete
        if args.reuse and stamp.is_file() and stamp.read_text() == corpus_key(work, cfg):
            r["gen_wall"] = r["gen_cpu"] = None
            print(f"[{n} sweeps] raw corpus reused from {work / 'raw'}", flush=True)
        else:
            stamp.unlink(missing_ok=True)
            r["gen_wall"], r["gen_cpu"] = generate(work, cfg)
            stamp.write_text(corpus_key(work, cfg))
            print(f"[{n} sweeps] raw corpus written: {r['gen_wall']:.1f} s wall, "
                  f"{r['gen_cpu']:.1f} s CPU", flush=True)
        r["load_dag"] = os.getloadavg()[0]
        r["speed_dag"], r["speed_dag_cpu"] = sp, spc = speed()
        r.update(dag(work, cfg, batches))
        r["load_dag_end"] = os.getloadavg()[0]
        jobs_of = {1: m + 2, **{k: -(-(m + 2) // k) for k in batches}}  # jobs a speaker
        for k in (1, *batches):
            r[f"floor{k}"], r[f"floor{k}_cpu"] = floor_dag(
                baseline_snakefile(args.speakers, jobs_of[k], 1))
            r[f"shape{k}"], r[f"shape{k}_cpu"] = floor_dag(
                standin_snakefile(args.speakers, m + 2, k), raw=(args.speakers, m + 2))
        r["floor"], r["floor_cpu"] = r["floor1"], r["floor1_cpu"]
        print(f"[{n} sweeps] load {r['load_dag']:.1f} (after the DAGs {r['load_dag_end']:.1f})"
              f"; speed loop {sp:.2f} s wall, {spc:.2f} s CPU; parse "
              f"{r['parse']:.1f} s wall, {r['parse_cpu']:.1f} s CPU; dry run {r['dry']:.1f} s "
              f"wall, {r['dry_cpu']:.1f} s CPU", flush=True)
        for k in (1, *batches):
            w, c, fl = r[f"rulegraph{k}"], r[f"rulegraph{k}_cpu"], f"floor{k}"
            jobs = args.speakers * jobs_of[k]
            print(f"[{n} sweeps]   {k:>3} sweep(s) a job: DAG (--rulegraph) {w:.1f} s wall "
                  f"({at_usual_pace(w, sp):.1f} s at the usual pace), {c:.1f} s CPU "
                  f"({at_usual_pace(c, spc):.1f} s); trivial workflow of the same job count "
                  f"({jobs} + {args.speakers}) {r[fl]:.1f} s wall, {r[fl + '_cpu']:.1f} s CPU: "
                  f"ours/floor {w / r[fl]:.2f} wall, {c / r[fl + '_cpu']:.2f} CPU; stand-in of "
                  f"the same jobs and files {r[f'shape{k}']:.1f} s wall, "
                  f"{r[f'shape{k}_cpu']:.1f} s CPU: ratio {w / r[f'shape{k}']:.2f} wall, "
                  f"{c / r[f'shape{k}_cpu']:.2f} CPU", flush=True)
        for k in batches:
            print(f"[{n} sweeps]   batches of {k} / one job per sweep: DAG "
                  f"{r[f'rulegraph{k}'] / r['rulegraph1']:.2f} wall, "
                  f"{r[f'rulegraph{k}_cpu'] / r['rulegraph1_cpu']:.2f} CPU", flush=True)
        if m == args.small and not args.no_rerun:
            r["rerun"] = inc = incremental(work, cfg, batches)
            k0 = batches[0]
            print(f"[{n} sweeps] incremental rerun (speaker {inc['speaker']}, sweep "
                  f"{inc['sweep']}): the sweep's chain {inc['chain_cpu_s']:.2f} s CPU, its "
                  f"batch of {k0} {inc['batch_cpu_s']:.2f} s CPU "
                  f"({inc['batch_cpu_s'] / inc['batch_sweeps'][k0]:.2f} s a sweep); with the "
                  f"fork server (the default) the chain {inc['served_chain_cpu_s']:.2f} s, "
                  + ", ".join(f"its batch of {k} ({inc['batch_sweeps'][k]} sweeps) "
                              f"{inc['served_batch_cpu_s'][k]:.2f} s (the {k - 1} other "
                              f"chains {inc['served_batch_cpu_s'][k] - inc['served_chain_cpu_s']:.2f}"
                              f" s more)" for k in batches)
                  + f"; the speaker's consistency + reference + calibration "
                  f"{inc['upstream_cpu_s']:.1f} s CPU", flush=True)
            for what, case in inc["cases"].items():
                for kk, c in case.items():
                    rules = ", ".join(f"{r_} {c_}" for r_, c_ in sorted(c["per_rule"].items()))
                    print(f"[{n} sweeps]   {what} changed, {kk:>3} sweep(s) a job: "
                          f"{c['jobs']} jobs, {c['chains']} sweep chains ({rules}); the dry "
                          f"run {c['wall_s']:.1f} s wall, {c['cpu_s']:.1f} s CPU", flush=True)
        r["speed_ema"] = sp = machine_speed_s(time.process_time)
        r["ema"] = ema_stages(work, args.speakers)
        e = r["ema"]
        xrt = e["rec_s"] / e["cpu_s"]
        print(f"[{n} sweeps] speed loop {sp:.2f} s CPU; ingest + head correction: "
              f"{e['cpu_s']:.1f} s CPU for {e['rec_s']:.0f} s of recording: {xrt:.0f}x real "
              f"time per core ({xrt / at_usual_pace(1.0, sp):.0f}x at the usual pace); with "
              f"the HDF5 files ({e['io_n']} sweeps of one speaker) "
              f"{e['io_rec_s'] / e['io_cpu_s']:.0f}x", flush=True)
        if args.run_jobs:
            for b in (1, *batches):
                r[f"jobs{b}"] = run_standin(args.speakers, m + 2, b)
                j = r[f"jobs{b}"]
                print(f"[{n} sweeps] stand-in run, {b} sweep(s) per job: {j['wall_s']:.1f} s "
                      f"wall, {j['cpu_s']:.1f} s CPU ({j['outputs']} outputs); one labels file "
                      f"changed: {j['rerun_wall_s']:.1f} s wall, {j['rerun_cpu_s']:.1f} s CPU, "
                      f"{j['rerun_sweeps']} sweep(s) re-run", flush=True)

    a, b = res[args.small], res[args.utterances]
    na, nb = a["sweeps"], b["sweeps"]
    print(f"\nper sweep: {na} sweeps ({args.speakers} x {args.small}) and {nb} sweeps "
          f"({args.speakers} x {args.utterances}); ratio 1.00 = linear; speed loop before "
          f"the DAG {a['speed_dag']:.2f} s / {b['speed_dag']:.2f} s, before the EMA stages "
          f"{a['speed_ema']:.2f} s / {b['speed_ema']:.2f} s of CPU; load {a['load_dag']:.1f} / "
          f"{b['load_dag']:.1f}")
    rows = [("raw corpus (CPU)", a["gen_cpu"], b["gen_cpu"]),
            ("parse (wall)", a["parse"], b["parse"]),
            ("parse (CPU)", a["parse_cpu"], b["parse_cpu"]),
            ("DAG, --rulegraph (wall)", a["rulegraph"], b["rulegraph"]),
            ("DAG, --rulegraph (CPU)", a["rulegraph1_cpu"], b["rulegraph1_cpu"])]
    for k in batches:
        rows += [(f"DAG, batches of {k} (wall)", a[f"rulegraph{k}"], b[f"rulegraph{k}"]),
                 (f"DAG, batches of {k} (CPU)", a[f"rulegraph{k}_cpu"], b[f"rulegraph{k}_cpu"])]
    rows += [("DAG without parse (wall)", a["rulegraph"] - a["parse"],
              b["rulegraph"] - b["parse"]),
             ("dry run (wall)", a["dry"], b["dry"]),
             ("dry run (CPU)", a["dry_cpu"], b["dry_cpu"]),
             ("trivial workflow DAG (wall)", a["floor"], b["floor"])]
    for k in batches:
        rows.append((f"trivial, job count of {k}/job (wall)", a[f"floor{k}"], b[f"floor{k}"]))
    rows.append(("ingest + head correction (CPU)", a["ema"]["cpu_s"], b["ema"]["cpu_s"]))
    print(f"  {'step':<34}{'per sweep':>12}{'per sweep':>12}{'ratio':>8}")
    for name, x, y in rows:
        if x is None or y is None:
            print(f"  {name:<34}{'(reused)':>12}")
            continue
        print(f"  {name:<34}{1000 * x / na:>10.2f}ms{1000 * y / nb:>10.2f}ms"
              f"{(y / nb) / (x / na):>8.2f}")
    ia = a["ema"]["io_cpu_s"] / a["ema"]["io_n"]
    ib = b["ema"]["io_cpu_s"] / b["ema"]["io_n"]
    print(f"  {'+ HDF5 files, one speaker (CPU)':<34}{1000 * ia:>10.2f}ms{1000 * ib:>10.2f}ms"
          f"{ib / ia:>8.2f}")
    if args.run_jobs:
        for k in (1, *batches):
            ja, jb = a[f"jobs{k}"], b[f"jobs{k}"]
            print(f"  {f'stand-in run, {k}/job (CPU)':<34}{1000 * ja['cpu_s'] / na:>10.2f}ms"
                  f"{1000 * jb['cpu_s'] / nb:>10.2f}ms"
                  f"{(jb['cpu_s'] / nb) / (ja['cpu_s'] / na):>8.2f}")
    print("\ngoals (as measured; the usual pace for orientation):")
    for k in (1, *batches):
        w, c = b[f"rulegraph{k}"], b[f"rulegraph{k}_cpu"]
        what = "one job per sweep" if k == 1 else f"batches of {k}"
        print(f"  DAG built at {nb} sweeps, {what}: {w:.1f} s wall, {c:.1f} s CPU (goal 15 s: "
              f"{'met' if w <= 15 else 'NOT met'}, ratio {w / 15:.2f}); at {na} sweeps "
              f"{a[f'rulegraph{k}']:.1f} s wall, {a[f'rulegraph{k}_cpu']:.1f} s CPU; load "
              f"{b['load_dag']:.1f}, speed loop {b['speed_dag']:.2f} s wall "
              f"({at_usual_pace(w, b['speed_dag']):.1f} s at the usual pace); against "
              f"Snakemake's floor of the same job count ({b[f'floor{k}']:.1f} s) "
              f"{w / b[f'floor{k}']:.2f}x")
    if "rerun" in a:
        inc = a["rerun"]
        lab = inc["cases"]["labels file"]
        for k in batches:
            extra = inc["served_batch_cpu_s"][k] - inc["served_chain_cpu_s"]
            print(f"  an incremental rerun in batches of {k}: a changed labels file re-runs "
                  f"{lab[k]['chains']} sweep chains instead of {lab[1]['chains']} "
                  f"({extra:.1f} s of CPU more with the fork server); a changed raw AG100 "
                  f"file {inc['cases']['raw AG100 file'][k]['chains']} chains either way")
    xrt = b["ema"]["rec_s"] / b["ema"]["cpu_s"]
    xrt_usual = xrt / at_usual_pace(1.0, b["speed_ema"])
    print(f"  EMA stages at {nb} sweeps: {xrt:.0f}x real time per core with the speed loop at "
          f"{b['speed_ema']:.2f} s of CPU ({xrt_usual:.0f}x at the usual pace), goal 1000x: "
          f"{'met' if xrt >= 1000 else 'NOT met'}, ratio {xrt / 1000:.2f}")
    print(f"speed loop at the start / end: {speed0:.2f} s / {machine_speed_s():.2f} s; load "
          f"{os.getloadavg()[0]:.1f}")
    if not args.keep:
        shutil.rmtree(top, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
