"""How `icemap report` and its page scale with the number of anomalies (issue 25); one table.

    python benchmarks/report_scale.py TEMPLATE_RUN [--sizes 1000 10000 100000] [--work DIR]
                                      [--loads 3] [--no-template-row]
                                      [--no-browser | --browser-only]

TEMPLATE_RUN is the OUT folder of a real ``icemap analyze`` run (e.g. the simulator's ``hard``
preset at 640x360, 3000 frames, default methods). Each size is a synthetic output folder built
with ``benchmarks/long_dive.py``'s builder: the template's frames, detections and anomalies
repeated end to end (each copy on fresh ice further along x; frame numbers, times and anomaly
ids shifted) until the run has at least that many unique anomalies, so every method's
detections per frame, their boxes, scores and positions, and the anomalies' lengths are a real
run's; its frames of interest are ranked by ``pipeline.interest`` and its tables written by
``pipeline.outputs.write_tables``, as ``icemap analyze`` does. The synthetic runs have no video
(``synthetic.mp4``), so their reports draw no frame pictures; the pictures are capped by
``report.max_tiles`` per method and ``--max-gallery`` whatever the length, and their cost is
the template's own row (``template``, the real run with its video, when it is found beside the
template as run.json names it).

Per row: ``icemap report OUT -q`` in its own process (wall time, peak RSS from ``wait4``), the
size of report.html, of the report with its assets/ (what the page needs), of the whole OUT
folder (tables and exports too) and its file count (image files apart), then
report.html opened in headless Chromium through chromedriver (``tests/webdriver.py``): the load
event (``PerformanceNavigationTiming.loadEventEnd``, the median of ``--loads`` fresh loads), and
what the analyst waits for once it is open, each timed inside the page around the synchronous
handler: a filter change (method = the primary), the next page of tiles, a key press that
accepts the current anomaly (decision kept in localStorage, counts redone) and one that moves to
the next (mean of 20 each), and exporting the decisions as JSON.

Take a quiet machine (TEAM.md's QUIET window) for the load and key times.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

HERE = Path(__file__).resolve().parent
IMAGES = {".jpg", ".jpeg", ".png", ".tif"}


def synthetic_out(template: Path, out: Path, n_anomalies: int) -> dict:
    """A synthetic OUT with at least ``n_anomalies`` anomalies from the template run."""
    sys.path.insert(0, str(HERE))
    import long_dive

    from icemap.pipeline.interest import frames_of_interest
    from icemap.pipeline.outputs import RunTables, write_tables

    per_copy = len(pd.read_csv(template / "anomalies.csv"))
    n_t = len(pd.read_csv(template / "frames.csv", usecols=["frame"]))
    run = json.loads((template / "run.json").read_text())
    fps = float(run["inputs"]["source"]["fps"])
    copies = max(1, -(-n_anomalies // max(per_copy, 1)))
    long_dive.build(template, out, frames=copies * n_t, fps=fps)
    config = long_dive._config(template)
    frames = pd.read_parquet(out / "_frames.parquet")
    det = pd.read_parquet(out / "_detections.parquet")
    det = det.drop(columns=[c for c in ("m_per_px",) if c in det])
    det.insert(det.columns.get_loc("method") + 1, "anomaly_id",
               pd.read_parquet(out / "_ids.parquet")["anomaly_id"])
    anomalies = pd.read_parquet(out / "_anomalies.parquet")
    foi = frames_of_interest(frames, anomalies, fps=fps, detections=det,
                             params=config.pipeline, primary=config.pipeline.lead)
    write_tables(out, RunTables(frames=frames, detections=det, anomalies=anomalies, foi=foi))
    for p in out.glob("_*.parquet"):
        p.unlink()
    return {"frames": len(frames), "detections": len(det), "anomalies": len(anomalies),
            "video_s": len(frames) / fps}


def template_copy(template: Path, work: Path) -> Path | None:
    """The template run and its video copied under ``work`` (as run.json names the video,
    relative to the run's parent), or None when the video is not there."""
    run = json.loads((template / "run.json").read_text())
    rel = Path(str(run["inputs"]["source"]["path"]))
    video = rel if rel.is_absolute() else template.parent / rel
    if not video.is_file() or rel.is_absolute():
        return None
    (work / rel).parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(video, work / rel)
    out = work / "template-out"
    shutil.copytree(template, out, ignore=shutil.ignore_patterns(
        "assets", "report.html", "viame.csv", "coco.json", "anomalies.geojson", "anomalies.kml",
        "maps", ".report-build"))
    return out


def run_report(out: Path) -> tuple[float, float]:
    """``icemap report OUT -q`` in its own process: wall seconds and peak RSS in MB."""
    icemap = Path(sys.executable).with_name("icemap")
    t = time.perf_counter()
    proc = subprocess.Popen([str(icemap), "report", str(out), "-q"])
    _pid, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"icemap report {out} failed (exit {os.waitstatus_to_exitcode(status)})")
    return wall, usage.ru_maxrss / 1024


def folder(out: Path) -> tuple[float, int, int, float]:
    """OUT's size in MB, its files, its pictures, and the report's own MB (report.html and
    assets/: what the page needs, without the tables and exports)."""
    files = [p for p in out.rglob("*") if p.is_file() and ".icemap" not in p.parts
             and not p.name.startswith("_")]
    report = [p for p in files if p.name == "report.html" or "assets" in p.relative_to(out).parts]
    return (sum(p.stat().st_size for p in files) / 1e6, len(files),
            sum(p.suffix.lower() in IMAGES for p in files),
            sum(p.stat().st_size for p in report) / 1e6)


_TIMED = """var t = performance.now(); %s; return performance.now() - t;"""


def browser_times(page: Path, loads: int, primary: str | None) -> dict:
    sys.path.insert(0, str(HERE.parent / "tests"))
    try:
        from webdriver import WebDriver, find_browser

        chromium, driver = find_browser()
    except BaseException:  # noqa: BLE001 - pytest's skip when there is no browser: no columns
        return {}
    ready = ("return document.readyState === 'complete' && !!window.icemapReview && "
             "performance.getEntriesByType('navigation')[0].loadEventEnd > 0;")
    res: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        browser = WebDriver(driver, chromium, Path(tmp) / "profile",
                            downloads=Path(tmp) / "downloads")
        try:
            times = []
            for _ in range(loads):
                browser.js("try { localStorage.clear(); } catch (e) {}")
                browser.open(page.resolve().as_uri(), ready=ready)
                times.append(browser.js(
                    "return performance.getEntriesByType('navigation')[0].loadEventEnd;") / 1000)
            res["load_s"] = statistics.median(times)
            if primary:
                res["filter_ms"] = browser.js(_TIMED % (
                    "var s = document.getElementById('rv-method'); s.value = arguments[0];"
                    "s.dispatchEvent(new Event('change'))"), primary)
                browser.js("var s = document.getElementById('rv-method'); s.value = '';"
                           "s.dispatchEvent(new Event('change'));")
            nxt = "document.querySelector('#tiles-pager .next')"
            if browser.js(f"return !!{nxt} && !{nxt}.disabled;"):
                res["page_ms"] = browser.js(_TIMED % f"{nxt}.click()")
            browser.js("var e = document.querySelector('#tiles .chip');"
                       "if (e) window.icemapReview.select(e.dataset.rv);")
            key = ("document.dispatchEvent(new KeyboardEvent('keydown', "
                   "{key: arguments[0], bubbles: true}))")
            acc, move = [], []
            for _ in range(20):
                acc.append(browser.js(_TIMED % key, "a"))
                move.append(browser.js(_TIMED % key, "j"))
            res["accept_ms"] = statistics.mean(acc)
            res["next_ms"] = statistics.mean(move)
            res["export_ms"] = browser.js(_TIMED % "window.icemapReview.exportJson()")
            res["errors"] = len(browser.console_errors())
        finally:
            browser.close()
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("template", type=Path, help="OUT folder of a real icemap analyze run")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--work", type=Path, default=None, help="where the runs are built (kept)")
    ap.add_argument("--loads", type=int, default=3)
    ap.add_argument("--no-template-row", action="store_true")
    ap.add_argument("--no-browser", action="store_true", help="build the reports only")
    ap.add_argument("--browser-only", action="store_true",
                    help="measure the pages the last run built (its report columns kept)")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="icemap-report-scale-"))
    work.mkdir(parents=True, exist_ok=True)
    template = args.template.resolve()
    trun = json.loads((template / "run.json").read_text())
    primary = (trun.get("anomalies") or {}).get("primary")
    todo: list[tuple[str, Path, dict]] = []
    if not args.no_template_row:
        out = template_copy(template, work)
        if out is not None:
            n_f = len(pd.read_csv(out / "frames.csv", usecols=["frame"]))
            todo.append(("template", out, {
                "anomalies": len(pd.read_csv(out / "anomalies.csv", usecols=["anomaly_id"])),
                "frames": n_f, "video_s": n_f / float(trun["inputs"]["source"]["fps"]),
                "analysis_s": (trun.get("timings") or {}).get("analysis_s")}))
    for n in args.sizes:
        out = work / f"n{n}"
        if not (out / "run.json").is_file():
            shutil.rmtree(out, ignore_errors=True)
            info = synthetic_out(template, out, n)
            (out / "_bench.json").write_text(json.dumps(info))
        todo.append((f"{n}", out, json.loads((out / "_bench.json").read_text())))
    rows = []
    for name, out, info in todo:
        kept = out / "_report.json"
        if args.browser_only and kept.is_file():
            wall, rss = json.loads(kept.read_text())
        else:
            wall, rss = run_report(out)
            kept.write_text(json.dumps([wall, rss]))
        mb, files, images, report_mb = folder(out)
        page = out / "report.html"
        row = dict(name=name, **info, report_s=wall, rss_mb=rss,
                   html_mb=page.stat().st_size / 1e6, report_mb=report_mb, folder_mb=mb,
                   files=files, images=images)
        if not args.no_browser:
            row.update(browser_times(page, args.loads, primary))
        rows.append(row)
        print(json.dumps(row), flush=True)
    _print(rows)


def _f(v, fmt):
    return "" if v is None else format(v, fmt)


def _print(rows: list[dict]) -> None:
    print("\n| run | video | anomalies | detections | report s | peak RSS MB | report.html MB "
          "| report + assets MB | OUT MB | files (images) | load event s | filter ms "
          "| next page ms | accept key ms | next key ms | export ms | console errors |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        share = ""
        if r.get("analysis_s"):
            share = f" ({100 * r['report_s'] / r['analysis_s']:.0f} % of the analysis)"
        print(f"| {r['name']} | {r['video_s'] / 60:.1f} min | {r['anomalies']:,} | "
              f"{r.get('detections', ''):{',' if r.get('detections') else ''}} | "
              f"{r['report_s']:.1f}{share} | {r['rss_mb']:.0f} | {r['html_mb']:.1f} | "
              f"{r['report_mb']:.1f} | {r['folder_mb']:.1f} | {r['files']} ({r['images']}) | "
              f"{_f(r.get('load_s'), '.2f')} | {_f(r.get('filter_ms'), '.0f')} | "
              f"{_f(r.get('page_ms'), '.0f')} | {_f(r.get('accept_ms'), '.1f')} | "
              f"{_f(r.get('next_ms'), '.1f')} | {_f(r.get('export_ms'), '.0f')} | "
              f"{r.get('errors', '')} |")


if __name__ == "__main__":
    main()
