"""report.html in headless Chromium: no console error, no request, every figure drawn.

Chromium is driven through the DevTools protocol over ``--remote-debugging-pipe``
(file descriptors 3 and 4, NUL-separated JSON), so the test needs nothing but
the standard library and Debian's ``chromium``. Without chromium it is skipped
with the reason, unless ``EVSIM_REQUIRE_ALL_TESTS`` is set (CI), where it fails.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest

from evsim.output.report import render_report

pytestmark = [pytest.mark.browser, pytest.mark.slow]

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--disable-default-apps",
    "--disable-dev-shm-usage",
    "--no-first-run",
    "--no-default-browser-check",
    "--hide-scrollbars",
    "--remote-debugging-pipe",
)


# fds given as argv[1:3] -> 3 and 4 (via copies >= 10, so neither clobbers the other), then exec
_TRAMPOLINE = (
    "import fcntl, os, sys\n"
    "a, b = (fcntl.fcntl(int(x), fcntl.F_DUPFD, 10) for x in sys.argv[1:3])\n"
    "os.dup2(a, 3); os.dup2(b, 4); os.close(a); os.close(b)\n"
    "os.execv(sys.argv[3], sys.argv[3:])\n"
)


def chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser"):
        p = shutil.which(name)
        if p:
            return p
    return None


class Chromium:
    """A headless Chromium and one page, over the DevTools pipe."""

    def __init__(self, exe: str, timeout_s: float = 30.0) -> None:
        self.timeout_s = timeout_s
        self.profile = tempfile.mkdtemp(prefix="evsim-chromium-")
        r_to_chrome, self._w = os.pipe()  # chrome reads commands on fd 3
        self._r, w_from_chrome = os.pipe()  # and writes replies on fd 4
        # chromium wants the pipe on fds 3 and 4: a two-line Python trampoline puts it there
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-c",
                _TRAMPOLINE,
                str(r_to_chrome),
                str(w_from_chrome),
                exe,
                *CHROMIUM_FLAGS,
                f"--user-data-dir={self.profile}",
                "about:blank",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            pass_fds=(r_to_chrome, w_from_chrome),
        )
        os.close(r_to_chrome)
        os.close(w_from_chrome)
        self._buf = b""
        self._id = 0
        self.events: list[dict[str, Any]] = []
        self.session: str | None = None

    # -- protocol
    def send(self, method: str, params: dict[str, Any] | None = None, session: bool = True) -> Any:
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params or {}}
        if session and self.session is not None:
            msg["sessionId"] = self.session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        while True:
            m = self._read()
            if m.get("id") == self._id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            self.events.append(m)

    def _read(self) -> dict[str, Any]:
        deadline = time.monotonic() + self.timeout_s
        while b"\0" not in self._buf:
            if time.monotonic() > deadline:
                raise TimeoutError("no reply from chromium")
            chunk = os.read(self._r, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed the pipe")
            self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        return json.loads(raw)

    def wait_event(self, method: str) -> dict[str, Any]:
        for e in self.events:
            if e.get("method") == method:
                return e
        while True:
            m = self._read()
            self.events.append(m)
            if m.get("method") == method:
                return m

    # -- a page
    def open(self, url: str) -> None:
        target = self.send("Target.createTarget", {"url": "about:blank"}, session=False)
        att = self.send(
            "Target.attachToTarget",
            {"targetId": target["targetId"], "flatten": True},
            session=False,
        )
        self.session = att["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.send(f"{domain}.enable")
        self.send(
            "Emulation.setDeviceMetricsOverride",
            {"width": 1200, "height": 900, "deviceScaleFactor": 1, "mobile": False},
        )
        self.events.clear()
        self.send("Page.navigate", {"url": url})
        self.wait_event("Page.loadEventFired")
        self.send("Runtime.evaluate", {"expression": "1", "returnByValue": True})  # flush events

    def evaluate(self, js: str) -> Any:
        r = self.send("Runtime.evaluate", {"expression": js, "returnByValue": True})
        if "exceptionDetails" in r:
            raise RuntimeError(f"evaluate failed: {r['exceptionDetails']}")
        return r["result"].get("value")

    def screenshot(self, path: Path) -> None:
        m = self.send("Page.getLayoutMetrics")
        size = m.get("cssContentSize") or m["contentSize"]
        data = self.send(
            "Page.captureScreenshot",
            {
                "format": "png",
                "captureBeyondViewport": True,
                "clip": {
                    "x": 0,
                    "y": 0,
                    "width": size["width"],
                    "height": size["height"],
                    "scale": 1,
                },
            },
        )
        path.write_bytes(base64.b64decode(data["data"]))

    def close(self) -> None:
        with contextlib.suppress(RuntimeError, OSError, TimeoutError):
            self.send("Browser.close", session=False)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for fd in (self._r, self._w):
            with contextlib.suppress(OSError):
                os.close(fd)
        shutil.rmtree(self.profile, ignore_errors=True)

    # -- what happened
    def console_errors(self) -> list[str]:
        out = []
        for e in self.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.exceptionThrown":
                out.append(f"exception: {p['exceptionDetails'].get('text')}")
            elif m == "Runtime.consoleAPICalled" and p.get("type") in (
                "error",
                "assert",
                "warning",
            ):
                out.append(f"console.{p['type']}: {p.get('args')}")
            elif m == "Log.entryAdded" and p["entry"]["level"] in ("error", "warning"):
                out.append(
                    f"log {p['entry']['level']}: {p['entry'].get('text')} {p['entry'].get('url', '')}"
                )
        return out

    def requests(self) -> list[str]:
        return [
            e["params"]["request"]["url"]
            for e in self.events
            if e.get("method") == "Network.requestWillBeSent"
        ]


@pytest.fixture(scope="module")
def chromium_exe() -> str:
    exe = chromium_path()
    if exe is None:
        reason = "Debian's chromium is not installed (apt-get install chromium)"
        if os.environ.get("EVSIM_REQUIRE_ALL_TESTS"):
            pytest.fail(f"{reason}; EVSIM_REQUIRE_ALL_TESTS is set")
        pytest.skip(reason)
    return exe


@pytest.fixture(scope="module")
def page(paper_result, chromium_exe, tmp_path_factory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("browser")
    html = out / "report.html"
    render_report(paper_result, html, None)
    browser = Chromium(chromium_exe)
    try:
        browser.open(html.as_uri())
        yield browser, html
    finally:
        browser.close()


def test_no_console_errors(page) -> None:  # type: ignore[no-untyped-def]
    browser, _ = page
    assert browser.console_errors() == []


def test_no_network_request_but_the_file(page) -> None:  # type: ignore[no-untyped-def]
    browser, html = page
    urls = browser.requests()
    assert urls == [html.as_uri()], urls


def test_every_figure_is_drawn(page) -> None:  # type: ignore[no-untyped-def]
    browser, _ = page
    sizes = browser.evaluate(
        "Array.from(document.querySelectorAll('figure')).map(f => {"
        " const s = f.querySelector('svg'); const r = s ? s.getBoundingClientRect() : null;"
        " return [f.id, r ? r.width : 0, r ? r.height : 0]; })"
    )
    assert len(sizes) >= 8, sizes  # map, 4 cycles, SOC, energy, Table III, gear ratio
    for key, w, h in sizes:
        assert w > 300, (key, w, h)
        assert h > 100, (key, w, h)
    # nothing wider than the page: figures scale down with the window
    assert browser.evaluate("document.documentElement.scrollWidth <= window.innerWidth + 1")


def test_table_ii_values_are_on_the_page(page, paper_result) -> None:  # type: ignore[no-untyped-def]
    browser, _ = page
    text = browser.evaluate("document.querySelector('#table2').innerText")
    for o in paper_result.runs:
        s = o.summary()
        for label, km in s["range_km"].items():
            assert f"{km:.2f}" in text, (o.id, label)
        for label, km in (s["reference_range_km"] or {}).items():
            assert f"{km:.2f}" in text, (o.id, label, "paper")
    assert "64.04" in text
    assert "79.89" in text
    # colours of the deviation bands are applied
    classes = browser.evaluate(
        "Array.from(document.querySelectorAll('#table2 td.ok, #table2 td.warn, #table2 td.bad'))"
        ".map(td => getComputedStyle(td).backgroundColor)"
    )
    assert classes
    assert all(c != "rgba(0, 0, 0, 0)" for c in classes)


def test_screenshot(page, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A full-page screenshot renders (kept under EVSIM_SCREENSHOT_DIR for a human to look at)."""
    browser, _ = page
    keep = os.environ.get("EVSIM_SCREENSHOT_DIR")
    path = (Path(keep) if keep else tmp_path) / "report_html.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    browser.screenshot(path)
    assert path.stat().st_size > 50_000
