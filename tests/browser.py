"""Load a page in headless Chromium and report what a user would see.

The DevTools protocol runs over ``--remote-debugging-pipe`` (file descriptors 3 and 4 of the
browser, NUL-separated JSON messages), so no websocket client and no port are needed. The page is
loaded, console errors and uncaught exceptions are collected, every ``<img>`` is measured as laid
out, and a full-page screenshot is taken.
"""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["chromium_path", "PageReport", "load_page"]

_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
          "--disable-background-networking", "--disable-component-update", "--disable-sync",
          "--disable-dev-shm-usage", "--remote-debugging-pipe"]

_IMAGES_JS = """JSON.stringify(Array.from(document.images).map(function (im) {
  var r = im.getBoundingClientRect(), cs = getComputedStyle(im), fig = im.closest('figure');
  return {id: fig ? fig.id : '', complete: im.complete, naturalWidth: im.naturalWidth,
          naturalHeight: im.naturalHeight, width: r.width, height: r.height,
          top: r.top + window.scrollY, left: r.left, display: cs.display, visibility: cs.visibility,
          opacity: parseFloat(cs.opacity)};
}))"""


def chromium_path() -> str | None:
    """The Chromium executable (Debian's ``chromium`` package), or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


@dataclass
class PageReport:
    """What the page showed: console errors, images as laid out, the document size [CSS px]."""

    errors: list[str] = field(default_factory=list)
    images: list[dict[str, Any]] = field(default_factory=list)
    width: float = 0.0
    height: float = 0.0
    title: str = ""


class _Pipe:
    def __init__(self, proc: subprocess.Popen, w: int, r: int) -> None:
        self.proc, self.w, self.r = proc, w, r
        self.buf = b""
        self.next_id = 0
        self.events: list[dict[str, Any]] = []

    def send(self, method: str, params: dict | None = None, session: str | None = None) -> int:
        self.next_id += 1
        msg: dict[str, Any] = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.w, json.dumps(msg).encode() + b"\0")
        return self.next_id

    def _read_one(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no answer from chromium")
            ready, _, _ = select.select([self.r], [], [], left)
            if ready:
                chunk = os.read(self.r, 1 << 20)
                if not chunk:
                    raise RuntimeError(f"chromium closed the pipe (exit {self.proc.poll()})")
                self.buf += chunk
        raw, self.buf = self.buf.split(b"\0", 1)
        return json.loads(raw)

    def call(self, method: str, params: dict | None = None, session: str | None = None,
             timeout: float = 30.0) -> dict[str, Any]:
        i = self.send(method, params, session)
        deadline = time.monotonic() + timeout
        while True:
            msg = self._read_one(deadline)
            if msg.get("id") == i:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def wait_event(self, method: str, timeout: float = 30.0) -> dict[str, Any]:
        for k, ev in enumerate(self.events):
            if ev.get("method") == method:
                return self.events.pop(k)
        deadline = time.monotonic() + timeout
        while True:
            msg = self._read_one(deadline)
            if msg.get("method") == method:
                return msg
            self.events.append(msg)


def _errors(events: list[dict[str, Any]]) -> list[str]:
    out = []
    for ev in events:
        m, p = ev.get("method"), ev.get("params", {})
        if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.append("console." + p["type"] + ": " + " ".join(str(a.get("value", a.get("description", "")))
                                                               for a in p.get("args", [])))
        elif m == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            out.append("exception: " + str(d.get("exception", {}).get("description", d.get("text", ""))))
        elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            e = p["entry"]
            out.append(f"log ({e.get('source')}): {e.get('text')} {e.get('url', '')}".rstrip())
    return out


def load_page(path: str | Path, screenshot: str | Path, *, width: int = 1200, timeout: float = 60.0) -> PageReport:
    """Open ``path`` (a local HTML file) in headless Chromium, wait for the load event, measure it
    and write a full-page PNG screenshot to ``screenshot``.

    Raises
    ------
    RuntimeError
        Chromium missing, crashed, or did not answer within ``timeout`` seconds.
    """
    exe = chromium_path()
    if exe is None:
        raise RuntimeError("chromium is not installed (Debian: apt-get install chromium)")
    url = Path(path).resolve().as_uri()
    import fcntl

    to_child_r, to_child_w = os.pipe()
    from_child_r, from_child_w = os.pipe()
    # above 10, so that placing them on 3 and 4 in the child cannot overwrite one with the other
    hi_r, hi_w = fcntl.fcntl(to_child_r, fcntl.F_DUPFD, 10), fcntl.fcntl(from_child_w, fcntl.F_DUPFD, 10)
    os.close(to_child_r)
    os.close(from_child_w)

    def fds() -> None:  # the browser reads commands on fd 3 and writes answers on fd 4
        os.dup2(hi_r, 3)
        os.dup2(hi_w, 4)

    with tempfile.TemporaryDirectory(prefix="dualdob-chromium-") as profile:
        proc = subprocess.Popen([exe, *_FLAGS, f"--user-data-dir={profile}", f"--window-size={width},900",
                                 "about:blank"], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, preexec_fn=fds, pass_fds=(3, 4))
        os.close(hi_r)
        os.close(hi_w)
        pipe = _Pipe(proc, to_child_w, from_child_r)
        try:
            tid = pipe.call("Target.createTarget", {"url": "about:blank"}, timeout=timeout)["targetId"]
            sid = pipe.call("Target.attachToTarget", {"targetId": tid, "flatten": True})["sessionId"]
            for dom in ("Page", "Runtime", "Log"):
                pipe.call(f"{dom}.enable", session=sid)
            pipe.call("Emulation.setDeviceMetricsOverride", {"width": width, "height": 900, "deviceScaleFactor": 1,
                                                             "mobile": False}, session=sid)
            nav = pipe.call("Page.navigate", {"url": url}, session=sid, timeout=timeout)
            if nav.get("errorText"):
                raise RuntimeError(f"navigation failed: {nav['errorText']}")
            pipe.wait_event("Page.loadEventFired", timeout=timeout)
            ev = pipe.call("Runtime.evaluate", {"expression": _IMAGES_JS, "returnByValue": True}, session=sid)
            images = json.loads(ev["result"]["value"])
            title = pipe.call("Runtime.evaluate", {"expression": "document.title", "returnByValue": True},
                              session=sid)["result"]["value"]
            metrics = pipe.call("Page.getLayoutMetrics", session=sid)
            size = metrics.get("cssContentSize") or metrics["contentSize"]
            shot = pipe.call("Page.captureScreenshot", {
                "format": "png", "captureBeyondViewport": True,
                "clip": {"x": 0, "y": 0, "width": size["width"], "height": size["height"], "scale": 1}},
                session=sid, timeout=timeout)
            Path(screenshot).write_bytes(base64.b64decode(shot["data"]))
            errors = _errors(pipe.events)
            try:
                pipe.call("Browser.close", timeout=5)
            except (RuntimeError, TimeoutError):
                pass
        finally:
            os.close(to_child_w)
            os.close(from_child_r)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    return PageReport(errors=errors, images=images, width=float(size["width"]), height=float(size["height"]),
                      title=title)
