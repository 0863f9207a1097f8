"""``python -m pipeline <step>``: through the workflow's fork server when one runs, else here."""

import os
import sys

# A job gets the cores Snakemake gave it, no more: BLAS thread pools oversubscribe the machine
# when several jobs run at once (a least-squares fit ran 10x slower with them).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
             "OPENCV_FOR_THREADS_NUM"):
    os.environ.setdefault(_var, "1")


def _run(argv: list[str]) -> int:
    if argv[:1] == ["serve"]:
        import argparse

        from pipeline.jobserver.app import PipelineApp
        from pipeline.jobserver.server import serve

        p = argparse.ArgumentParser(prog="python -m pipeline serve",
                                    description="fork server for the workflow's jobs")
        p.add_argument("--socket", required=True)
        p.add_argument("--parent", type=int, default=None, help="stop when this process ends")
        p.add_argument("--idle-s", type=float, default=3600.0)
        p.add_argument("--session", nargs="*", default=[],
                       help="session files to load once for all jobs (those that exist)")
        a = p.parse_args(argv[1:])
        serve(a.socket, PipelineApp(a.session), a.parent, a.idle_s)
        return 0
    if os.environ.get("MASSY_PIPELINE_SERVER"):  # pipeline.jobserver.server.ENV
        from pipeline.jobserver.client import run_via_server, server_for_me

        # a job in another interpreter (a conda: rule, a container) or cgroup runs itself
        path = server_for_me(os.environ)
        code = run_via_server(path, argv) if path else None
        if code is not None:
            return code
    from pipeline.cli import main

    return main(argv)


raise SystemExit(_run(sys.argv[1:]))
