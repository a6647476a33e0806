"""Open report.html in a real headless Chromium: it must load with no console error and every
image must load.  Talks W3C WebDriver to chromedriver over plain HTTP (no selenium)."""

import json
import shutil
import socket
import subprocess
import time
import urllib.error
import urllib.request

import pytest
from conftest import make_out

from icemap.report import build_report

pytestmark = [pytest.mark.chromium, pytest.mark.slow]

_IMAGES = """return Array.from(document.images).map(
    i => ({src: i.getAttribute('src'), complete: i.complete, width: i.naturalWidth}));"""


def _browser():
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("chromium not installed: apt-get install chromium chromium-driver")
    driver = shutil.which("chromedriver")
    if driver is None:
        pytest.skip("chromedriver not installed: apt-get install chromium-driver")
    return chromium, driver


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class WebDriver:
    def __init__(self, driver, chromium, profile):
        self.port = _free_port()
        self.proc = subprocess.Popen([driver, f"--port={self.port}"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.base = f"http://127.0.0.1:{self.port}"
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
        args = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run", f"--user-data-dir={profile}"]
        caps = {"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": chromium, "args": args},
            "goog:loggingPrefs": {"browser": "ALL"},
        }}}
        self.session = self._call("POST", "/session", caps)["value"]["sessionId"]

    def _call(self, method, path, body=None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=120) as resp:
            return json.loads(resp.read() or b"{}")

    def cmd(self, method, path, body=None):
        return self._call(method, f"/session/{self.session}{path}", body)["value"]

    def open(self, url):
        self.cmd("POST", "/url", {"url": url})  # returns after the load event

    def images(self):
        return self.cmd("POST", "/execute/sync", {"script": _IMAGES, "args": []})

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


@pytest.fixture
def browser(tmp_path):
    chromium, driver = _browser()
    wd = WebDriver(driver, chromium, tmp_path / "profile")
    yield wd
    wd.close()


def test_report_loads_without_errors_and_every_image_loads(tmp_path, browser, fast_features):
    out = make_out(tmp_path / "out", nav="geographic")
    page = build_report(out)
    browser.open(page.resolve().as_uri())
    images = browser.images()
    assert len(images) >= 10  # maps, series, gallery pairs, anomaly chips
    broken = [i["src"] for i in images if not (i["complete"] and i["width"] > 0)]
    assert broken == []
    assert browser.console_errors() == []


def test_the_check_sees_a_broken_image(tmp_path, browser):
    # The harness must fail on what it is meant to catch, or the test above proves nothing.
    page = tmp_path / "broken.html"
    page.write_text("<!DOCTYPE html><title>x</title><img src='missing.png'>", encoding="utf-8")
    browser.open(page.as_uri())
    assert [i["width"] for i in browser.images()] == [0]
    errors = browser.console_errors()
    assert errors and "missing.png" in errors[0]["message"]


def test_hostile_file_name_stays_text_in_the_browser(tmp_path, browser, fast_features):
    out = make_out(tmp_path / "out", nav="local", source_name="<script>alert(1)</script>.mp4",
                   write_source=False)
    page = build_report(out)
    browser.open(page.resolve().as_uri())
    text = browser.cmd("POST", "/execute/sync",
                       {"script": "return document.body.innerText;", "args": []})
    scripts = browser.cmd("POST", "/execute/sync",
                          {"script": "return document.scripts.length;", "args": []})
    assert "<script>alert(1)</script>.mp4" in text
    assert scripts == 0
    assert browser.console_errors() == []
