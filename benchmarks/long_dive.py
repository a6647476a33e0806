"""What every stage of a run costs for 10 min, 1 h and 2 h of video; prints one table.

    python benchmarks/long_dive.py TEMPLATE_RUN [--hours 0.1667 1 2] [--fps 30] [--work DIR]
                                   [--stages link foi tables exports report] [--timeout 900]

TEMPLATE_RUN is the OUT folder of a real ``icemap analyze`` run (e.g. the simulator's ``hard``
preset at 640x360, 3000 frames, default methods, ``--no-report``). The stages after the
per-frame analysis run on synthetic tables built from it: its frames, detections and anomalies
repeated end to end until the video is as long as asked (at the template's frame rate unless
``--fps`` says otherwise: the template's frames are then taken as consecutive frames of that
rate), each copy moved along x past the previous copy's track, on fresh ice (a long transect: no
revisit between copies), frame numbers, times and anomaly ids shifted. Every method's detections
per frame, their boxes, sizes, scores, colours and positions are thus a real run's. The stages
after linking take the template's anomalies so repeated (so that they are measured whether or
not linking finishes); the link stage links the whole table itself.

The per-frame analysis is not re-run: its frames per second are the template's (``run.json``,
its workers), and its wall time for a length is frames / rate.

Each stage runs in its own process (wall and CPU of the stage's work, not counting Python's start
and icemap's imports; the process's peak RSS, imports included; the bytes and files it wrote into
the synthetic OUT folder):

- ``link``: ``link_detections`` and ``summarise_anomalies`` on the detections table;
- ``foi``: ``frames_of_interest``;
- ``tables``: ``write_tables`` (frames.csv/.parquet, detections.csv, anomalies.csv,
  frames_of_interest.csv);
- ``exports``: each of viame.csv, coco.json, anomalies.geojson, anomalies.kml from the tables
  read back (``load_run``), the reading its own row;
- ``report``: ``build_report(OUT)``, what ``icemap report OUT`` runs (the synthetic run has no
  video: the frame pictures are not drawn; see the template's own report for their cost).

A stage that runs past ``--timeout`` seconds is stopped, one that needs more than ``--max-gb`` of
address space fails, and the table says so. The last columns
say how each stage grows against the video: the ratio of its wall time at the longest length to
the shortest, over the ratio of the lengths (1.0: as the video; more: faster than the video).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

HERE = Path(__file__).resolve().parent


def build(template: Path, out: Path, *, frames: int, fps: float) -> dict:
    """Write a synthetic run of ``frames`` frames into ``out`` from the template run."""
    tf = pd.read_csv(template / "frames.csv")
    td = pd.read_csv(template / "detections.csv")
    run = json.loads((template / "run.json").read_text())
    n_t = len(tf)
    copies = -(-frames // n_t)
    span_x = 0.0
    if "x" in tf and tf["x"].notna().any():
        span_x = float(tf["x"].max() - tf["x"].min()) + 10.0
    world_cols = [c for c in ("x", "world_x") if c in td or c in tf]
    ta = pd.read_csv(template / "anomalies.csv")
    top_id = int(ta["anomaly_id"].max()) if len(ta) else 0
    fparts, dparts, aparts = [], [], []
    for k in range(copies):
        f, d, a = tf.copy(), td.copy(), ta.copy()
        for df in (f, d):
            df["frame"] = df["frame"] + k * n_t
            df["time_s"] = df["frame"] / fps
        for c in ("first", "last", "best"):
            a[f"{c}_frame"] = a[f"{c}_frame"] + k * n_t
            a[f"{c}_time_s"] = a[f"{c}_frame"] / fps
        d["anomaly_id"] = d["anomaly_id"] + k * top_id
        a["anomaly_id"] = a["anomaly_id"] + k * top_id
        for df in (f, d, a):
            for c in world_cols:
                if c in df:
                    df[c] = df[c] + k * span_x
        fparts.append(f)
        dparts.append(d)
        aparts.append(a)
    # the pixel size linking uses, as the run's mapping gave it (not an output column)
    if "footprint_w_m" in tf:
        width = run["inputs"]["source"]["width"]
        per_frame = tf.set_index("frame")["footprint_w_m"] / width
        td = td.assign(m_per_px=per_frame.reindex(td["frame"]).to_numpy())
        for d in dparts:
            d["m_per_px"] = td["m_per_px"].to_numpy()
    f = pd.concat(fparts, ignore_index=True)
    d = pd.concat(dparts, ignore_index=True)
    a = pd.concat(aparts, ignore_index=True)
    f, d = f[f["frame"] < frames], d[d["frame"] < frames]
    a = a[a["anomaly_id"].isin(d["anomaly_id"])]
    # lat/lon stay the template's (each copy where the first was): the exports cost the same
    d = d.reset_index(drop=True)
    out.mkdir(parents=True, exist_ok=True)
    f.reset_index(drop=True).to_parquet(out / "_frames.parquet", index=False)
    # the later stages take the template's anomalies, repeated with it, whether or not the
    # link stage finishes
    d[["anomaly_id"]].to_parquet(out / "_ids.parquet", index=False)
    a.reset_index(drop=True).to_parquet(out / "_anomalies.parquet", index=False)
    d.drop(columns="anomaly_id").to_parquet(out / "_detections.parquet", index=False)
    run["inputs"]["source"]["frame_count"] = frames
    run["inputs"]["source"]["fps"] = fps
    run["inputs"]["source"]["path"] = "synthetic.mp4"  # no video: the report draws no pictures
    run["frames"].update(in_source=frames, selected=frames, analysed=frames, last=frames - 1)
    (out / "run.json").write_text(json.dumps(run, indent=1))
    return {"frames": len(f), "detections": len(d)}


def _config(template: Path):
    from icemap.config import AnalysisConfig

    run = json.loads((template / "run.json").read_text())
    config = AnalysisConfig()
    diffs = run.get("config_differences") or {}
    values = {f"{section}__{key}": value for section, keys in diffs.items()
              if isinstance(keys, dict) for key, value in keys.items()}
    return config.with_values(**values) if values else config


def stage(name: str, out: Path, template: Path) -> None:
    """Run one stage in this process (called as a child of :func:`measure`)."""
    from icemap.pipeline.interest import frames_of_interest
    from icemap.pipeline.linking import link_detections, summarise_anomalies
    from icemap.pipeline.outputs import RunTables, write_tables

    config = _config(template)
    run = json.loads((out / "run.json").read_text())
    fps = run["inputs"]["source"]["fps"]
    size = (run["inputs"]["source"]["width"], run["inputs"]["source"]["height"])
    if name == "link":
        det = pd.read_parquet(out / "_detections.parquet")
        frames = pd.read_parquet(out / "_frames.parquet")
        ids, static = link_detections(det, n_frames=len(frames), params=config.pipeline,
                                      frame_size=size, methods=config.pipeline.methods)
        det["anomaly_id"] = ids
        anomalies = summarise_anomalies(det, static)
        anomalies.to_parquet(out / "_linked_anomalies.parquet", index=False)
    elif name == "foi":
        det = pd.read_parquet(out / "_detections.parquet", columns=["frame"]).assign(
            anomaly_id=pd.read_parquet(out / "_ids.parquet")["anomaly_id"])
        foi = frames_of_interest(pd.read_parquet(out / "_frames.parquet"),
                                 pd.read_parquet(out / "_anomalies.parquet"), fps=fps,
                                 detections=det, params=config.pipeline,
                                 primary=config.pipeline.lead)
        foi.to_parquet(out / "_foi.parquet", index=False)
    elif name == "tables":
        det = pd.read_parquet(out / "_detections.parquet")
        det = det.drop(columns=[c for c in ("m_per_px",) if c in det])
        det.insert(det.columns.get_loc("method") + 1, "anomaly_id",
                   pd.read_parquet(out / "_ids.parquet")["anomaly_id"])
        write_tables(out, RunTables(frames=pd.read_parquet(out / "_frames.parquet"),
                                    detections=det,
                                    anomalies=pd.read_parquet(out / "_anomalies.parquet"),
                                    foi=pd.read_parquet(out / "_foi.parquet")))
    elif name == "read":
        from icemap.report.tables import load_run

        load_run(out)
    elif name.startswith("export:"):
        from icemap.report import exports
        from icemap.report.tables import load_run

        tables = load_run(out)
        what = name.split(":", 1)[1]
        # as build_report writes it: the registry's entry, its pieces written as they come
        entry = next(e for e in exports.EXPORTS if e.file == what)
        if entry.unavailable(tables) is None:
            pieces = entry.render(tables, {})
            if pieces is not None:
                exports._write_pieces(out / what, pieces)
    else:
        raise SystemExit(f"unknown stage {name}")


def _files(out: Path) -> dict[Path, int]:
    return {p: p.stat().st_size for p in out.rglob("*") if p.is_file()
            and not p.name.startswith("_")}


def measure(name: str, out: Path, template: Path, timeout: float, max_gb: float) -> dict:
    """Run a stage in a child process; its wall, CPU, peak RSS, bytes and files written."""
    before = _files(out)
    cmd = [sys.executable, __file__, "--stage", name, "--out", str(out), str(template)]
    t0 = time.perf_counter()
    def limit():  # a stage that would take the machine's memory fails instead
        cap = int(max_gb * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=limit)
    timed_out = False
    try:
        text, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        text, err = proc.communicate()
        timed_out = True
    usage = json.loads(text.strip().splitlines()[-1]) if proc.returncode == 0 else {}
    wall = usage.get("wall", time.perf_counter() - t0)
    after = _files(out)
    changed = {p: s for p, s in after.items() if before.get(p) != s}
    return {"wall": wall, "cpu": usage.get("cpu"), "rss": usage.get("rss"),
            "status": proc.returncode, "timed_out": timed_out,
            "bytes": sum(changed.values()), "files": len(changed),
            "error": (err or "").strip().splitlines()[-1:] if proc.returncode else []}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("template", type=Path)
    ap.add_argument("--hours", type=float, nargs="+", default=[1 / 6, 1.0, 2.0])
    ap.add_argument("--fps", type=float, default=None,
                    help="frames a second of the long video (default: the template's)")
    ap.add_argument("--work", type=Path, default=Path("long-dive"))
    ap.add_argument("--stages", nargs="+",
                    default=["link", "foi", "tables", "read", "export:viame.csv",
                             "export:coco.json", "export:anomalies.geojson",
                             "export:anomalies.kml", "report"])
    ap.add_argument("--timeout", type=float, default=900.0)
    ap.add_argument("--max-gb", type=float, default=8.0,
                    help="address space of a stage's process, GB (over it the stage fails)")
    ap.add_argument("--stage", help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.stage:
        # the stage's own wall and CPU, without starting Python and importing icemap
        import icemap.pipeline.run  # noqa: F401
        import icemap.report  # noqa: F401

        start = resource.getrusage(resource.RUSAGE_SELF)
        t0 = time.perf_counter()
        if args.stage == "report":
            from icemap.report import build_report

            build_report(args.out)
        else:
            stage(args.stage, args.out, args.template)
        wall = time.perf_counter() - t0
        usage = resource.getrusage(resource.RUSAGE_SELF)
        print(json.dumps({"wall": wall, "rss": usage.ru_maxrss * 1024,
                          "cpu": usage.ru_utime + usage.ru_stime
                          - start.ru_utime - start.ru_stime}))
        return

    run = json.loads((args.template / "run.json").read_text())
    timings = run["timings"]
    rate = run["frames"]["analysed"] / timings["analysis_s"]
    rows = []
    fps = args.fps or run["inputs"]["source"]["fps"]
    for hours in args.hours:
        frames = int(round(hours * 3600 * fps))
        out = args.work / f"{hours:g}h"
        shutil.rmtree(out, ignore_errors=True)
        size = build(args.template, out, frames=frames, fps=fps)
        analysis = frames / rate
        rows.append(dict(hours=hours, stage="analysis (rate of the template)",
                         detections=size["detections"], wall=analysis, cpu=None, rss=None,
                         bytes=None, files=None, note=f"{rate:.1f} frames/s, "
                         f"{timings['workers']} workers"))
        for name in args.stages:
            res = measure(name, out, args.template, args.timeout, args.max_gb)
            note = ("stopped at the timeout" if res["timed_out"]
                    else ("failed: " + " ".join(res["error"])) if res["status"] else "")
            rows.append(dict(hours=hours, stage=name, detections=size["detections"],
                             wall=res["wall"], cpu=res["cpu"], rss=res["rss"],
                             bytes=res["bytes"],
                             files=res["files"], note=note))
            print(f"{hours:g} h {name}: {res['wall']:.1f} s, CPU {res['cpu']} s, RSS "
                  f"{res['rss']} B, {res['bytes']} B in {res['files']} files {note}",
                  file=sys.stderr, flush=True)
    _print(rows, args)


def _print(rows: list[dict], args) -> None:
    table = pd.DataFrame(rows)
    print("| video | detections | stage | wall s | CPU s | peak RSS MB | MB written | files "
          "| note |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        mb = "" if r["bytes"] is None else f"{r['bytes'] / 1e6:.1f}"
        cpu = "" if r["cpu"] is None else f"{r['cpu']:.1f}"
        rss = "" if r["rss"] is None else f"{r['rss'] / 1e6:.0f}"
        print(f"| {r['hours']:g} h | {r['detections']:,} | {r['stage']} | {r['wall']:.1f} | {cpu} "
              f"| {rss} "
              f"| {mb} | {'' if r['files'] is None else r['files']} | {r['note']} |")
    lo, hi = min(args.hours), max(args.hours)
    print(f"\nGrowth from {lo:g} h to {hi:g} h, wall time over video length (1.0: as the video):")
    for name, g in table.groupby("stage", sort=False):
        a = g[g["hours"] == lo]["wall"].iloc[0]
        b = g[g["hours"] == hi]["wall"].iloc[0]
        print(f"- {name}: {b / max(a, 1e-9) / (hi / lo):.2f}")


if __name__ == "__main__":
    main()
