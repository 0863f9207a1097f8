"""Speed of the QA figures and the report on the test fixture (goal: < 1 s per QA plot).

    python benchmarks/bench_qa.py [--repeat 5] [--keep DIR]

Prints the time per pattern QA plot and per lip width QA plot (``python -m pipeline
lipwidth-qa`` of one sweep, session loading included, as a workflow job), the time of a bare
1600 x 1000 matplotlib PNG measured in the same run (the baseline: what any figure of that size
costs here) and the ratios, then the report's build time on the same fixture. Imports are
excluded (a warm-up render of each figure first). ``--keep DIR`` copies one PNG of each kind
there, to look at.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--keep", type=Path, default=None, help="copy sample PNGs into this folder")
    a = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipeline.cli import main as cli_main
    from pipeline.reporting.qa import load_normalisation_doc, load_sweep_qa, render_pattern_qa
    from pipeline.reporting.report import build_report
    from test_qa import make_corpus

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        rows, _ = make_corpus(root)
        d = root / "derived" / "demo"
        norm = load_normalisation_doc(d / "normalisation.json")

        def one(r, out):
            q = load_sweep_qa(r["sweep"], video=r["video"], **{
                s: d / s / f"{r['sweep']}.h5" for s in
                ("headcorrect", "parameters", "segments", "targets", "lipwidth")})
            render_pattern_qa(r["pattern"], [q], norm, out)

        # a session over the fixture's videos, so that the lip width QA finds them
        vid_dir = root / "raw" / "demo"
        vid_dir.mkdir(parents=True, exist_ok=True)
        entries = [{"id": r["sweep"], "file": f"{r['sweep']}.pos", "pattern": r["pattern"],
                    **({"video": Path(r["video"]).name} if r["video"] else {})} for r in rows]
        session = vid_dir / "session.yaml"
        session.write_text(json.dumps({"speaker": "demo", "format": "pos",
                                       "channels": {"1": "nose"},
                                       "video": {"fps": 25, "offset_s": 0.0},
                                       "sweeps": entries}))  # JSON is YAML
        lw_rows = [r for r in rows if r["video"]]

        def lipqa(r, out):
            rc = cli_main(["lipwidth-qa", "--session", str(session), "--sweep", r["sweep"],
                           "--lipwidth", str(d / "lipwidth" / f"{r['sweep']}.h5"),
                           "--targets", str(d / "targets" / f"{r['sweep']}.h5"),
                           "--out", str(out)])
            assert rc == 0

        def bare(out):
            fig = plt.figure(figsize=(16, 10), dpi=100)
            ax = fig.add_subplot(111)
            ax.plot(range(600))
            fig.savefig(out)
            plt.close(fig)

        one(rows[0], root / "warm.png")
        lipqa(lw_rows[0], root / "warm_lip.png")
        bare(root / "warm_bare.png")
        logging.disable(logging.INFO)  # the steps' log lines are not what is measured
        t_qa, t_bare, c_qa, c_bare, t_lip, c_lip = [], [], [], [], [], []
        for i in range(a.repeat):
            for r in rows:
                t0, c0 = time.perf_counter(), time.process_time()
                one(r, root / f"qa_{i}_{r['pattern']}.png")
                t_qa.append(time.perf_counter() - t0)
                c_qa.append(time.process_time() - c0)
            for r in lw_rows:
                t0, c0 = time.perf_counter(), time.process_time()
                lipqa(r, root / f"lip_{i}_{r['sweep']}.png")
                t_lip.append(time.perf_counter() - t0)
                c_lip.append(time.process_time() - c0)
            t0, c0 = time.perf_counter(), time.process_time()
            bare(root / f"bare_{i}.png")
            t_bare.append(time.perf_counter() - t0)
            c_bare.append(time.process_time() - c0)
        for r in rows:
            out = root / "reports" / "qa" / "demo" / f"{r['pattern']}.png"
            out.parent.mkdir(parents=True, exist_ok=True)
            one(r, out)
        if a.keep:
            a.keep.mkdir(parents=True, exist_ok=True)
            for r in rows:
                shutil.copy(root / f"qa_0_{r['pattern']}.png", a.keep / f"qa_{r['pattern']}.png")
            for r in lw_rows:
                shutil.copy(root / f"lip_0_{r['sweep']}.png", a.keep / f"lip_{r['sweep']}.png")
        t0, c0 = time.perf_counter(), time.process_time()
        build_report(root / "derived", root / "reports", ["demo"], out=root / "reports" / "index.html")
        t_rep, c_rep = time.perf_counter() - t0, time.process_time() - c0
    med = lambda x: sorted(x)[len(x) // 2]  # noqa: E731
    load = os.getloadavg()[0]
    print(f"cores: {os.cpu_count()}, load average {load:.1f} (wall times suffer above the "
          f"core count; CPU times do not)")
    print(f"QA plot (load + render + save), median of {len(t_qa)}: wall {med(t_qa):.3f} s, "
          f"CPU {med(c_qa):.3f} s (max wall {max(t_qa):.3f} s)")
    print(f"baseline bare 1600x1000 PNG, median of {len(t_bare)}: wall {med(t_bare):.3f} s, "
          f"CPU {med(c_bare):.3f} s")
    print(f"ratio QA / baseline: wall {med(t_qa) / med(t_bare):.1f}, "
          f"CPU {med(c_qa) / med(c_bare):.1f}")
    print(f"135 QA plots, estimated serial CPU: {135 * med(c_qa):.0f} s")
    print(f"lip width QA plot (session + load + render + save), median of {len(t_lip)}: "
          f"wall {med(t_lip):.3f} s, CPU {med(c_lip):.3f} s (max wall {max(t_lip):.3f} s)")
    print(f"ratio lip width QA / baseline: wall {med(t_lip) / med(t_bare):.1f}, "
          f"CPU {med(c_lip) / med(c_bare):.1f}")
    print(f"report on the 4-pattern fixture: wall {t_rep:.2f} s, CPU {c_rep:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
