"""Workflow speed on the 135-sweep demo corpus (docs/WORKFLOW.md).

    python benchmarks/bench_workflow.py [--keep DIR] [--speakers 10]

Copies the tracked project into a temporary folder, generates the demo corpus once, then times
(1) a full rebuild from empty derived/ and reports/, (2) a no-op rerun, (3) the rerun after one
raw sweep changes (and checks that only that sweep's jobs plus the aggregates ran), and (4) the
DAG build (`snakemake --rulegraph`, which builds every job of the DAG; also shown: start-up
and parse alone, and a dry run that lists every job) for 1 and N virtual speakers x 135
sweeps, to show that cost grows linearly.
Goals on 2 cores: <= 90 s, <= 3 s, <= 15 s, and <= 5 s for the 10-speaker DAG.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def sh(cmd, cwd, check=True, env=None):
    t = time.perf_counter()
    p = subprocess.run(cmd, cwd=cwd, shell=True, capture_output=True, text=True,
                       env={**os.environ, **(env or {})})
    dt = time.perf_counter() - t
    if check and p.returncode != 0:
        sys.stderr.write(p.stdout[-4000:] + p.stderr[-4000:])
        raise SystemExit(f"failed ({p.returncode}): {cmd}")
    return dt, p.stdout + p.stderr


def copy_project(dst: Path):
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    for f in files:
        src = ROOT / f
        if src.is_file():
            (dst / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / f)
    if (ROOT / "resources").is_dir():  # the face model, fetched once
        shutil.copytree(ROOT / "resources", dst / "resources", dirs_exist_ok=True)


def jobs_run(log: str) -> dict:
    counts = {}
    for m in re.finditer(r"^(?:local)?rule (\w+):", log, flags=re.M):
        counts[m.group(1)] = counts.get(m.group(1), 0) + 1
    return counts


PER_SWEEP_JOBS = 2  # process_sweep and (one sweep per pattern) qa_pattern


def baseline_snakefile(speakers: int, sweeps: int, chain: int = PER_SWEEP_JOBS) -> str:
    """A trivial workflow: per speaker and sweep a chain of `chain` one-input, one-output
    rules, and one aggregate per speaker."""
    names = [f"r{k}" for k in range(chain)]
    text = (f"SPK = [f's{{k}}' for k in range({speakers})]\n"
            f"SW = [f'w{{k}}' for k in range({sweeps})]\n"
            "rule all:\n    input: expand('o/{spk}/report.txt', spk=SPK)\n"
            f"rule {names[0]}:\n    output: 'o/{{spk}}/{names[0]}/{{w}}'\n"
            "    shell: 'touch {output}'\n")
    for prev, name in zip(names, names[1:]):
        text += (f"rule {name}:\n    input: 'o/{{spk}}/{prev}/{{w}}'\n"
                 f"    output: 'o/{{spk}}/{name}/{{w}}'\n    shell: 'touch {{output}}'\n")
    text += (f"rule report:\n    input: expand('o/{{{{spk}}}}/{names[-1]}/{{w}}', w=SW)\n"
             "    output: 'o/{spk}/report.txt'\n    shell: 'touch {output}'\n")
    return text


def baseline_dag_s(speakers: int, sweeps: int = 137, chain: int = PER_SWEEP_JOBS) -> float:
    """Snakemake's own floor: the rule graph of a trivial workflow with as many jobs per sweep
    as this one and one aggregate per speaker."""
    with tempfile.TemporaryDirectory() as tmp:
        Path(tmp, "Snakefile").write_text(baseline_snakefile(speakers, sweeps, chain))
        dt, _ = sh(f"{sys.executable} -m snakemake --rulegraph dot --cores 1", tmp)
    return dt


def machine_speed_s(clock=time.perf_counter) -> float:
    """Seconds for a fixed pure-Python loop: this machine is a shared VM whose speed drifts
    (the same loop took 1.2 s and 2.2 s an hour apart), so every run prints it beside its
    figures. Wall seconds by default; ``clock=time.process_time`` gives its CPU seconds, the
    reference for CPU figures (a loaded machine stretches wall time far more than CPU time)."""
    t = clock()
    s = 0
    for i in range(20_000_000):
        s += i * i
    return clock() - t


def print_job_times(path: Path) -> None:
    """Where the full rebuild's job time went, per step (recorded by the fork server)."""
    if not path.exists():
        print("  (no job times: the fork server was off)")
        return
    per = {}
    for line in path.read_text().splitlines():
        r = json.loads(line)
        n, w, c = per.get(r["step"], (0, 0.0, 0.0))
        per[r["step"]] = (n + 1, w + r["wall_s"], c + r["cpu_s"])
    print(f"  {'step':<40}{'jobs':>6}{'wall s':>9}{'CPU s':>9}{'CPU s/job':>11}")
    for step, (n, w, c) in sorted(per.items(), key=lambda kv: -kv[1][2]):
        print(f"  {step:<40}{n:>6}{w:>9.1f}{c:>9.1f}{c / n:>11.3f}")
    tot = [sum(v[i] for v in per.values()) for i in range(3)]
    print(f"  {'all steps':<40}{tot[0]:>6}{tot[1]:>9.1f}{tot[2]:>9.1f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--keep", type=Path, help="work in this folder and keep it")
    ap.add_argument("--speakers", type=int, default=10)
    args = ap.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="massy-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    copy_project(work)
    snake = f"{sys.executable} -m snakemake --cores {os.cpu_count() or 2} -p"
    cores = os.cpu_count()
    speed0 = machine_speed_s()
    print(f"machine: {cores} cores; work folder {work}; speed loop {speed0:.2f} s "
          f"(1.2 s when the machine runs at its usual pace)")

    # the corpus is raw input, not part of the rebuild
    dt_sim, _ = sh(f"{snake} --until simulate_demo fetch_face_model", work)
    print(f"demo corpus generation: {dt_sim:.1f} s (not counted)")

    for d in ("derived", "reports", "logs"):
        shutil.rmtree(work / d, ignore_errors=True)
    times = work / "job_times.jsonl"
    times.unlink(missing_ok=True)
    dt_full, log_full = sh(f"{snake} all", work, env={"MASSY_JOB_TIMES": str(times)})
    n_full = sum(jobs_run(log_full).values())
    print(f"full rebuild        : {dt_full:7.1f} s  ({n_full} jobs)", flush=True)
    print_job_times(times)
    dt_noop, log_noop = sh(f"{snake} all", work)
    print(f"no-op rerun         : {dt_noop:7.1f} s", flush=True)

    # change one raw sweep: rewrite one AG100 coordinate file with one sample altered
    raw = sorted((work / "raw" / "demo").rglob("*.0[0-9][0-9]"))
    target = raw[len(raw) // 2]
    data = bytearray(target.read_bytes())
    data[0] ^= 1
    target.write_bytes(bytes(data))
    dt_one, log_one = sh(f"{snake} all", work)
    ran = jobs_run(log_one)

    # DAG build: `--rulegraph` builds the whole job DAG (every job, its inputs and whether it
    # must run) and prints only the rule graph; `--list-rules` is the same start-up and
    # Snakefile parse without the DAG. A dry run also formats every job for printing.
    dag, parse, dry = {}, {}, {}
    for n in (1, args.speakers):
        (work / f"speakers_{n}.yaml").write_text(f"demo:\n  speakers: {n}\n")
        cfg = f"--configfile config/config.yaml speakers_{n}.yaml"
        dag[n], _ = sh(f"{sys.executable} -m snakemake --rulegraph dot {cfg} -- all", work)
        parse[n], _ = sh(f"{sys.executable} -m snakemake --list-rules {cfg}", work)
        dry[n], _ = sh(f"{snake} -n {cfg} --quiet rules -- all", work)
    floor = baseline_dag_s(args.speakers)

    goals = {"full": 90.0, "noop": 3.0, "one": 15.0, "dag": 5.0}
    print(f"full rebuild        : {dt_full:7.1f} s  ({n_full} jobs)   goal {goals['full']:.0f} s"
          f"  ratio {dt_full / goals['full']:.2f}")
    print(f"no-op rerun         : {dt_noop:7.1f} s                goal {goals['noop']:.0f} s"
          f"  ratio {dt_noop / goals['noop']:.2f}")
    print(f"one sweep changed   : {dt_one:7.1f} s  ({sum(ran.values())} jobs: {ran})"
          f"   goal {goals['one']:.0f} s  ratio {dt_one / goals['one']:.2f}")
    for n in (1, args.speakers):
        print(f"DAG, {n:>2} speaker(s) : {dag[n]:7.1f} s   (start-up and parse {parse[n]:.1f} s, "
              f"DAG {dag[n] - parse[n]:.1f} s; dry run with job listing {dry[n]:.1f} s)")
    n = args.speakers
    print(f"DAG, {n} speakers    : {dag[n]:7.1f} s   goal {goals['dag']:.0f} s  ratio "
          f"{dag[n] / goals['dag']:.2f}; DAG part per speaker {(dag[n] - parse[n]) / n:.2f} s "
          f"vs {dag[1] - parse[1]:.2f} s for one")
    print(f"  baseline: a trivial {args.speakers}-speaker workflow of the same job count "
          f"({PER_SWEEP_JOBS} jobs per sweep, no work): {floor:.1f} s; ratio {dag[n] / floor:.2f}")
    per_sweep_rules = {"process_sweep", "qa_pattern"}
    extra = {r: c for r, c in ran.items() if r in per_sweep_rules and c > 1}
    print("only the changed sweep's jobs re-ran:", "yes" if not extra else f"NO {extra}")
    print(f"speed loop at the start / end: {speed0:.2f} s / {machine_speed_s():.2f} s")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
