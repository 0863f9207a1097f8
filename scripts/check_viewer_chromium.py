"""Drive the sweep viewer in headless Chromium over the DevTools protocol (the pipe of
scripts/check_report_chromium.py), opened from file:// as a user would, and check it:

1. the page opens and draws its first sweep within --max-open-ms (time from navigation
   start; the best of up to 3 navigations, all reported). The limit holds where a blank
   local page opens within 0.25 s (measured first, the same way); on a machine that is
   slower right now it is scaled by that slowness (``limit_ms``, ``blank_ms``);
2. choosing another sweep (the cursor mid-sweep) changes the coil canvas and the video frame;
3. arrow keys step the cursor one sample each (shift: 10) and change the coil canvas and the
   video frame;
4. space plays at the chosen speed and space again pauses;
5. the status filter "rejected" brings up a rejected sweep, whose banner shows its reason;
6. no console error, uncaught exception or failed load meanwhile.

Prints one JSON object with the figures; exit 0 when every check passes, 2 when one fails,
3 without a browser.

usage: python scripts/check_viewer_chromium.py reports/viewer/<speaker>/index.html
           [--screenshot shot.png] [--max-open-ms 2000]
"""

from __future__ import annotations

import argparse
import base64
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from check_report_chromium import Pipe, problems  # noqa: E402

#: A blank local page opens within this on an idle machine (0.1-0.2 s measured); the opening
#: limit is scaled by the blank page's time when the machine is slower than that right now.
BLANK_BUDGET_MS = 250.0
#: A canvas's fingerprint: the mean of each channel over a 24 x 24 grid of blocks.
FINGERPRINT_JS = """(function (id) {
  var c = document.getElementById(id), g = c.getContext('2d');
  var d = g.getImageData(0, 0, c.width, c.height).data, N = 24, out = new Array(N * N * 3).fill(0),
      cnt = new Array(N * N).fill(0);
  for (var y = 0; y < c.height; y++) for (var x = 0; x < c.width; x++) {
    var b = Math.floor(y * N / c.height) * N + Math.floor(x * N / c.width), k = (y * c.width + x) * 4;
    out[3 * b] += d[k]; out[3 * b + 1] += d[k + 1]; out[3 * b + 2] += d[k + 2]; cnt[b]++;
  }
  return out.map(function (v, i) { return v / cnt[Math.floor(i / 3)]; });
})"""


def find_browser():
    return next((shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome")
                 if shutil.which(b)), None)


class Page:
    def __init__(self, cdp: Pipe, sid: str):
        self.cdp, self.sid = cdp, sid

    def eval(self, expr: str):
        r = self.cdp.call("Runtime.evaluate", {"expression": expr, "returnByValue": True,
                                               "awaitPromise": True}, session=self.sid)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expr[:80]}: {r['exceptionDetails'].get('text')} "
                               f"{r['exceptionDetails'].get('exception', {}).get('description', '')}")
        return r["result"].get("value")

    def state(self) -> dict:
        return self.eval("window.MassyViewer ? MassyViewer.state() : null") or {}

    def wait(self, cond_js: str, timeout: float = 10.0) -> float:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if self.eval(cond_js):
                return time.monotonic() - t0
            time.sleep(0.02)
        raise TimeoutError(f"not true after {timeout} s: {cond_js}")

    def fingerprint(self, canvas_id: str) -> list[float]:
        return self.eval(f"{FINGERPRINT_JS}({json.dumps(canvas_id)})")

    def key(self, key: str, code: str, vk: int, shift: bool = False, times: int = 1):
        for _ in range(times):
            for typ in ("rawKeyDown", "keyUp"):
                self.cdp.call("Input.dispatchKeyEvent", {
                    "type": typ, "key": key, "code": code, "windowsVirtualKeyCode": vk,
                    "nativeVirtualKeyCode": vk, "modifiers": 8 if shift else 0}, session=self.sid)

    def choose(self, select_id: str, value: str):
        self.eval(f"(function () {{ var s = document.getElementById({json.dumps(select_id)});"
                  f" s.value = {json.dumps(value)}; s.dispatchEvent(new Event('change')); }})()")


def diff(a, b) -> float:
    """Mean absolute difference of two fingerprints (grey levels)."""
    return sum(abs(x - y) for x, y in zip(a, b)) / max(1, len(a))


def run_checks(page_path: str, screenshot: str | None = None, max_open_ms: float = 2000.0,
               width: int = 1440, height: int = 1000, open_runs: int = 3) -> dict:
    browser = find_browser()
    if not browser:
        raise FileNotFoundError("chromium not found (apt-get install chromium)")
    url = Path(page_path).resolve().as_uri()
    res: dict = {"url": url, "checks": {}}
    ck = res["checks"]
    with tempfile.TemporaryDirectory() as profile:
        cdp = Pipe(browser, profile)
        try:
            tid = cdp.call("Target.createTarget", {"url": "about:blank"})["targetId"]
            sid = cdp.call("Target.attachToTarget", {"targetId": tid, "flatten": True})["sessionId"]
            for dom in ("Page", "Runtime", "Log", "Network"):
                cdp.call(f"{dom}.enable", session=sid)
            cdp.call("Emulation.setDeviceMetricsOverride", {"width": width, "height": height,
                                                            "deviceScaleFactor": 1,
                                                            "mobile": False}, session=sid)
            p = Page(cdp, sid)
            # the machine's pace right now: a blank local page opened the same way (best of 3)
            blank = Path(profile) / "blank.html"
            blank.write_text("<!DOCTYPE html><title>blank</title><script>window.T = "
                             "performance.now();</script>")
            res["blank_attempts_ms"] = []
            for _ in range(3):
                cdp.call("Page.navigate", {"url": blank.as_uri()}, session=sid)
                p.wait("typeof window.T === 'number'")
                res["blank_attempts_ms"].append(round(float(p.eval("window.T")), 1))
            res["blank_ms"] = min(res["blank_attempts_ms"])
            # the limit holds where a blank page opens within BLANK_BUDGET_MS; a busier
            # machine gets it scaled by its own slowness, measured here
            limit = max_open_ms * max(1.0, res["blank_ms"] / BLANK_BUDGET_MS)
            res["limit_ms"] = round(limit, 1)
            # opening time: the best of up to `open_runs` navigations (a busy machine's
            # scheduler adds its own delays; every attempt is reported)
            res["open_attempts_ms"] = []
            for attempt in range(max(1, open_runs)):
                if attempt:
                    cdp.call("Page.navigate", {"url": "about:blank"}, session=sid)
                    p.wait("location.href === 'about:blank'")
                t0 = time.monotonic()
                cdp.call("Page.navigate", {"url": url}, session=sid)
                p.wait("!!(window.MassyViewer && MassyViewer.state().ready)", timeout=30)
                wall = round(1000 * (time.monotonic() - t0), 1)
                st = p.state()
                ms = round(st["openedMs"], 1)
                res["open_attempts_ms"].append(ms)
                if ms <= min(res["open_attempts_ms"]):
                    res["open_ms"], res["open_wall_ms"] = ms, wall
                    # where the time went: page and script parsed, first sweep's data run
                    res["script_start_ms"] = round(st["startMs"], 1)
                    res["data_received_ms"] = round(st["receivedMs"], 1)
                if res["open_ms"] < limit:
                    break
            res["n_sweeps"] = p.eval("MASSY_VIEWER_INDEX.sweeps.length")
            res["first_sweep"] = st["sweep"]
            ck["opens_in_time"] = res["open_ms"] < limit
            if screenshot:
                shot = cdp.call("Page.captureScreenshot", {"format": "png"}, session=sid)
                Path(screenshot).write_bytes(base64.b64decode(shot["data"]))

            # choose another usable sweep (with video when there is one)
            ok = p.eval("MASSY_VIEWER_INDEX.sweeps.filter(function (e) { return e.status === "
                        "'ok' && e.name !== MassyViewer.state().sweep; }).sort(function (a, b) "
                        "{ return b.video - a.video; }).map(function (e) { return e.name; })")
            n = p.state()["n"]
            p.eval(f"MassyViewer.setIndex({n // 2})")
            before = {c: p.fingerprint(c) for c in ("coils", "video")}
            if ok:
                target = ok[0]
                p.choose("sweep", target)
                p.wait(f"MassyViewer.state().shown === {json.dumps(target)}")
                res["chosen_sweep"] = target
                after = {c: p.fingerprint(c) for c in ("coils", "video")}
                res["choice_coil_change"] = round(diff(before["coils"], after["coils"]), 3)
                res["choice_video_change"] = round(diff(before["video"], after["video"]), 3)
                ck["sweep_choice_changes_coils"] = res["choice_coil_change"] > 0.01
                ck["sweep_choice_changes_video"] = res["choice_video_change"] > 0.01
            # move the cursor: into the middle of the sweep, shift+right, then one right
            st = p.state()
            n = st["n"]
            p.eval(f"MassyViewer.setIndex({max(0, n // 2 - 40)})")
            before = {c: p.fingerprint(c) for c in ("coils", "video")}
            f0 = p.state()["frame"]
            i0 = p.state()["i"]
            p.key("ArrowRight", "ArrowRight", 39, shift=True, times=3)
            p.key("ArrowRight", "ArrowRight", 39)
            st = p.state()
            res["cursor_steps"] = st["i"] - i0
            ck["arrows_step_samples"] = st["i"] - i0 == 31
            p.key("ArrowLeft", "ArrowLeft", 37)
            ck["arrow_left_steps_back"] = p.state()["i"] - i0 == 30
            after = {c: p.fingerprint(c) for c in ("coils", "video")}
            res["coil_change"] = round(diff(before["coils"], after["coils"]), 3)
            res["video_change"] = round(diff(before["video"], after["video"]), 3)
            res["frames"] = [f0, p.state()["frame"]]
            ck["cursor_changes_coils"] = res["coil_change"] > 0.01
            ck["cursor_changes_video"] = res["video_change"] > 0.01 and f0 != p.state()["frame"]
            # space plays (real time), space pauses
            p.eval("MassyViewer.setIndex(0)")
            t_start = p.state()["t"]
            p.key(" ", "Space", 32)
            time.sleep(0.6)
            playing = p.state()["playing"]
            p.key(" ", "Space", 32)
            st = p.state()
            res["played_s"] = round(st["t"] - t_start, 3)
            ck["space_plays_and_pauses"] = playing and not st["playing"] and \
                0.2 < res["played_s"] < 1.5
            # the rejected ones
            n_rej = p.eval("MASSY_VIEWER_INDEX.sweeps.filter(function (e) { return e.status "
                           "=== 'rejected'; }).length")
            res["n_rejected"] = n_rej
            if n_rej:
                p.choose("f-status", "rejected")
                p.wait("(function () { var s = MassyViewer.state(), e = MASSY_VIEWER_INDEX.sweeps"
                       ".filter(function (x) { return x.name === s.sweep; })[0]; return e && "
                       "e.status === 'rejected' && s.banner.indexOf('Rejected') === 0; })()")
                st = p.state()
                reason = p.eval("MASSY_VIEWER_INDEX.sweeps.filter(function (x) { return x.name "
                                f"=== {json.dumps(st['sweep'])}; }})[0].reason")
                res["rejected_sweep"], res["rejected_banner"] = st["sweep"], st["banner"]
                ck["rejected_shows_reason"] = bool(reason) and reason in st["banner"]
            cdp.drain(0.3)
            res["page_errors"] = p.state().get("errors", [])
        finally:
            cdp.close()
    res["console_errors"] = problems(cdp.events)
    ck["no_console_errors"] = not res["console_errors"] and not res.get("page_errors")
    res["pass"] = all(ck.values())
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("page")
    ap.add_argument("--screenshot", default=None)
    ap.add_argument("--max-open-ms", type=float, default=2000.0)
    ap.add_argument("--open-runs", type=int, default=3,
                    help="navigate up to this many times until one opens within --max-open-ms")
    a = ap.parse_args(argv)
    try:
        res = run_checks(a.page, a.screenshot, a.max_open_ms, open_runs=a.open_runs)
    except FileNotFoundError as e:
        print(str(e), file=sys.stderr)
        return 3
    print(json.dumps(res, indent=1))
    return 0 if res["pass"] else 2


if __name__ == "__main__":
    raise SystemExit(main())
