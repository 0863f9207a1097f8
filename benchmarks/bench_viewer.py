"""Opening time of a speaker's sweep viewer in headless Chromium, from file:// (< 2 s).

    python benchmarks/bench_viewer.py [reports/viewer/demo/index.html] [--repeat 5]

Each run starts a fresh browser and a fresh profile (nothing cached), navigates to the page
and waits until its first sweep is drawn: ``open_ms`` is ``performance.now()`` at that moment
(from navigation start). The baseline, measured in the same run the same way: a blank page
with one inline script that records ``performance.now()`` when it runs, i.e. what navigating
to any local page costs on this machine right now. Prints min / median / max of both and the
ratio of the medians.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

BLANK = ("<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>blank</title></head><body>"
         "<script>window.MassyViewer = {state: function () { return {ready: true, openedMs: "
         "performance.now()}; }}; window.MassyViewer.t = performance.now();</script></body></html>")


def open_once(page: Path, ready_js: str, time_js: str) -> float:
    from check_viewer_chromium import Page, Pipe, find_browser

    with tempfile.TemporaryDirectory() as profile:
        cdp = Pipe(find_browser(), profile)
        try:
            tid = cdp.call("Target.createTarget", {"url": "about:blank"})["targetId"]
            sid = cdp.call("Target.attachToTarget", {"targetId": tid, "flatten": True})["sessionId"]
            cdp.call("Page.enable", session=sid)
            cdp.call("Runtime.enable", session=sid)
            p = Page(cdp, sid)
            cdp.call("Page.navigate", {"url": page.resolve().as_uri()}, session=sid)
            p.wait(ready_js, timeout=30)
            return float(p.eval(time_js))
        finally:
            cdp.close()


def main() -> int:
    from check_viewer_chromium import find_browser

    ap = argparse.ArgumentParser()
    ap.add_argument("page", nargs="?", default=str(ROOT / "reports" / "viewer" / "demo" / "index.html"))
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    page = Path(a.page)
    if not page.is_file():
        print(f"{page} not found: run `snakemake all` first (or name a viewer page)")
        return 1
    if not find_browser():
        print("chromium not found (apt-get install chromium)")
        return 3
    n_sweeps = page.read_text(encoding="utf-8").count('"file":"data/')
    with tempfile.TemporaryDirectory() as tmp:
        blank = Path(tmp) / "blank.html"
        blank.write_text(BLANK)
        view, base = [], []
        for _ in range(a.repeat):  # interleaved: both see the same load of the machine
            view.append(open_once(page, "!!(window.MassyViewer && MassyViewer.state().ready)",
                                  "MassyViewer.state().openedMs"))
            base.append(open_once(blank, "!!(window.MassyViewer && MassyViewer.t)",
                                  "MassyViewer.t"))
    fmt = lambda xs: (f"min {min(xs):7.1f}  median {statistics.median(xs):7.1f}  "  # noqa: E731
                      f"max {max(xs):7.1f} ms")
    print(f"viewer page {page} ({n_sweeps} sweeps), {a.repeat} runs, fresh browser each")
    print(f"  viewer, first sweep drawn: {fmt(view)}")
    print(f"  baseline, blank page     : {fmt(base)}")
    print(f"  ratio of medians: {statistics.median(view) / statistics.median(base):.2f}")
    try:
        import os

        print(f"  load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores ({time.strftime('%H:%M')})")
    except OSError:
        pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
