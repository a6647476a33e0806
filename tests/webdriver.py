"""A small W3C WebDriver client for the browser tests: chromedriver over plain HTTP (no selenium).

Every action waits for the condition it needs (the page's script ready, the element present,
displayed, enabled and scrolled into view) instead of assuming it, and a WebDriver error fails the
test with the driver's own ``error`` and ``message`` and the browser's version, so that a failure
on another Chromium says why at once.
"""

from __future__ import annotations

import functools
import json
import shutil
import socket
import subprocess
import time
import urllib.error
import urllib.request

import pytest

#: How long an action waits for the condition it needs before it fails.
WAIT_S = 10.0

_IMAGES = """return Array.from(document.images).map(
    i => ({src: i.getAttribute('src'), complete: i.complete, width: i.naturalWidth}));"""

_ON_TOP = """var e = arguments[0]; e.scrollIntoView({block: 'center', inline: 'center'});
var r = e.getBoundingClientRect();
if (r.width <= 0 || r.height <= 0) return 'has no size';
var x = r.left + r.width / 2, y = r.top + r.height / 2;
if (x < 0 || y < 0 || x >= innerWidth || y >= innerHeight) return 'is outside the window';
var top = document.elementFromPoint(x, y);
if (top !== e && !e.contains(top)) return 'is covered by ' + (top ? top.outerHTML.slice(0, 80) : 'nothing');
return '';"""


def find_browser() -> tuple[str, str]:
    """The Chromium and chromedriver programs, or skip the test with what to install."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("chromium not installed: apt-get install chromium chromium-driver")
    driver = shutil.which("chromedriver")
    if driver is None:
        pytest.skip("chromedriver not installed: apt-get install chromium-driver")
    return chromium, driver


@functools.cache
def versions() -> str:
    """One line naming the Chromium and chromedriver the browser tests run with (asked once)."""
    found = []
    for name in ("chromium", "chromedriver"):
        program = shutil.which(name)
        if program is None:
            found.append(f"{name} not installed")
            continue
        try:
            out = subprocess.run([program, "--version"], capture_output=True, text=True,
                                 timeout=30).stdout
        except (OSError, subprocess.TimeoutExpired) as exc:
            out = f"{name} ({exc})"
        found.append(" ".join(out.split()[:2]) or name)
    return "; ".join(found)


class WebDriverError(AssertionError):
    """A WebDriver command failed; the message holds the driver's ``error`` and ``message``."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class WebDriver:
    """One headless Chromium session driven through chromedriver."""

    def __init__(self, driver, chromium, profile, downloads=None, *, size=(1280, 900),
                 extra_args=()):
        self.port = _free_port()
        self.proc = subprocess.Popen([driver, f"--port={self.port}"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.base = f"http://127.0.0.1:{self.port}"
        self.browser_version = "unknown"
        deadline = time.monotonic() + 30
        while True:
            try:
                if self._call("GET", "/status")["value"].get("ready"):
                    break
            except (urllib.error.URLError, ConnectionError):
                pass
            if time.monotonic() > deadline:
                self.proc.kill()
                pytest.fail("chromedriver did not start within 30 s")
            time.sleep(0.1)
        # A fixed window size: what is in view does not depend on the browser's default.
        args = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run", f"--window-size={size[0]},{size[1]}",
                f"--user-data-dir={profile}", *extra_args]
        options = {"binary": chromium, "args": args}
        if downloads is not None:
            options["prefs"] = {"download.default_directory": str(downloads),
                                "download.prompt_for_download": False}
        caps = {"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": options,
            "goog:loggingPrefs": {"browser": "ALL"},
        }}}
        try:
            session = self._call("POST", "/session", caps)["value"]
        except BaseException:
            self.proc.kill()
            raise
        self.session = session["sessionId"]
        found = session.get("capabilities", {})
        driver_version = found.get("chrome", {}).get("chromedriverVersion", "?").split()[0]
        self.browser_version = (f"Chromium {found.get('browserVersion', '?')}, "
                                f"ChromeDriver {driver_version}")
        if downloads is not None:
            self.cmd("POST", "/goog/cdp/execute", {"cmd": "Browser.setDownloadBehavior", "params": {
                "behavior": "allow", "downloadPath": str(downloads)}})

    # ------------------------------------------------------------------ protocol
    def _call(self, method, path, body=None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=120) as resp:
                return json.loads(resp.read() or b"{}")
        except urllib.error.HTTPError as exc:
            try:
                value = json.loads(exc.read() or b"{}").get("value", {})
            except ValueError:
                value = {}
            message = str(value.get("message", "")).splitlines()[:1]
            raise WebDriverError(
                f"WebDriver {method} {path.split('/session/')[-1]} -> HTTP {exc.code}: "
                f"{value.get('error', '?')}: {' '.join(message)} "
                f"[{self.browser_version}]") from None

    def cmd(self, method, path, body=None):
        return self._call(method, f"/session/{self.session}{path}", body)["value"]

    # ------------------------------------------------------------------ waiting
    def wait_until(self, condition, what, timeout=WAIT_S):
        """Call ``condition()`` until it returns something true; fail naming ``what``."""
        deadline = time.monotonic() + timeout
        while True:
            value = condition()
            if value:
                return value
            if time.monotonic() > deadline:
                raise AssertionError(f"waited {timeout:g} s for {what} [{self.browser_version}]")
            time.sleep(0.05)

    def open(self, url, *, ready="return document.readyState === 'complete';"):
        """Load ``url`` and wait until ``ready`` (a script returning a boolean) holds."""
        self.cmd("POST", "/url", {"url": url})
        self.wait_until(lambda: self.js(ready), f"the page to be ready ({ready})")

    def js(self, script, *args):
        return self.cmd("POST", "/execute/sync", {"script": script, "args": list(args)})

    def find(self, css):
        """The element ``css`` names, once it is in the page."""
        def look():
            try:
                found = self.cmd("POST", "/element", {"using": "css selector", "value": css})
            except WebDriverError as exc:
                if "no such element" in str(exc):
                    return None
                raise
            return next(iter(found.values()))
        return self.wait_until(look, f"{css} to be in the page")

    def _ready(self, css):
        """``css``'s element once it is displayed, enabled, in view and not covered."""
        element = self.find(css)
        ref = {"element-6066-11e4-a52e-4f735466cecf": element}
        self.wait_until(lambda: self.cmd("GET", f"/element/{element}/displayed"),
                        f"{css} to be displayed")
        self.wait_until(lambda: self.cmd("GET", f"/element/{element}/enabled"),
                        f"{css} to be enabled")
        problem = []

        def in_view():
            problem[:] = [self.js(_ON_TOP, ref)]
            return not problem[0]
        try:
            self.wait_until(in_view, f"{css} to be in view")
        except AssertionError:
            raise AssertionError(f"{css} {problem[0]} [{self.browser_version}]") from None
        return element, ref

    def click(self, css):
        element, _ = self._ready(css)
        self.cmd("POST", f"/element/{element}/click", {})

    def keys(self, css, text):
        """Type ``text`` into ``css``'s element, which must then hold the keyboard focus."""
        element, _ = self._ready(css)
        self.cmd("POST", f"/element/{element}/value", {"text": text})

    def focused(self, css):
        """Whether ``css``'s element has the keyboard focus."""
        return self.js("return document.activeElement === document.querySelector(arguments[0]);",
                       css)

    def images(self):
        return self.js(_IMAGES)

    def console_errors(self):
        logs = self.cmd("POST", "/se/log", {"type": "browser"})
        return [e for e in logs if e.get("level") == "SEVERE"]

    def close(self):
        try:
            self._call("DELETE", f"/session/{self.session}")
        finally:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
