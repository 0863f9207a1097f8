"""Load a page in headless Chromium over the DevTools protocol (``--remote-debugging-pipe``,
no extra packages): collect console errors, uncaught exceptions and failed loads, and save a
screenshot of the full page width. Exit 0 when clean, 2 on console errors, 1 on failure.

usage: python scripts/check_report_chromium.py reports/index.html shot.png [--width 1400 --height 4000]
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


class Pipe:
    def __init__(self, browser: str, profile: str):
        cmd_r, self.cmd_w = os.pipe()
        self.res_r, res_w = os.pipe()

        def fds():  # Chromium reads commands on fd 3 and writes replies on fd 4
            a, b = os.dup(cmd_r), os.dup(res_w)  # the pipes may already sit on 3 or 4
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [browser, "--headless", "--no-sandbox", "--disable-gpu", "--remote-debugging-pipe",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--no-first-run", "--disable-extensions", "--hide-scrollbars",
             f"--user-data-dir={profile}", "about:blank"],
            preexec_fn=fds, close_fds=False, stdout=subprocess.DEVNULL,
            stderr=open(os.environ.get("CHROMIUM_LOG", os.devnull), "w"))
        os.close(cmd_r)
        os.close(res_w)
        self.buf = b""
        self.next_id = 0
        self.events: list[dict] = []

    def send(self, method, params=None, session=None):
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.cmd_w, json.dumps(msg).encode() + b"\0")
        return self.next_id

    def _read_one(self, deadline):
        import select

        while b"\0" not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no reply from chromium")
            r, _, _ = select.select([self.res_r], [], [], left)
            if r:
                chunk = os.read(self.res_r, 1 << 20)
                if not chunk:
                    raise RuntimeError("chromium closed the pipe")
                self.buf += chunk
        msg, self.buf = self.buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method, params=None, session=None, timeout=30.0):
        mid = self.send(method, params, session)
        deadline = time.monotonic() + timeout
        while True:
            m = self._read_one(deadline)
            if m.get("id") == mid:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            self.events.append(m)

    def wait_event(self, name, timeout=30.0):
        for i, e in enumerate(self.events):
            if e.get("method") == name:
                return self.events.pop(i)
        deadline = time.monotonic() + timeout
        while True:
            m = self._read_one(deadline)
            if m.get("method") == name:
                return m
            self.events.append(m)

    def drain(self, seconds):
        deadline = time.monotonic() + seconds
        try:
            while True:
                self.events.append(self._read_one(deadline))
        except TimeoutError:
            pass

    def close(self):
        try:
            self.send("Browser.close")
            self.proc.wait(timeout=10)
        except Exception:
            self.proc.kill()
            self.proc.wait()


def problems(events) -> list[str]:
    out = []
    for e in events:
        m, p = e.get("method"), e.get("params", {})
        if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.append("console." + p["type"] + ": " + " ".join(
                str(a.get("value", a.get("description", ""))) for a in p.get("args", [])))
        elif m == "Runtime.exceptionThrown":
            out.append("exception: " + p.get("exceptionDetails", {}).get("text", ""))
        elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            en = p["entry"]
            out.append(f"log {en.get('source')}: {en.get('text')} {en.get('url', '')}")
        elif m == "Network.loadingFailed" and not p.get("canceled"):
            out.append(f"load failed: {p.get('errorText')}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("page")
    ap.add_argument("screenshot")
    ap.add_argument("--width", type=int, default=1400)
    ap.add_argument("--height", type=int, default=4000)
    a = ap.parse_args(argv)
    browser = next((shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome")
                    if shutil.which(b)), None)
    if not browser:
        print("chromium not found (apt-get install chromium)", file=sys.stderr)
        return 3
    url = Path(a.page).resolve().as_uri()
    with tempfile.TemporaryDirectory() as profile:
        cdp = Pipe(browser, profile)
        try:
            tid = cdp.call("Target.createTarget", {"url": "about:blank"})["targetId"]
            sid = cdp.call("Target.attachToTarget", {"targetId": tid, "flatten": True})["sessionId"]
            for dom in ("Page", "Runtime", "Log", "Network"):
                cdp.call(f"{dom}.enable", session=sid)
            cdp.call("Emulation.setDeviceMetricsOverride", {"width": a.width, "height": a.height,
                                                            "deviceScaleFactor": 1,
                                                            "mobile": False}, session=sid)
            cdp.call("Page.navigate", {"url": url}, session=sid)
            cdp.wait_event("Page.loadEventFired", timeout=60)
            cdp.drain(0.5)
            shot = cdp.call("Page.captureScreenshot", {"format": "png"}, session=sid)
            Path(a.screenshot).write_bytes(base64.b64decode(shot["data"]))
            h = cdp.call("Runtime.evaluate", {"expression": "document.body.scrollHeight + ' ' + "
                                              "document.images.length + ' ' + Array.from("
                                              "document.images).filter(i => !i.complete || "
                                              "i.naturalWidth === 0).length",
                                              "returnByValue": True}, session=sid)
            height, n_img, n_broken = (int(x) for x in h["result"]["value"].split())
        finally:
            cdp.close()
    errs = problems(cdp.events)
    if n_broken:
        errs.append(f"{n_broken} of {n_img} images not rendered")
    print(f"page height {height} px, {n_img} images, {n_broken} broken; screenshot {a.screenshot}")
    if errs:
        print("console errors:\n  " + "\n  ".join(errs), file=sys.stderr)
        return 2
    print("ok: no console errors")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
