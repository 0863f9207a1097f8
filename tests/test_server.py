"""The fork server gives the same results and exit codes as a direct run, and falls back."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.jobserver.server import ENV, run_via_server, start, stop

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def server():
    proc, path = start()
    for _ in range(1200):  # wait until the preloading is done and it listens
        if os.path.exists(path):
            break
        time.sleep(0.05)
    else:
        pytest.fail("the server did not listen within 60 s")
    yield path
    stop(proc)


def _run(args, env_path, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != ENV}
    if env_path:
        env[ENV] = env_path
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True,
                          text=True, env=env, cwd=tmp_path, timeout=120)


def test_same_output_and_exit_code(server, tmp_path):
    for args in (["--help"], ["no-such-step"], ["ingest", "--session", "missing.yaml",
                                                 "--sweep", "x", "--out", "o.h5"]):
        direct = _run(args, None, tmp_path)
        served = _run(args, server, tmp_path)
        assert served.returncode == direct.returncode, args
        assert served.stdout == direct.stdout
        assert direct.stderr.splitlines()[-1:] == served.stderr.splitlines()[-1:]


def test_cwd_and_environment_are_the_clients(server, tmp_path):
    (tmp_path / "session.yaml").write_text("speaker: [unclosed\n")
    r = _run(["ingest", "--session", "session.yaml", "--sweep", "x", "--out", "o.h5"], server,
             tmp_path)
    assert r.returncode != 0 and "session.yaml" in r.stderr


def test_falls_back_without_server(tmp_path):
    assert run_via_server(str(tmp_path / "none"), ["--help"]) is None
    r = _run(["--help"], str(tmp_path / "gone.sock"), tmp_path)
    assert r.returncode == 0 and "MASSY" in r.stdout


def test_job_ends_when_its_client_is_killed(server, tmp_path):
    """Snakemake kills a job's shell on interrupt: the forked job must not live on."""
    import signal

    env = {k: v for k, v in os.environ.items() if k != ENV}
    env[ENV] = server
    # reading the session from stdin waits on our open pipe (a stand-in for a long job)
    p = subprocess.Popen([sys.executable, "-m", "pipeline", "ingest", "--session", "/dev/stdin",
                          "--sweep", "x", "--out", "o.h5"],
                         stdin=subprocess.PIPE, env=env, cwd=tmp_path)
    time.sleep(1.0)
    before = _children_of_server(server)
    assert before, "the job should be running in a child of the server"
    p.send_signal(signal.SIGKILL)
    p.wait()
    for _ in range(50):
        if not (_children_of_server(server) & before):
            break
        time.sleep(0.1)
    assert not (_children_of_server(server) & before)


def _children_of_server(path):
    out = subprocess.run(["ps", "-ww", "-eo", "pid,ppid,args"], capture_output=True, text=True).stdout
    server_pids = {line.split()[0] for line in out.splitlines() if f"--socket {path}" in line
                   and " serve " in line}
    return {line.split()[0] for line in out.splitlines()[1:]
            if line.split()[1] in server_pids}


def test_a_job_of_another_interpreter_runs_in_its_own(tmp_path):
    """A job whose interpreter (a conda: rule's environment, a container) or cgroup differs
    from the server's never joins it: it runs the step itself. A listening socket that counts
    connections stands in for the server."""
    import shutil
    import socket
    import threading

    from pipeline.jobserver.client import ID_ENV, interpreter_id, server_for_me

    path = str(tmp_path / "s")
    lst = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    lst.bind(path)
    lst.listen(8)
    seen = []

    def accept():
        while True:
            try:
                conn, _ = lst.accept()
            except OSError:
                return
            seen.append(1)
            conn.close()  # the client then runs the step itself (nothing had started)

    threading.Thread(target=accept, daemon=True).start()
    mine = interpreter_id()
    assert server_for_me({ENV: path, ID_ENV: mine}) == path
    # the names of one interpreter (a job's `python`, the server's `python3`) are one identity
    bindir = Path(sys.executable).parent
    names = [bindir / n for n in ("python", "python3") if (bindir / n).exists()]
    ids = {subprocess.run([str(n), "-c", "from pipeline.jobserver.client import interpreter_id; "
                           "print(repr(interpreter_id()))"], capture_output=True, text=True,
                          cwd=ROOT).stdout.strip() for n in names}
    assert len(ids) == 1 and repr(mine) in ids
    assert server_for_me({ENV: path, ID_ENV: mine.replace(sys.prefix, "/other/env")}) is None
    assert server_for_me({ENV: path}) is None

    def run(python, ident):
        env = {k: v for k, v in os.environ.items() if k not in (ENV, ID_ENV)}
        env.update({ENV: path, ID_ENV: ident,
                    "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))})
        return subprocess.run([python, "-m", "pipeline", "--help"], capture_output=True,
                              text=True, env=env, cwd=tmp_path, timeout=120)

    try:
        run(sys.executable, mine)  # the server's own interpreter joins it
        assert len(seen) == 1
        # another environment's Python (its prefix differs): runs itself, never connects
        r = run(sys.executable, mine.replace(sys.prefix, "/opt/conda/envs/other"))
        assert r.returncode == 0 and "MASSY" in r.stdout and len(seen) == 1
        base = shutil.which("python3", path="/usr/bin:/usr/local/bin")
        if base and sys.prefix != sys.base_prefix:
            # the system's Python, outside this virtual environment, with the server's
            # identity in its environment (as a conda: rule's job inherits it)
            r = run(base, mine)
            assert len(seen) == 1, "a job of another interpreter joined the server"
    finally:
        lst.close()


def test_warm_up_leaves_the_face_model_to_the_jobs(tmp_path, monkeypatch):
    """The server's warm-up reads the workflow's model (resources/ of the working folder) into
    ``load_net``'s cache, where a forked job finds it, and builds OpenCV's CIELAB tables."""
    from pipeline import facemesh
    from pipeline.jobserver.app import PipelineApp
    from pipeline.steps.fetch_model import ensure_model
    from pipeline.steps.lipwidth import MODEL_FILE

    try:
        model = ensure_model(ROOT / "resources" / "face_landmark.tflite")
    except RuntimeError as e:
        pytest.skip(f"face-landmark model cannot be fetched: {e}")
    (tmp_path / "resources").mkdir()
    os.symlink(model, tmp_path / MODEL_FILE)
    monkeypatch.chdir(tmp_path)
    facemesh._net_cache.clear()
    PipelineApp().warm_up()
    assert len(facemesh._net_cache) == 1
    net = next(iter(facemesh._net_cache.values()))
    assert facemesh.load_net(MODEL_FILE) is net  # a job's load: no second read
