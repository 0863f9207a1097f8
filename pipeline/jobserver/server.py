"""A fork server that makes the workflow's short jobs cheap.

Each job of the workflow is ``python -m pipeline <step> ...``. Most of a short job's time is
importing numpy, scipy, h5py, OpenCV and matplotlib. During a Snakemake run (``onstart`` in the
Snakefile) one server process imports them once and listens on a private UNIX socket; a job's
``python -m pipeline`` then only connects, hands over its argv, working directory, environment
and its stdin/stdout/stderr file descriptors, and the server forks a child that already has
everything imported. The child runs the same ``pipeline.cli.main`` as a direct call would and
sends back the exit code.

This module manages processes and nothing else: what to import, what to warm up, how to run a
job and what to record after it are the application's hook, an object with ``preload()``,
``warm_up()``, ``before_job()``, ``run(argv) -> int`` and ``after_job(argv, wall_s)``
(the pipeline's: ``pipeline.jobserver.app.PipelineApp``).

Nothing changes when there is no server: the client falls back to running the step itself
(``MASSY_PIPELINE_SERVER`` unset, the socket gone, or a job on another machine of a cluster).
The socket lives in a 0700 folder of its own; the server stops when the process that started it
ends, or after ``idle_s`` without a job.
"""

from __future__ import annotations

import os
import socket
import sys
import time

# the client is pipeline/jobserver/client.py (C modules only: every job's Python imports it)
from pipeline.jobserver.client import HDR as _HDR
from pipeline.jobserver.client import ID_ENV, interpreter_id
from pipeline.jobserver.client import decode_request, run_via_server  # noqa: F401 (API)
from pipeline.jobserver.client import recv_exact as _recv_exact

ENV = "MASSY_PIPELINE_SERVER"


# ------------------------------------------------------------------------------ server


def _watch_client(conn) -> None:
    """End this job's process group when the client goes away (Snakemake killed the job)."""
    import signal
    import threading

    def watch():
        try:
            while conn.recv(1):
                pass
        except OSError:
            pass
        os.killpg(os.getpgid(0), signal.SIGKILL)

    threading.Thread(target=watch, daemon=True).start()


def _child(conn, app) -> None:
    """In the forked child: take over the client's stdio, environment and cwd, run the step."""
    import signal

    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    code = 1
    try:
        msg, fds, _flags, _addr = socket.recv_fds(conn, _HDR.size, 3)
        (n,) = _HDR.unpack(msg if len(msg) == _HDR.size else msg + _recv_exact(conn, _HDR.size - len(msg)))
        req = decode_request(_recv_exact(conn, n))
        for target, fd in zip((0, 1, 2), fds):
            os.dup2(fd, target)
            os.close(fd)
        os.setpgid(0, 0)  # the job and anything it starts form one group, ended together
        _watch_client(conn)
        os.chdir(req["cwd"])
        os.environ.clear()
        os.environ.update(req["env"])
        os.environ.pop(ENV, None)  # a step that starts `python -m pipeline` runs it directly
        app.before_job()
        sys.argv = ["python -m pipeline", *req["argv"]]
        t0 = time.perf_counter()
        try:
            code = int(app.run(req["argv"]) or 0)
        except SystemExit as e:
            if isinstance(e.code, str):
                sys.stderr.write(e.code + "\n")
                code = 1
            else:
                code = int(e.code or 0)
        app.after_job(req["argv"], time.perf_counter() - t0)
    except BaseException:  # a bug in the step: report it like a direct run would
        import traceback

        traceback.print_exc()
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except Exception:
            pass
        try:
            conn.sendall(_HDR.pack(code & 0xFFFF))
        except OSError:
            pass
        os._exit(code & 0xFF)


def serve(path: str, app, parent_pid: int | None = None, idle_s: float = 3600.0) -> None:
    """Import ``app.preload()`` and call ``app.warm_up()``, then fork one child per
    connection (which runs ``app.run(argv)``) until the parent is gone."""
    import importlib
    import signal

    for mod in app.preload():
        try:
            importlib.import_module(mod)
        except Exception:  # a missing optional module only costs speed
            pass
    app.warm_up()
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # children are reaped by the kernel

    def _terminate(signum, frame):
        # nothing to flush: remove the socket and leave without finalising a large heap of
        # modules (0.4 s at the end of every run)
        _remove(path)
        os._exit(0)

    signal.signal(signal.SIGTERM, _terminate)
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    if os.path.exists(path):
        os.unlink(path)
    sock.bind(path)
    os.chmod(path, 0o600)
    sock.listen(64)
    sock.settimeout(1.0)
    idle = 0.0
    try:
        while True:
            if parent_pid and not _alive(parent_pid):
                break
            try:
                conn, _ = sock.accept()
            except socket.timeout:
                idle += 1.0
                if idle >= idle_s:
                    break
                continue
            idle = 0.0
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:
                sock.close()
                conn.settimeout(None)
                _child(conn, app)
            conn.close()
    finally:
        sock.close()
        _remove(path)


def _remove(path: str) -> None:
    """The socket and its private folder (left alone if something else is in it)."""
    for f in (os.unlink, os.rmdir):
        try:
            f(path)
        except OSError:
            pass
        path = os.path.dirname(path)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def launch(parent_pid: int | None = None, sessions=()):
    """Start a server (``python -m pipeline serve``) in the background and return ``(Popen,
    socket path)`` at once: it imports while the caller goes on (the workflow launches it
    while Snakemake builds its DAG). :func:`wait_ready` then points this process's jobs at it."""
    import subprocess
    import tempfile

    folder = tempfile.mkdtemp(prefix="massy-srv-")
    os.chmod(folder, 0o700)
    path = os.path.join(folder, "s")
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "serve", "--socket", path,
                             "--parent", str(parent_pid or os.getpid()),
                             "--session", *map(str, sessions)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    return proc, path


def wait_ready(proc, path: str, timeout_s: float = 5.0) -> None:
    """Wait until the server listens (or ``timeout_s``), then set ``MASSY_PIPELINE_SERVER`` in
    ``os.environ`` so that jobs started from here use it; jobs that find no server run
    themselves."""
    import time

    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if os.path.exists(path) or proc.poll() is not None:
            break
        time.sleep(0.02)
    os.environ[ENV] = path
    # the server runs this process's interpreter (launch) in its cgroup: jobs of another
    # interpreter or cgroup must not join it (their conda env, container or limits)
    os.environ[ID_ENV] = interpreter_id()


def start(parent_pid: int | None = None, sessions=()):
    """:func:`launch` and :func:`wait_ready`: ``(Popen, socket path)``."""
    proc, path = launch(parent_pid, sessions)
    wait_ready(proc, path)
    return proc, path


def stop(proc, path: str | None = None) -> None:
    import shutil

    path = os.environ.pop(ENV, None) or path
    os.environ.pop(ID_ENV, None)
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except Exception:
            proc.kill()
    if path:
        shutil.rmtree(os.path.dirname(path), ignore_errors=True)
