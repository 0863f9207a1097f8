"""Nothing lost, nothing half-written, untrusted input stays data (docs/HARDENING.md).

The workflow tests run Snakemake in a temporary copy of the project on a tiny lab-style raw
folder (two patterns from the virtual speaker, no video, a 1 s random search):
- raw/ read-only: chmod -R a-w, the run as the unprivileged user ``nobody`` when possible
  (root ignores permissions), an audit hook in every Python process of the run that refuses
  and records any write-open, rename or removal under raw/, and SHA-256 of every raw file;
- kill -9 of the whole run mid-job, ``--unlock``, ``snakemake`` again: same outputs as the
  uninterrupted run;
- sweep ids with spaces, quotes, ``$(...)`` and ``;``, and paths that leave the raw folder.
"""

import hashlib
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
NOBODY = 65534
PATTERNS = ["p-a", "t-i"]
UNSAFE_IDS = ["p-a take 2; $(touch INJECTED) 'q\"", "t-i;touch INJECTED2 `id` ../x"]

AUDIT_HOOK = r'''
import os, sys
_RAW = os.environ.get("MASSY_AUDIT_RAW")
_LOG = os.environ.get("MASSY_AUDIT_LOG")
if _RAW and _LOG:
    _RAW = os.path.realpath(_RAW)
    _W = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND

    def _under_raw(p):
        try:
            if isinstance(p, int):
                return False
            p = os.fsdecode(p)
            return os.path.realpath(p) == _RAW or os.path.realpath(p).startswith(_RAW + os.sep)
        except Exception:
            return False

    def _hook(event, args):
        bad = None
        if event == "open" and args and _under_raw(args[0]):
            mode, flags = (args[1] if len(args) > 1 else None), (args[2] if len(args) > 2 else 0)
            if (isinstance(mode, str) and any(c in mode for c in "wax+")) or (
                    isinstance(flags, int) and flags & _W):
                bad = (event, args[0], mode)
        elif event in ("os.rename", "os.replace", "os.link", "os.symlink") and any(
                _under_raw(a) for a in args[:2]):
            bad = (event, args[0], args[1])
        elif event in ("os.remove", "os.rmdir", "os.mkdir", "os.chmod", "os.truncate",
                       "shutil.rmtree", "os.utime") and args and _under_raw(args[0]):
            bad = (event, args[0])
        if bad is not None:
            with open(_LOG, "a") as fh:
                fh.write(repr((os.getpid(), sys.argv[:3]) + bad) + "\n")
            raise PermissionError(f"audit: {bad!r} under the raw folder")

    sys.addaudithook(_hook)
'''


# ---------------------------------------------------------------------------------------------
# helpers


def copy_project(dst: Path) -> Path:
    """The tracked (and untracked, not ignored) files of the project, plus the face model."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.splitlines()
    for f in files:
        src = ROOT / f
        if src.is_file():
            (dst / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / f)
    if (ROOT / "resources").is_dir():
        shutil.copytree(ROOT / "resources", dst / "resources", dirs_exist_ok=True)
    return dst


def make_raw(folder: Path, patterns=PATTERNS, ids=None) -> Path:
    """A lab-style raw folder from the virtual speaker (AG100 + TextGrids, no video); ``ids``
    renames the pattern sweeps in session.yaml (the files stay)."""
    from pipeline.demo.simulate import simulate_speaker

    cfg = {"enabled": True, "speaker": "lab", "seed": 5, "noise_mm": 0.08,
           "quantisation_mm": 0.25, "head_motion": True, "dropouts": True, "video": False,
           "faults": False, "patterns": list(patterns)}
    simulate_speaker(folder, "lab", cfg)
    (folder / "ground_truth.h5").unlink()  # a lab has no truth
    if ids:
        doc = yaml.safe_load((folder / "session.yaml").read_text())
        k = 0
        for e in doc["sweeps"]:
            if e["kind"] == "pattern" and k < len(ids):
                e["id"] = ids[k]
                k += 1
        (folder / "session.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return folder


def config_file(proj: Path, raw: str, name="tiny.yaml") -> Path:
    p = proj / name
    p.write_text(yaml.safe_dump({
        "raw": raw, "demo": {"enabled": False},
        "fit": {"random_search_seconds": 1, "starts": 2},
    }))
    return p


def snakemake(proj: Path, *args, user=None, env=None, timeout=600, check=True, popen=False):
    cmd = [str(Path(sys.executable).with_name("snakemake")), "--cores", "2", *args]
    if user is not None:
        cmd = ["setpriv", f"--reuid={user}", f"--regid={user}", "--clear-groups", *cmd]
    e = {**os.environ, "HOME": str(proj), **(env or {})}
    e.pop("MASSY_PIPELINE_SERVER", None)
    if popen:
        return subprocess.Popen(cmd, cwd=proj, env=e, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, start_new_session=True)
    p = subprocess.run(cmd, cwd=proj, env=e, capture_output=True, text=True, timeout=timeout)
    if check and p.returncode != 0:
        raise AssertionError(f"snakemake {' '.join(args)} failed ({p.returncode}):\n"
                             f"{p.stdout[-3000:]}\n{p.stderr[-6000:]}")
    return p


def tree_hashes(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def h5_content(path: Path) -> dict:
    """Datasets and attributes of an HDF5 output, without provenance that names paths or
    times (``info_json``)."""
    import h5py

    out = {}

    def visit(name, obj):
        attrs = {k: (v if k != "info_json" else None) for k, v in obj.attrs.items()}
        out[name + "/@"] = repr(sorted(attrs.items()))
        if isinstance(obj, h5py.Dataset):
            v = obj[()]
            if isinstance(v, np.ndarray):
                out[name] = repr(v.tolist()) if v.dtype.kind == "O" else v.tobytes()
            else:
                out[name] = repr(v)

    with h5py.File(path, "r") as f:
        visit("", f)
        f.visititems(visit)
    return out


def outputs(proj: Path, patterns=("ingest", "headcorrect", "segments", "parameters",
                                  "targets")) -> dict:
    d = proj / "derived"
    files = {}
    for stage in patterns:
        for p in sorted(d.glob(f"*/{stage}/*.h5")):
            files[str(p.relative_to(d))] = h5_content(p)
    for p in sorted(d.glob("*/pattern_db.h5")):
        files[str(p.relative_to(d))] = h5_content(p)
    for p in sorted(d.glob("*/pattern_db.csv")) + sorted(d.glob("*/normalisation.json")):
        files[str(p.relative_to(d))] = p.read_bytes()
    return files


def _can_run_as_nobody() -> bool:
    if os.geteuid() != 0 or shutil.which("setpriv") is None:
        return False
    p = subprocess.run(["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups",
                        sys.executable, "-c", "import subprocess, sys; subprocess.run("
                        "[sys.executable, '-c', 'import pipeline, snakemake'], check=True)"],
                       capture_output=True, cwd="/")
    return p.returncode == 0


def _descendants(pid: int) -> list[int]:
    """Pids of all processes below ``pid`` (from /proc)."""
    children: dict = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def _world_dir(prefix: str) -> Path:
    """A temporary folder that ``nobody`` can enter (pytest's tmp_path is 0700 for root)."""
    d = Path(tempfile.mkdtemp(prefix=prefix))
    d.chmod(0o755)
    return d


# ---------------------------------------------------------------------------------------------
# untrusted input: no code from files


UNSAFE_CALLS = re.compile(
    r"\bimport\s+(c?pickle|marshal|shelve|dill)\b|\bfrom\s+(c?pickle|marshal|shelve)\b"
    r"|(?<![\w.])(eval|exec)\(|yaml\.(load|unsafe_load|load_all|full_load)\("
    r"|yaml\.(Unsafe|Full)?Loader\b|allow_pickle\s*=\s*True|shell\s*=\s*True|os\.system\("
    r"|os\.popen\(|pd\.read_pickle|np\.load\(")


def test_package_never_unpickles_evaluates_or_loads_yaml_unsafely():
    hits = []
    for p in sorted((ROOT / "pipeline").rglob("*.py")):
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
            code = line.split("#", 1)[0]
            if UNSAFE_CALLS.search(code):
                hits.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()}")
    assert hits == []


def test_session_with_python_tag_is_refused_and_runs_nothing(tmp_path):
    from pipeline.errors import ConfigError
    from pipeline.session import load_session

    marker = tmp_path / "EXECUTED"
    (tmp_path / "session.yaml").write_text(
        "speaker: !!python/object/apply:os.system ['touch %s']\nformat: ag100\nsweeps: []\n"
        % marker)
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_session(tmp_path / "session.yaml")
    assert not marker.exists()
    (tmp_path / "config.yaml").write_text(
        "raw: !!python/object/new:subprocess.Popen [['touch', '%s']]\n" % marker)
    from pipeline.config import _load_yaml

    with pytest.raises(ConfigError):
        _load_yaml(tmp_path / "config.yaml")
    assert not marker.exists()


def test_hdf5_attributes_are_read_as_data(tmp_path):
    """A pickled payload in an output's attributes stays bytes: nothing unpickles it."""
    import pickle

    import h5py

    from pipeline.sweep import Sweep, read_sweep, write_sweep

    class Boom:
        def __reduce__(self):
            return (os.system, (f"touch {tmp_path / 'EXECUTED'}",))

    sw = Sweep(np.zeros((4, 1, 2)), ["a"], ["nose"], 200.0, name="s", speaker="x")
    write_sweep(tmp_path / "s.h5", sw, stage="ingest")
    with h5py.File(tmp_path / "s.h5", "a") as f:
        f.attrs["payload"] = np.void(pickle.dumps(Boom()))
        f.attrs["reason"] = np.void(pickle.dumps(Boom()))
    try:
        read_sweep(tmp_path / "s.h5")
    except Exception as e:  # refusing the odd attribute is fine, running it is not
        from pipeline.errors import PipelineError

        assert isinstance(e, (PipelineError, TypeError, ValueError))
    assert not (tmp_path / "EXECUTED").exists()


# ---------------------------------------------------------------------------------------------
# paths from session files stay inside the raw folder


@pytest.mark.parametrize("key,value", [
    ("labels", "../../outside.TextGrid"), ("labels", "/etc/passwd"),
    ("video", "labels/../../x.avi"), ("study", "../DEMOA"), ("study", "/tmp/DEMOA"),
])
def test_paths_leaving_the_raw_folder_are_refused(tmp_path, key, value):
    from pipeline.errors import ConfigError
    from pipeline.session import load_session

    raw = make_raw(tmp_path / "lab", patterns=["p-a"])
    doc = yaml.safe_load((raw / "session.yaml").read_text())
    doc["sweeps"][-1][key] = value
    (raw / "session.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError, match="absolute path|leaves it"):
        load_session(raw / "session.yaml")


def test_workflow_refuses_a_session_whose_paths_leave_the_raw_folder(tmp_path):
    proj = copy_project(tmp_path / "proj")
    raw = make_raw(proj / "lab", patterns=["p-a"])
    doc = yaml.safe_load((raw / "session.yaml").read_text())
    doc["sweeps"][-1]["labels"] = "../../../etc/hostname"
    (raw / "session.yaml").write_text(yaml.safe_dump(doc))
    cfg = config_file(proj, "lab")
    p = snakemake(proj, "-n", f"--configfile={cfg}", check=False)
    assert p.returncode != 0
    assert "leaves it" in p.stdout + p.stderr


def test_unsafe_sweep_ids_are_sanitised_and_quoted(tmp_path):
    """Ids with spaces, quotes, $(...), backticks and ; get safe wildcards; the printed shell
    commands of a dry run carry only those; a real run of their jobs injects nothing."""
    from pipeline.session import SAFE_ID, load_session, safe_sweep_id, sweep_sheet

    proj = copy_project(tmp_path / "proj")
    raw = make_raw(proj / "lab", ids=UNSAFE_IDS)
    sheet = sweep_sheet(load_session(raw / "session.yaml"))
    safe = [r["sweep"] for r in sheet if r["raw_id"] in UNSAFE_IDS]
    assert len(safe) == 2 and all(SAFE_ID.match(s) for s in safe)
    assert safe == [safe_sweep_id(i) for i in UNSAFE_IDS]
    cfg = config_file(proj, "lab")
    p = snakemake(proj, "-n", "-p", f"--configfile={cfg}", "all")
    cmds = [ln for ln in p.stdout.splitlines() if "python -m pipeline" in ln]
    assert cmds
    for ln in cmds:
        assert "$(" not in ln and "`" not in ln and "'q" not in ln
        assert not any(i in ln for i in UNSAFE_IDS)
        for tok in shlex.split(ln):
            assert ";" not in tok or tok.startswith("{")  # JSON options are quoted tokens
    targets = [f"derived/lab/headcorrect/{s}.h5" for s in safe]
    snakemake(proj, f"--configfile={cfg}", *targets)
    from pipeline.sweep import read_status

    for t in targets:
        assert read_status(proj / t)["status"] == "ok", read_status(proj / t)
    assert not list(proj.rglob("INJECTED*")) and not list(Path.cwd().glob("INJECTED*"))


# ---------------------------------------------------------------------------------------------
# raw read-only, and the same outputs after a kill


@pytest.fixture(scope="module")
def clean_run():
    """The tiny corpus built once with raw/ read-only (and as ``nobody`` when possible)."""
    base = _world_dir("massy-hard-")
    proj = copy_project(base / "proj")
    raw = make_raw(proj / "raw" / "lab")
    before = tree_hashes(raw)
    cfg = config_file(proj, "raw/lab")
    hook = base / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(AUDIT_HOOK)
    log = base / "audit.log"
    env = {"PYTHONPATH": str(hook), "MASSY_AUDIT_RAW": str(raw), "MASSY_AUDIT_LOG": str(log)}
    user = NOBODY if _can_run_as_nobody() else None
    if user is not None:
        for p in [proj, *proj.rglob("*")]:
            os.chown(p, NOBODY, NOBODY, follow_symlinks=False)
        log.touch()
        os.chown(log, NOBODY, NOBODY)
    for p in [raw, *raw.rglob("*")]:  # read-only for everyone, owned by root when we are
        if os.geteuid() == 0:
            os.chown(p, 0, 0, follow_symlinks=False)
        p.chmod(0o555 if p.is_dir() else 0o444)
    try:
        p = snakemake(proj, f"--configfile={cfg}", "all", user=user, env=env)
        yield {"proj": proj, "raw": raw, "before": before, "log": log, "user": user,
               "cfg": cfg, "stdout": p.stdout + p.stderr}
    finally:
        for p in [raw, *raw.rglob("*")]:
            p.chmod(0o755 if p.is_dir() else 0o644)
        shutil.rmtree(base, ignore_errors=True)


def _who(clean_run) -> str:
    """Who ran the workflow, and so whether the permissions were enforced."""
    if clean_run["user"] is not None:
        return "nobody (permissions enforced)"
    if os.geteuid() != 0:
        return f"uid {os.geteuid()} (unprivileged: permissions enforced)"
    return "root (permissions not enforced: the audit hook and SHA-256 only)"


@pytest.mark.slow
@pytest.mark.permissions
def test_workflow_with_read_only_raw_changes_nothing_there(clean_run):
    proj, raw = clean_run["proj"], clean_run["raw"]
    assert (proj / "reports" / "index.html").is_file()
    assert (proj / "derived" / "lab" / "pattern_db.h5").is_file()
    assert tree_hashes(raw) == clean_run["before"]
    assert not clean_run["log"].exists() or clean_run["log"].read_text() == ""
    # the hook was active in the jobs: prove it refuses a write under raw
    env = {**os.environ, "PYTHONPATH": str(clean_run["log"].parent / "hook"),
           "MASSY_AUDIT_RAW": str(raw), "MASSY_AUDIT_LOG": str(clean_run["log"]) + ".probe"}
    probe = subprocess.run([sys.executable, "-c", f"open({str(raw / 'x')!r}, 'w')"], env=env,
                           capture_output=True, text=True)
    assert probe.returncode != 0 and "audit" in probe.stderr
    # as root (no usable unprivileged user: the venv's interpreter may live under /root) the
    # permissions are not enforced; the audit hook and the hashes still are. An unprivileged
    # run (.ci/run-unprivileged) proves them: a write under raw/ fails without the hook
    if os.geteuid() != 0:
        with pytest.raises(PermissionError):
            open(raw / "x", "w")
        with pytest.raises(PermissionError):
            open(next(p for p in raw.rglob("*") if p.is_file()), "a")
    print("run as", _who(clean_run))


@pytest.mark.permissions
def test_outputs_get_the_mode_of_a_new_file_and_raw_stays_unwritable(tmp_path):
    """What a lab's shared folders rely on, checked as whoever runs the tests (.ci/run runs
    it once as an unprivileged user): outputs readable by the group and others under umask
    022, and a read-only raw file refuses a write from its own owner."""
    import stat

    from pipeline.atomic import write_text

    old = os.umask(0o022)
    try:
        write_text(tmp_path / "out.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "out.txt").stat().st_mode) == 0o644
    raw = tmp_path / "raw.001"
    raw.write_bytes(b"\0" * 20)
    raw.chmod(0o444)
    try:
        if os.geteuid() == 0:
            pytest.skip("root writes read-only files: run as an unprivileged user "
                        "(.ci/run-unprivileged)")
        with pytest.raises(PermissionError):
            open(raw, "r+b")
    finally:
        raw.chmod(0o644)


@pytest.mark.slow
@pytest.mark.permissions
def test_kill_mid_job_then_rerun_gives_the_same_outputs(clean_run):
    base = _world_dir("massy-kill-")
    try:
        proj = copy_project(base / "proj")
        shutil.copytree(clean_run["raw"], proj / "raw" / "lab")
        cfg = config_file(proj, "raw/lab")
        target = "derived/lab/pattern_db.h5"
        run = snakemake(proj, f"--configfile={cfg}", target, popen=True)
        # wait until some sweeps are done and a later job is running, then kill everything
        deadline = time.time() + 120
        while time.time() < deadline and run.poll() is None:
            if len(list((proj / "derived" / "lab").glob("headcorrect/*.h5"))) >= 2:
                break
            time.sleep(0.05)
        assert run.poll() is None, "the run ended before it could be interrupted"
        # everything this run started: Snakemake, its jobs, the fork server (its own session)
        # and the jobs forked from it
        victims = _descendants(run.pid)
        os.killpg(run.pid, signal.SIGKILL)
        for pid in victims:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        run.wait()
        assert not (proj / target).exists()
        # a killed Snakemake leaves its lock; the profile reruns incomplete jobs
        snakemake(proj, f"--configfile={cfg}", "--unlock")
        snakemake(proj, f"--configfile={cfg}", target)
        assert not list((proj / "derived").rglob(".*.tmp*"))  # no temporary left behind
        got = outputs(proj)
        want = outputs(clean_run["proj"])
        assert sorted(got) == sorted(want)
        for k in want:
            assert got[k] == want[k], k
    finally:
        shutil.rmtree(base, ignore_errors=True)


def test_a_killed_writers_temporary_is_removed_by_the_next_writer(tmp_path):
    from pipeline.atomic import write_text

    (tmp_path / ".out.h5.part.tmp.h5").write_bytes(b"half")  # what a killed writer leaves
    (tmp_path / ".other.h5.part.tmp.h5").write_bytes(b"half")
    write_text(tmp_path / "out.h5", "whole")
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.h5.part.tmp.h5", "out.h5"]


def test_rules_quote_every_shell_placeholder_but_inventory_wildcards():
    """File names reach shell commands only through {x:q}; unquoted are only wildcards whose
    constraint is a fixed alphabet (parameters, pattern ids, schema-checked speakers)."""
    allowed = {"PY", "threads", "wildcards.param", "wildcards.pattern", "wildcards.speaker"}
    found, seen = [], 0
    for p in sorted((ROOT / "rules").glob("*.smk")):
        text = p.read_text()
        for block in re.findall(r"shell:\n((?:\s+\".*\"\n?)+)", text):
            for name in re.findall(r"(?<!\{)\{([^{}:]+)(:q)?\}(?!\})", block):
                seen += 1
                if not name[1] and name[0] not in allowed:
                    found.append(f"{p.name}: {{{name[0]}}}")
    assert found == [] and seen > 40
    schema = yaml.safe_load((ROOT / "schemas" / "session.schema.yaml").read_text())
    assert re.fullmatch(r"\^\[A-Za-z0-9\]\[A-Za-z0-9_.-\]\*\$",
                        schema["properties"]["speaker"]["pattern"])
