"""A fork server that makes the workflow's ~1000 short jobs cheap.

Each job of the workflow is ``python -m pipeline <step> ...``. Most of a short job's time is
importing numpy, scipy, h5py, OpenCV and matplotlib. During a Snakemake run (``onstart`` in the
Snakefile) one server process imports them once and listens on a private UNIX socket; a job's
``python -m pipeline`` then only connects, hands over its argv, working directory, environment
and its stdin/stdout/stderr file descriptors, and the server forks a child that already has
everything imported. The child runs the same ``pipeline.cli.main`` as a direct call would and
sends back the exit code.

Nothing changes when there is no server: the client falls back to running the step itself
(``MASSY_PIPELINE_SERVER`` unset, the socket gone, or a job on another machine of a cluster).
The socket lives in a 0700 folder of its own; the server stops when the process that started it
ends, or after ``idle_s`` without a job.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time

# the client is pipeline/_client.py (C modules only: every job's Python imports it)
from pipeline._client import HDR as _HDR
from pipeline._client import ID_ENV, interpreter_id
from pipeline._client import decode_request, run_via_server  # noqa: F401 (API)
from pipeline._client import recv_exact as _recv_exact

ENV = "MASSY_PIPELINE_SERVER"
TIMES_ENV = "MASSY_JOB_TIMES"  # a file: one JSON line per job (step, wall s, CPU s), for benchmarks

PRELOAD = (
    "numpy", "scipy.signal", "scipy.interpolate", "scipy.optimize", "scipy.ndimage",
    "h5py", "yaml", "jsonschema", "pandas", "cv2", "matplotlib",
    "pipeline.cli", "pipeline.sweep", "pipeline.session", "pipeline.config",
)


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


def _child(conn) -> None:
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
        _job_threads()
        sys.argv = ["python -m pipeline", *req["argv"]]
        from pipeline.cli import main

        t0 = time.perf_counter()
        try:
            code = int(main(req["argv"]) or 0)
        except SystemExit as e:
            if isinstance(e.code, str):
                sys.stderr.write(e.code + "\n")
                code = 1
            else:
                code = int(e.code or 0)
        _record_time(req["argv"], time.perf_counter() - t0)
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


def _record_time(argv: list[str], wall_s: float) -> None:
    path = os.environ.get(TIMES_ENV)
    if not path:
        return
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    # a chained job (--then) is named by all its steps
    step = "+".join([argv[0]] + [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--then"]) \
        if argv else ""
    line = json.dumps({"step": step, "end_unix_s": round(time.time(), 3),
                       "wall_s": round(wall_s, 4),
                       "cpu_s": round(ru.ru_utime + ru.ru_stime, 4)}) + "\n"
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line.encode())  # one short O_APPEND write: lines of parallel jobs never mix
    finally:
        os.close(fd)


def _warm_up() -> None:
    """Pay once the first-use costs every plotting job would pay again (fonts, the Agg
    renderer, PNG writing, the QA figures' modules and PIL fonts): about 0.1 s of each of the
    ~270 QA jobs."""
    try:
        import io

        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(2, 2))
        ax.plot([0, 1], [0, 1], label="a")
        ax.set_title("warm-up")
        ax.legend(loc="upper right")
        fig.savefig(io.BytesIO(), format="png")
        plt.close(fig)
    except Exception:  # only speed is at stake
        pass
    try:  # the QA figures' own first use (their modules, fonts, PIL, PNG encoder): ~0.1 s each
        from pipeline.qa import warm_up

        warm_up()
    except Exception:
        pass


def _package_modules() -> list[str]:
    """Every module of the package (the steps import theirs lazily): loaded once here, a job
    does not compile them again (no bytecode cache when PYTHONDONTWRITEBYTECODE is set)."""
    import pkgutil

    import pipeline

    skip = {"pipeline.__main__", "pipeline.server"}
    return [m.name for m in pkgutil.walk_packages(pipeline.__path__, "pipeline.")
            if m.name not in skip]


def _load_sessions(paths) -> None:
    """Parse and validate the workflow's session files once (~25 ms each time a job would):
    ``load_session`` in a job then finds them in its cache, keyed by path, size and
    modification time, so a changed or new file is read again."""
    from pipeline.session import load_session

    for p in paths:
        try:
            if os.path.isfile(p):
                load_session(p)
        except Exception:  # a bad session is the job's to report
            pass


def _job_threads() -> None:
    """A job gets one core (the rules' ``threads: 1``): OpenCV, imported in the parent with its
    own pool, is held to the job's OPENCV_FOR_THREADS_NUM (its two threads cost the lip-width
    step 0.2 s of CPU per sweep on 2 busy cores)."""
    cv2 = sys.modules.get("cv2")
    if cv2 is not None:
        try:
            cv2.setNumThreads(int(os.environ.get("OPENCV_FOR_THREADS_NUM", "1")))
        except (ValueError, AttributeError):
            pass


def serve(path: str, parent_pid: int | None = None, idle_s: float = 3600.0,
          preload=PRELOAD, sessions=()) -> None:
    """Import ``preload``, then fork one child per connection until the parent is gone."""
    import importlib
    import signal

    os.environ.setdefault("MPLBACKEND", "Agg")
    os.environ.setdefault("OPENCV_FOR_THREADS_NUM", "1")
    for mod in (*preload, *_package_modules()):
        try:
            importlib.import_module(mod)
        except Exception:  # a missing optional module only costs speed
            pass
    _warm_up()
    _load_sessions(sessions)
    try:  # the provenance's source hash: the code as it is when the run starts
        from pipeline.steps._common import code_version

        code_version()
    except Exception:
        pass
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
                _child(conn)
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
    """Start a server in the background and return ``(Popen, socket path)`` at once: it
    imports while the caller goes on (the workflow launches it while Snakemake builds its DAG).
    :func:`wait_ready` then points this process's jobs at it."""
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
