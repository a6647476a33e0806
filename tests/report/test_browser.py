"""Open report.html in a real headless Chromium: it must load with no console error, every
image must load, and the review must work as an analyst uses it (clicks, keys, export, reload).
Talks W3C WebDriver to chromedriver over plain HTTP (no selenium)."""

import json
import time

import pytest
from report_outputs import make_out
from webdriver import WebDriver, find_browser

from icemap.report import build_report

pytestmark = [pytest.mark.chromium, pytest.mark.slow]

#: The report's review code has run: its state is there to read.
REVIEW_READY = ("return document.readyState === 'complete' && !!window.icemapReview"
                " && document.querySelectorAll('.rv-ctl input').length > 0;")


@pytest.fixture
def browser(tmp_path):
    chromium, driver = find_browser()
    (tmp_path / "downloads").mkdir()
    wd = WebDriver(driver, chromium, tmp_path / "profile", downloads=tmp_path / "downloads")
    yield wd
    wd.close()


def _wait_for(path, read, timeout=20.0):
    """``read(path)`` once Chromium has finished the download (it writes ``*.crdownload`` and
    renames it into place): polled until it parses, never a fixed sleep."""
    deadline = time.monotonic() + timeout
    while True:
        partial = list(path.parent.glob("*.crdownload"))
        if path.is_file() and not partial:
            try:
                return read(path)
            except ValueError:  # still being written
                pass
        if time.monotonic() > deadline:
            pytest.fail(f"{path.name} was not downloaded within {timeout:g} s "
                        f"(in the folder: {sorted(p.name for p in path.parent.iterdir())})")
        time.sleep(0.05)


def test_report_loads_without_errors_and_every_image_loads(tmp_path, browser, fast_features):
    out = make_out(tmp_path / "out", nav="geographic")
    page = build_report(out)
    browser.open(page.resolve().as_uri(), ready=REVIEW_READY)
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
    browser.open(page.resolve().as_uri(), ready=REVIEW_READY)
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
    browser.open(page.resolve().as_uri(), ready=REVIEW_READY)
    assert browser.js("return document.getElementById('rv-bar').hidden;") is False
    # accept two anomalies with the mouse, reject one with the keyboard, label one
    browser.click('#tile-1 .rv-ctl .acc')
    browser.click('#tile-2 .rv-ctl .acc')
    browser.keys('#tile-3', "x")           # focus it and reject it with x
    browser.keys('#tile-1', "1")           # class 1 = animal, by key
    browser.keys('#tile-2 .rv-ctl input', "crack\ue007")  # a note, Enter leaves the field
    browser.wait_until(lambda: browser.js(
        "return (window.icemapReview.state().decisions['a:2'] || {}).note === 'crack';"),
        "the note on anomaly 2 to be kept")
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
    doc = _wait_for(tmp_path / "downloads" / "out_decisions.json",
                    lambda p: json.loads(p.read_text()))
    by_key = {d["key"]: d for d in doc["decisions"]}
    assert doc["format"] == "icemap-review"
    assert {k: d["status"] for k, d in by_key.items()} == {
        "a:1": "accepted", "a:2": "accepted", "a:3": "rejected"}
    assert by_key["a:1"]["class"] == "animal" and by_key["a:2"]["note"] == "crack"
    browser.click("#rv-export-csv")
    import pandas as pd

    csv_path = tmp_path / "downloads" / "out_reviewed.csv"
    rows = _wait_for(csv_path, lambda p: pd.read_csv(p, comment="#", header=None))
    det = pd.read_csv(out / "detections.csv")
    assert set(rows[0]) == {1, 2}  # accepted anomalies only, their id as track id
    assert sorted(rows[2][rows[0] == 1]) == sorted(det.loc[det["anomaly_id"] == 1, "frame"]
                                                   .unique())
    assert set(rows[9][rows[0] == 1]) == {"animal"}
    # a reload keeps the decisions (localStorage under the run's key)
    browser.cmd("POST", "/refresh", {})
    browser.wait_until(lambda: browser.js(REVIEW_READY), "the reloaded page to be ready")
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


def test_a_tiles_note_field_keeps_the_focus_it_is_given(tmp_path, browser, fast_features):
    # A click (or Tab, or assistive input) into the note field of a tile that is not the current
    # one made that tile current and moved the focus onto the tile: the field could not be typed
    # into, and WebDriver called it "element not interactable".
    out = make_out(tmp_path / "out", nav="geographic")
    browser.open(build_report(out).resolve().as_uri(), ready=REVIEW_READY)
    browser.keys('#tile-1', "a")
    assert browser.focused('#tile-1')
    browser.click('#tile-3 .rv-ctl input')
    assert browser.focused('#tile-3 .rv-ctl input')
    assert browser.js("return document.getElementById('tile-3').classList.contains('current');")
    browser.js("document.querySelector('#tile-2 .rv-ctl input').focus();")
    assert browser.focused('#tile-2 .rv-ctl input')
    # and the key t reaches it from the tile
    browser.keys('#tile-1', "t")
    assert browser.focused('#tile-1 .rv-ctl input')
    assert browser.console_errors() == []


def test_decisions_carry_over_to_a_reanalysed_run(tmp_path, browser, fast_features):
    import pandas as pd

    first = make_out(tmp_path / "a" / "out", nav="geographic")
    browser.open(build_report(first).resolve().as_uri(), ready=REVIEW_READY)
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
    browser.open(build_report(second).resolve().as_uri(), ready=REVIEW_READY)
    assert _status(browser, "a:1") == [True, False, "crack"]   # was anomaly 2
    assert _status(browser, "a:2") == [False, True, ""]        # was anomaly 3
    assert _status(browser, "a:3") == [False, False, ""]       # was 1: never decided
    note = browser.js("return document.getElementById('rv-note').textContent;")
    assert "carried over" in note
    assert browser.console_errors() == []


def test_interactive_map_selects_tiles_and_zooms(tmp_path, browser, fast_features):
    out = make_out(tmp_path / "out", nav="geographic")
    browser.open(build_report(out).resolve().as_uri(), ready=REVIEW_READY)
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
    browser.open(build_report(out).resolve().as_uri(), ready=REVIEW_READY)
    shown = browser.js("return Array.from(document.querySelectorAll('#map-svg .an text'))"
                       ".filter(t => t.style.display !== 'none').map(t => t.textContent);")
    assert sorted(shown) == ["1", "3"]  # 2 sits under 1: its label waits for a closer zoom
    assert browser.console_errors() == []


def _many_anomalies(out, n):
    """``out`` with ``n`` anomalies: the fixture's three, then copies of them (new ids, one
    detection each, methods cycling as the fixture's), so the tiles and the table need pages."""
    import pandas as pd

    an = pd.read_csv(out / "anomalies.csv")
    det = pd.read_csv(out / "detections.csv")
    rows, dets = [an], [det]
    for k in range(4, n + 1):
        src = an.iloc[(k - 1) % 3].copy()
        src["anomaly_id"] = k
        rows.append(src.to_frame().T)
        d = det[det["anomaly_id"] == src["anomaly_id"] - 3 * ((k - 1) // 3)].head(1).copy()
        d["anomaly_id"] = k
        dets.append(d)
    pd.concat(rows).to_csv(out / "anomalies.csv", index=False)
    pd.concat(dets).sort_values("frame", kind="stable").to_csv(out / "detections.csv",
                                                                 index=False)
    for name in ("anomalies.parquet", "detections.parquet"):
        (out / name).unlink(missing_ok=True)
    return pd.read_csv(out / "anomalies.csv"), pd.read_csv(out / "detections.csv")


def test_tiles_and_table_are_paged_and_the_review_reaches_every_page(tmp_path, browser,
                                                                     fast_features):
    out = make_out(tmp_path / "out", nav="geographic")
    an, det = _many_anomalies(out, 250)
    browser.open(build_report(out).resolve().as_uri(), ready=REVIEW_READY)
    tiles = "return Array.from(document.querySelectorAll('#tiles .chip')).map(e => e.dataset.rv);"
    rows = "return Array.from(document.querySelectorAll('#anomaly-body tr')).map(e => e.id);"
    assert browser.js(tiles) == [f"a:{i}" for i in range(1, 61)]       # 60 tiles a page
    assert browser.js(rows) == [f"anomaly-{i}" for i in range(1, 101)]  # 100 rows a page
    assert "1–60 of 250" in browser.js("return document.getElementById('tiles-pager').textContent;")
    # j from the last tile of a page draws the next page and moves there
    browser.keys("#tile-60", "j")
    browser.wait_until(lambda: browser.js("return !!document.getElementById('tile-61');"),
                       "the second page of tiles")
    assert browser.focused("#tile-61") and browser.js(tiles)[0] == "a:61"
    browser.keys("#tile-61", "a")
    # a filter counts and pages what it keeps: points found the fixture's anomalies 1 and 2,
    # so 2 of every 3 copies
    browser.js("var s = document.getElementById('rv-method'); s.value = 'points';"
               "s.dispatchEvent(new Event('change'));")
    points = [int(i) for i, m in zip(an["anomaly_id"], an["methods"]) if "points" in m.split(";")]
    assert f"of {len(points)} shown" in browser.js(
        "return document.getElementById('tiles-pager').textContent;")
    assert browser.js(tiles) == [f"a:{i}" for i in points[:60]]
    browser.js("document.getElementById('table-pager').querySelector('.next').click();")
    assert browser.js(rows) == [f"anomaly-{i}" for i in points[100:200]]
    # a link to an anomaly on another page draws that page of the table (clearing a filter
    # that hides it)
    browser.js("var s = document.getElementById('rv-method'); s.value = 'hue-peaks';"
               "s.dispatchEvent(new Event('change'));")
    browser.js("var a = document.createElement('a'); a.href = '#anomaly-248'; a.textContent = 'x';"
               "document.body.appendChild(a); a.click();")
    browser.wait_until(lambda: browser.js(
        "var r = document.getElementById('anomaly-248'); return !!r && r.classList.contains('target');"),
        "the row of anomaly 248")
    assert browser.js("return document.getElementById('rv-method').value;") == ""
    # the export holds the decision taken on page 2, with its box
    browser.click("#rv-export-csv")
    import pandas as pd

    csv = _wait_for(tmp_path / "downloads" / "out_reviewed.csv",
                    lambda p: pd.read_csv(p, comment="#", header=None))
    mine = det[det["anomaly_id"] == 61]
    assert len(mine) == 1 and list(csv[0]) == [61]
    assert csv.iloc[0, 2:7].tolist() == mine[["frame", "x0", "y0", "x1", "y1"]].iloc[0].tolist()
    assert browser.console_errors() == []
