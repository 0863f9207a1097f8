"""The pipeline's side of the fork server (``pipeline.jobserver.server`` manages the processes).

:class:`PipelineApp` is the one hook the server calls: which modules to import before forking
(numpy, scipy, h5py, OpenCV, matplotlib and every module of the package), the warm-ups that
would otherwise cost every job again (the session files, the QA figures' fonts and renderer,
the source hash of the provenance, the config schema's validators), what a forked child does
before its job (OpenCV's thread pool held to the job's one core), the job itself
(``pipeline.cli.main``), and what it records after (job times, for the benchmarks).
"""

from __future__ import annotations

import json
import os
import sys

#: a file: one JSON line per job (step, end time, wall s, CPU s), for benchmarks
TIMES_ENV = "MASSY_JOB_TIMES"

PRELOAD = (
    "numpy", "scipy.signal", "scipy.interpolate", "scipy.optimize", "scipy.ndimage",
    "h5py", "yaml", "jsonschema", "pandas", "cv2", "matplotlib",
    "pipeline.cli", "pipeline.sweep", "pipeline.session", "pipeline.config",
)

#: config sections whose validators the steps use (``parse_options(args, section)``)
SECTIONS = ("headmotion", "lipwidth", "segments", "targets", "fit", "synthesis", "demo")


def package_modules() -> list[str]:
    """Every module of the package (the steps import theirs lazily): loaded once in the
    server, a job does not compile them again (no bytecode cache when
    PYTHONDONTWRITEBYTECODE is set)."""
    import pkgutil

    import pipeline

    return [m.name for m in pkgutil.walk_packages(pipeline.__path__, "pipeline.")
            if m.name != "pipeline.__main__"]


class PipelineApp:
    """The hooks of ``pipeline.jobserver.server.serve`` for the workflow's jobs."""

    def __init__(self, sessions=()):
        self.sessions = [str(s) for s in sessions]

    def preload(self) -> list[str]:
        return [*PRELOAD, *package_modules()]

    def warm_up(self) -> None:
        """Pay once, before forking, what every job would pay again. Only speed is at stake:
        a warm-up that fails is skipped (the job then pays the cost itself)."""
        os.environ.setdefault("MPLBACKEND", "Agg")
        os.environ.setdefault("OPENCV_FOR_THREADS_NUM", "1")
        for warm in (_matplotlib, _qa_figures, self._sessions, _source_hash, _schemas, _opencv,
                     _face_mesh):
            try:
                warm()
            except Exception:
                pass

    def _sessions(self) -> None:
        """Parse and validate the workflow's session files (~25 ms each time a job would):
        ``load_session`` in a job then finds them in its cache, keyed by path, size and
        modification time, so a changed or new file is read again."""
        from pipeline.session import load_session

        for p in self.sessions:
            try:
                if os.path.isfile(p):
                    load_session(p)
            except Exception:  # a bad session is the job's to report
                pass

    def before_job(self) -> None:
        """A job gets one core (the rules' ``threads: 1``): OpenCV, imported in the server with
        its own pool, is held to the job's OPENCV_FOR_THREADS_NUM (its two threads cost the
        lip-width stage 0.2 s of CPU per sweep on 2 busy cores)."""
        cv2 = sys.modules.get("cv2")
        if cv2 is not None:
            try:
                cv2.setNumThreads(int(os.environ.get("OPENCV_FOR_THREADS_NUM", "1")))
            except (ValueError, AttributeError):
                pass

    def run(self, argv: list[str]) -> int:
        from pipeline.cli import main

        return int(main(argv) or 0)

    def after_job(self, argv: list[str], wall_s: float) -> None:
        """Append the job's step, wall and CPU time to ``$MASSY_JOB_TIMES`` when set.

        This replaces Snakemake's ``benchmark:`` directive for served jobs: Snakemake measures
        the process it started, here the thin client that waits on the socket, not the forked
        child that does the work, so its benchmark files would show almost no CPU time."""
        path = os.environ.get(TIMES_ENV)
        if not path:
            return
        import resource
        import time

        ru = resource.getrusage(resource.RUSAGE_SELF)
        line = json.dumps({"step": argv[0] if argv else "", "end_unix_s": round(time.time(), 3),
                           "wall_s": round(wall_s, 4),
                           "cpu_s": round(ru.ru_utime + ru.ru_stime, 4)}) + "\n"
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line.encode())  # one O_APPEND write: lines of parallel jobs never mix
        finally:
            os.close(fd)


def _matplotlib() -> None:
    """Fonts, the Agg renderer and PNG writing: their first use in a process."""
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


def _qa_figures() -> None:
    """The QA figures' own first use (their modules, PIL fonts, PNG encoder): ~0.1 s of each
    QA job (one per pattern)."""
    from pipeline.reporting.qa import warm_up

    warm_up()


def _opencv() -> None:
    """OpenCV's colour tables: a process's first BGR -> CIELAB conversion builds them (~0.1 s
    of CPU, in every lip-width job otherwise). The server is held to one OpenCV thread first,
    as a job is, so that no thread pool is started before forking."""
    import cv2
    import numpy as np

    cv2.setNumThreads(int(os.environ.get("OPENCV_FOR_THREADS_NUM", "1")))
    img = np.zeros((8, 8, 3), np.uint8)
    cv2.cvtColor(img, cv2.COLOR_BGR2LAB)
    cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


def _face_mesh() -> None:
    """The workflow's face-mesh model (``resources/face_landmark.tflite`` of the working
    folder, where the fetch step puts it), read and run once: a lip-width job then finds it in
    ``load_net``'s cache (keyed by path, size and modification time: a re-fetched file is read
    again) instead of reading it and paying the first forward pass's set-up (~20 ms)."""
    from pipeline.steps.lipwidth import MODEL_FILE, load_model

    if os.path.isfile(MODEL_FILE):
        net, _ = load_model(MODEL_FILE)  # None for the fetch step's "unavailable" marker
        if net is not None:
            import numpy as np

            from pipeline import facemesh

            facemesh.run_mesh(net, np.zeros((64, 64, 3), np.uint8), (32.0, 32.0, 64.0))


def _source_hash() -> None:
    """The provenance's source hash: the code as it is when the run starts."""
    from pipeline.steps._common import code_version

    code_version()


def _schemas() -> None:
    from pipeline.config import format_defaults, section_options

    for s in SECTIONS:
        section_options(s, {})
    format_defaults("ag100")
