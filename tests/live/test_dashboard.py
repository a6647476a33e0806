"""The live dashboard: /status.json from the start, server-sent events to several browsers, the
operator's marks and reviews; and the page in a headless Chromium while a replay runs."""

from __future__ import annotations

import json
import threading
import time
import urllib.error
import urllib.request

import pandas as pd
import pytest
from conftest import write_video
from webdriver import WebDriver, find_browser

from icemap.config import AnalysisConfig
from icemap.live import LiveOptions, LiveRun
from icemap.live.dashboard import Dashboard, Hub, parse_address

PAPER = AnalysisConfig().with_values(pipeline__methods=("points", "hue-peaks", "hue-threshold"))
STATUS_KEYS = {"frames_received", "frames_analysed", "frames_skipped", "latency_p50_s",
               "latency_p95_s", "anomalies", "model", "source_state"}


def _get(url, timeout=10):
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return r.status, r.read()


def _post(url, body):
    req = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=10) as r:
        return json.loads(r.read())


def test_parse_address():
    assert parse_address(":8765") == ("127.0.0.1", 8765)
    assert parse_address("8765") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:80") == ("0.0.0.0", 80)


def test_status_events_and_operator_controls(tmp_path):
    incoming = tmp_path / "incoming"
    incoming.mkdir()
    out = tmp_path / "out"
    hub = Hub()
    run = LiveRun(str(incoming), out, config=PAPER, publish=hub.publish)
    board = Dashboard(hub, run.status, out, port=0).start()
    try:
        assert board.host == "127.0.0.1"
        status, body = _get(board.url + "status.json")     # before the run even starts
        s = json.loads(body)
        assert status == 200 and STATUS_KEYS <= set(s)
        assert (s["frames_received"], s["model"], s["source_state"]) == (0, "none", "waiting")
        # a browser that reads the first event and goes away costs nothing
        for _ in range(3):
            with urllib.request.urlopen(board.url + "events", timeout=10) as r:
                assert r.readline() == b"event: hello\n"
        hub.publish("row", {"frame": 0, "time_s": 0.0, "skipped": False, "texture_pct": 12.5,
                            "x": 1.0, "y": 2.0})
        assert _wait(lambda: board.latest_row is not None, 5)
        e = _post(board.url + "mark", {"note": "seal, left"})
        assert (e["frame"], e["x"], e["note"]) == (0, 1.0, "seal, left")
        events = pd.read_csv(out / "events.csv")
        assert list(events.columns) == ["utc", "time_s", "frame", "x", "y", "lat", "lon", "note"]
        assert events["note"].tolist() == ["seal, left"]
        hub.publish("anomaly", {"anomaly_id": 3, "method": "points", "first_time_s": 1.0,
                                "last_time_s": 2.0, "best_time_s": 1.5, "best_frame": 15,
                                "best_score": 0.9, "tile": None})
        assert _wait(lambda: board.anomalies, 5)
        tile_id = next(iter(board.anomalies))
        d = _post(board.url + "review", {"id": tile_id, "status": "accepted"})
        assert (d["key"], d["status"], d["frame"]) == ("a:3", "accepted", 15)
        from icemap.report.review import load_decisions

        doc = load_decisions(out / "decisions.json")     # as the report reads a review
        assert doc["decisions"][0]["status"] == "accepted"
        with pytest.raises(urllib.error.HTTPError):
            _post(board.url + "review", {"id": 999, "status": "accepted"})
        assert json.loads(_get(board.url + "status.json")[1])["browsers"] == 0
    finally:
        board.stop()


def _wait(predicate, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def _rows(path):
    """Rows of a CSV another thread writes, 0 until it exists."""
    return len(pd.read_csv(path)) if path.exists() else 0


# ---------------------------------------------------------------------- the page in Chromium
@pytest.mark.slow
@pytest.mark.chromium
def test_dashboard_in_chromium_while_a_stream_runs(tmp_path):
    clip = write_video(tmp_path / "dive.mp4", 80)    # the sponge is in frames 20-34
    out = tmp_path / "out"
    hub = Hub()
    run = LiveRun(str(clip), out, config=PAPER, publish=hub.publish,
                  options=LiveOptions(replay=True, checkpoint_s=1.0, max_wait_s=2.0))
    board = Dashboard(hub, run.status, out, port=0, alert_score=0.3,
                      lead=PAPER.pipeline.lead).start()
    chromium, driver = find_browser()
    # the alert's tone may play without a click first
    browser = WebDriver(driver, chromium, tmp_path / "profile",
                        extra_args=("--autoplay-policy=no-user-gesture-required",))
    try:
        browser.cmd("POST", "/url", {"url": board.url})
        run.start()
        waiter = threading.Thread(target=run.wait)
        waiter.start()
        received = lambda: int(browser.js("return document.getElementById('received')"
                                          ".textContent"))
        assert _wait(lambda: received() > 0, 30)
        first = received()
        assert _wait(lambda: received() > first, 30)            # the counters move
        assert _wait(lambda: browser.js("const i = document.getElementById('frame');"
                                        "return i.complete && i.naturalWidth") == 320, 30)
        assert _wait(lambda: browser.js("return document.getElementById('alert')"
                                        ".className") == "on", 40)   # the sponge
        text = browser.js("return document.getElementById('alert').textContent")
        assert "New anomaly" in text
        assert browser.js("return document.querySelectorAll('#tiles .tile img').length") >= 1
        browser.js("document.getElementById('note').value = 'sponge on the left';"
                   "document.getElementById('markbtn').click();")
        assert _wait(lambda: _rows(out / "events.csv") == 1, 10)
        events = pd.read_csv(out / "events.csv")
        assert events["note"].tolist() == ["sponge on the left"] and events["frame"].iloc[0] >= 0
        waiter.join(60)
        run.finish()
        assert _wait(lambda: browser.js("return document.getElementById('state')"
                                        ".textContent") == "ended", 10)
    finally:
        browser.close()
        board.stop()
