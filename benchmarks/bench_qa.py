"""Speed of the QA figure and the report on the test fixture (issue 6: < 1 s per QA plot).

    python benchmarks/bench_qa.py [--repeat 5]

Prints the time per QA plot, the time of a bare 1600 x 1000 matplotlib PNG measured in the same
run (the baseline: what any figure of that size costs here) and their ratio, then the report's
build time on the same fixture. Imports are excluded (warm-up render first).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipeline.qa import load_normalisation_doc, load_sweep_qa, render_pattern_qa
    from pipeline.report import build_report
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

        def bare(out):
            fig = plt.figure(figsize=(16, 10), dpi=100)
            ax = fig.add_subplot(111)
            ax.plot(range(600))
            fig.savefig(out)
            plt.close(fig)

        one(rows[0], root / "warm.png")
        bare(root / "warm_bare.png")
        t_qa, t_bare, c_qa, c_bare = [], [], [], []
        for i in range(a.repeat):
            for r in rows:
                t0, c0 = time.perf_counter(), time.process_time()
                one(r, root / f"qa_{i}_{r['pattern']}.png")
                t_qa.append(time.perf_counter() - t0)
                c_qa.append(time.process_time() - c0)
            t0, c0 = time.perf_counter(), time.process_time()
            bare(root / f"bare_{i}.png")
            t_bare.append(time.perf_counter() - t0)
            c_bare.append(time.process_time() - c0)
        for r in rows:
            out = root / "reports" / "qa" / "demo" / f"{r['pattern']}.png"
            out.parent.mkdir(parents=True, exist_ok=True)
            one(r, out)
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
    print(f"report on the 4-pattern fixture: wall {t_rep:.2f} s, CPU {c_rep:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
