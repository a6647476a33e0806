"""Open report.html in a real headless Chromium: it must load with no console error, every
image must load, and the review must work as an analyst uses it (clicks, keys, export, reload).
Talks W3C WebDriver to chromedriver over plain HTTP (no selenium)."""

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
    def __init__(self, driver, chromium, profile, downloads=None):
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
        options = {"binary": chromium, "args": args}
        if downloads is not None:
            options["prefs"] = {"download.default_directory": str(downloads),
                                "download.prompt_for_download": False}
        caps = {"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": options,
            "goog:loggingPrefs": {"browser": "ALL"},
        }}}
        self.session = self._call("POST", "/session", caps)["value"]["sessionId"]
        if downloads is not None:
            self.cmd("POST", "/goog/cdp/execute", {"cmd": "Browser.setDownloadBehavior", "params": {
                "behavior": "allow", "downloadPath": str(downloads)}})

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

    def js(self, script, *args):
        return self.cmd("POST", "/execute/sync", {"script": script, "args": list(args)})

    def find(self, css):
        found = self.cmd("POST", "/element", {"using": "css selector", "value": css})
        return next(iter(found.values()))

    def click(self, css):
        self.cmd("POST", f"/element/{self.find(css)}/click", {})

    def keys(self, css, text):
        self.cmd("POST", f"/element/{self.find(css)}/value", {"text": text})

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
    (tmp_path / "downloads").mkdir()
    wd = WebDriver(driver, chromium, tmp_path / "profile", downloads=tmp_path / "downloads")
    yield wd
    wd.close()


def _wait_for(path, timeout=20.0):
    deadline = time.monotonic() + timeout
    while not (path.is_file() and path.stat().st_size > 0):
        if time.monotonic() > deadline:
            pytest.fail(f"{path.name} was not downloaded within {timeout:g} s")
        time.sleep(0.1)
    time.sleep(0.2)  # Chromium renames the finished download into place
    return path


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
    assert scripts == 2  # the report's own: its data and its review code
    assert browser.js("return window.icemapReview.state().run.source;") == \
        "<script>alert(1)</script>.mp4"
    assert browser.console_errors() == []


def _status(browser, key):
    return browser.js("var e = document.querySelector('[data-rv=\"' + arguments[0] + '\"]');"
                      "return [e.classList.contains('rv-accepted'),"
                      " e.classList.contains('rv-rejected'), e.querySelector('select').value];",
                      key)


def test_review_round_trip_in_the_browser(tmp_path, browser, fast_features):
    from click.testing import CliRunner

    from icemap.cli.main import cli

    out = make_out(tmp_path / "out", nav="geographic")
    page = build_report(out)
    browser.open(page.resolve().as_uri())
    assert browser.js("return document.getElementById('rv-bar').hidden;") is False
    # accept two anomalies with the mouse, reject one with the keyboard, label one
    browser.click('#tile-1 .rv-ctl .acc')
    browser.click('#tile-2 .rv-ctl .acc')
    browser.keys('#tile-3', "x")           # focus it and reject it with x
    browser.keys('#tile-1', "1")           # class 1 = animal, by key
    browser.keys('#tile-2 .rv-ctl input', "crack\ue007")  # a note, Enter leaves the field
    assert _status(browser, "a:1") == [True, False, "animal"]
    assert _status(browser, "a:2") == [True, False, ""]
    assert _status(browser, "a:3") == [False, True, ""]
    # the filter hides what does not match
    browser.js("var s = document.getElementById('rv-status'); s.value = 'rejected';"
               "s.dispatchEvent(new Event('change'));")
    shown = browser.js("return Array.from(document.querySelectorAll('.rv:not(.filtered)'))"
                       ".map(e => e.dataset.rv);")
    assert shown == ["a:3"]
    # export both files and read them as the tools that use them would
    browser.click("#rv-export-json")
    doc = json.loads(_wait_for(tmp_path / "downloads" / "out_decisions.json").read_text())
    by_key = {d["key"]: d for d in doc["decisions"]}
    assert doc["format"] == "icemap-review"
    assert {k: d["status"] for k, d in by_key.items()} == {
        "a:1": "accepted", "a:2": "accepted", "a:3": "rejected"}
    assert by_key["a:1"]["class"] == "animal" and by_key["a:2"]["note"] == "crack"
    browser.click("#rv-export-csv")
    csv_path = _wait_for(tmp_path / "downloads" / "out_reviewed.csv")
    import pandas as pd

    rows = pd.read_csv(csv_path, comment="#", header=None)
    det = pd.read_csv(out / "detections.csv")
    assert set(rows[0]) == {1, 2}  # accepted anomalies only, their id as track id
    assert sorted(rows[2][rows[0] == 1]) == sorted(det.loc[det["anomaly_id"] == 1, "frame"]
                                                   .unique())
    assert set(rows[9][rows[0] == 1]) == {"animal"}
    # a reload keeps the decisions (localStorage under the run's key)
    browser.cmd("POST", "/refresh", {})
    assert _status(browser, "a:1") == [True, False, "animal"]
    assert _status(browser, "a:3") == [False, True, ""]
    assert browser.console_errors() == []
    # read back: icemap report --review shows the precision of each method
    result = CliRunner().invoke(cli, ["report", str(out), "--review",
                                      str(tmp_path / "downloads" / "out_decisions.json")])
    assert result.exit_code == 0, result.output
    # points found anomalies 1 and 2 (both accepted); the hue methods 1 (accepted), 3 (rejected)
    assert "points" in result.output and "accepted 2, rejected 0: precision 100.0 %" in \
        result.output
    assert "accepted 1, rejected 1: precision 50.0 %" in result.output
    html = page.read_text(encoding="utf-8")
    table = html[html.index('id="review-precision"'):]
    table = table[:table.index("</table>")]
    assert "100.0 %" in table and "50.0 %" in table
    # and the accepted anomalies are a truth icemap evaluate reads
    result = CliRunner().invoke(cli, ["evaluate", str(out), "--truth", str(csv_path)])
    assert result.exit_code == 0, result.output
    ev = json.loads((out / "evaluation.json").read_text())
    assert ev["methods"]["points"]["anomalies"]["detected"] == 2


def test_decisions_carry_over_to_a_reanalysed_run(tmp_path, browser, fast_features):
    import pandas as pd

    first = make_out(tmp_path / "a" / "out", nav="geographic")
    browser.open(build_report(first).resolve().as_uri())
    browser.click('#tile-2 .rv-ctl .acc')
    browser.keys('#tile-2', "3")  # crack
    browser.click('#tile-3 .rv-ctl .rej')
    # the same video analysed again: the anomalies come out numbered the other way round
    second = make_out(tmp_path / "b" / "out", nav="geographic")
    new_id = {1: 3, 2: 1, 3: 2}
    for name in ("anomalies.csv", "detections.csv"):
        t = pd.read_csv(second / name)
        t["anomaly_id"] = t["anomaly_id"].map(new_id)
        t.sort_values(["anomaly_id"] if name == "anomalies.csv" else ["frame"]).to_csv(
            second / name, index=False)
    run = json.loads((second / "run.json").read_text())
    run["command"] += " --again"
    (second / "run.json").write_text(json.dumps(run))
    browser.open(build_report(second).resolve().as_uri())
    assert _status(browser, "a:1") == [True, False, "crack"]   # was anomaly 2
    assert _status(browser, "a:2") == [False, True, ""]        # was anomaly 3
    assert _status(browser, "a:3") == [False, False, ""]       # was 1: never decided
    note = browser.js("return document.getElementById('rv-note').textContent;")
    assert "carried over" in note
    assert browser.console_errors() == []


def test_interactive_map_selects_tiles_and_zooms(tmp_path, browser, fast_features):
    out = make_out(tmp_path / "out", nav="geographic")
    browser.open(build_report(out).resolve().as_uri())
    before = browser.js("return document.getElementById('map-svg').getAttribute('viewBox');")
    browser.click("#map-in")
    after = browser.js("return document.getElementById('map-svg').getAttribute('viewBox');")
    assert float(after.split()[2]) < float(before.split()[2])
    browser.js("document.querySelector('#map-svg .an[data-key=\"a:2\"] circle')"
               ".dispatchEvent(new MouseEvent('click', {bubbles: true}));")
    assert browser.js("return document.getElementById('tile-2').classList.contains('current');")
    # markers keep their size on screen: the radius shrinks in metres as the map zooms in
    r = browser.js("return +document.querySelector('#map-svg .an circle').getAttribute('r');")
    assert r > 0
    # the labels shown never cover each other
    boxes = browser.js("return Array.from(document.querySelectorAll('#map-svg .an text'))"
                       ".filter(t => t.style.display !== 'none').map(t => {"
                       "const b = t.getBoundingClientRect(); return [b.left, b.top, b.right,"
                       " b.bottom];});")
    assert boxes
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert a[2] <= b[0] or a[0] >= b[2] or a[3] <= b[1] or a[1] >= b[3], (a, b)
    assert browser.console_errors() == []


def test_map_labels_at_one_place_do_not_cover_each_other(tmp_path, browser, fast_features):
    import pandas as pd

    out = make_out(tmp_path / "out", nav="geographic")
    an = pd.read_csv(out / "anomalies.csv")
    an.loc[an["anomaly_id"] == 2, ["world_x", "world_y"]] = \
        an.loc[an["anomaly_id"] == 1, ["world_x", "world_y"]].to_numpy()
    an.to_csv(out / "anomalies.csv", index=False)
    browser.open(build_report(out).resolve().as_uri())
    shown = browser.js("return Array.from(document.querySelectorAll('#map-svg .an text'))"
                       ".filter(t => t.style.display !== 'none').map(t => t.textContent);")
    assert sorted(shown) == ["1", "3"]  # 2 sits under 1: its label waits for a closer zoom
    assert browser.console_errors() == []
