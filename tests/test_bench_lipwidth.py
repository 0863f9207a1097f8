"""The lip-width benchmark uses its fork server only once a job has run through the socket, and
its profile of the tracker times the parts without changing the tracker."""

import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: a fork server with an application that runs nothing, started after a delay (argv: socket,
#: delay s); it stands in for the pipeline's, whose imports take tens of seconds
SERVER = """
import sys, time
time.sleep(float(sys.argv[2]))
from pipeline.jobserver.server import serve

class App:
    def preload(self): return []
    def warm_up(self): pass
    def before_job(self): pass
    def run(self, argv): return 0
    def after_job(self, argv, wall_s): pass

serve(sys.argv[1], App(), None, 60.0)
"""

#: a process that binds the socket and never listens (a server caught between the two)
BOUND_ONLY = """
import socket, sys, time
s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
s.bind(sys.argv[1])
time.sleep(60)
"""


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_lipwidth
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    return bench_lipwidth


def _start(code, *args):
    return subprocess.Popen([sys.executable, "-c", code, *map(str, args)], cwd=str(ROOT),
                            env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})


def _stop(proc):
    proc.terminate()
    proc.wait(timeout=30)


def test_waits_for_a_slow_server_until_a_job_runs(bench, tmp_path):
    from pipeline.jobserver.server import run_via_server

    sock = tmp_path / "s"
    proc = _start(SERVER, sock, 2.0)
    try:
        waited = bench.wait_for_server(sock, proc, timeout_s=120.0)
        assert waited >= 2.0
        assert run_via_server(str(sock), ["anything"]) == 0
    finally:
        _stop(proc)


def test_a_bound_socket_that_does_not_listen_is_not_ready(bench, tmp_path):
    sock = tmp_path / "s"
    proc = _start(BOUND_ONLY, sock)
    try:
        t0 = time.monotonic()
        while not sock.exists() and time.monotonic() - t0 < 60:
            time.sleep(0.05)
        assert sock.exists()
        with pytest.raises(RuntimeError, match="not answering"):
            bench.wait_for_server(sock, proc, timeout_s=1.5)
    finally:
        _stop(proc)


def test_a_server_that_exits_first_is_reported(bench, tmp_path):
    proc = _start("raise SystemExit(3)")
    proc.wait(timeout=60)
    with pytest.raises(RuntimeError, match="exited with code 3"):
        bench.wait_for_server(tmp_path / "s", proc, timeout_s=60.0)


def test_profile_times_the_parts_and_puts_the_tracker_back(bench, capsys, tmp_path):
    import numpy as np

    from pipeline import facemesh
    from pipeline.demo import videosynth

    before = {name: getattr(facemesh, name) for name, _ in bench.PROFILE_PARTS
              if hasattr(facemesh, name)}
    t = np.arange(4) / 25.0
    videosynth.write_demo_video(tmp_path / "d.avi", t, np.zeros(4), np.full(4, 0.5),
                                np.zeros(4))
    frames = bench.frames_of(tmp_path / "d.avi")
    # without the net the tracker runs the colour fallback on every frame
    split = bench.profile_split([frames], None, repeats=1)
    assert {name: getattr(facemesh, name) for name in before} == before
    assert split["forward pass"] == 0.0
    assert split["colour fallback"] > 0.0
    # the top-level parts do not call one another (the forward pass is inside the mesh's)
    parts = sum(v for k, v in split.items()
                if k not in ("whole tracker", "forward pass") and not k.startswith("  "))
    assert parts <= split["whole tracker"] * 1.001
    bench.print_split(split, len(frames), "test")
    out = capsys.readouterr().out
    assert "colour fallback" in out and "the rest" in out
