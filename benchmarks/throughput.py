"""End-to-end throughput of ``icemap analyze`` on simulated camera video; prints one table.

    python benchmarks/throughput.py [--work DIR] [--long] [--repeat N] [--workers 1 2]

Makes its own test videos with icemap's simulator (``benchmarks/clips.py``): a 150-frame clip at
30 frames/s for 1920x1080 (H.264, 16 Mbit/s) and 1280x720 (8 Mbit/s), whose poses are spread
along the whole simulated mission, looped to 1 minute (and, with ``--long``, to 10 minutes) by
remuxing. Then measures, on the 1-minute videos:

- decode-only frames/s: PyAV through icemap's frame source (seek, decode, convert to BGR, one
  decoding thread per process), the frames split between 1 or 2 processes;
- each algorithm's ms per frame, one thread, averaged over 30 frames of the clip;
- pipeline frames/s of ``icemap analyze VIDEO --workers N --no-report -q``, from its run.json
  (the analysis, decode included) and from the wall time of the whole command; once more with
  chunk boundaries not moved onto keyframes (to show what that saves);
- the peak RSS of all the command's processes together (sampled every 0.2 s) and of the largest.

The clips are kept in ``--work`` (default: a folder under the system's temporary directory).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from clips import bitrate_of, loop_clip, render_clip  # noqa: E402

SIZES = {"720p": ((1280, 720), 8e6), "1080p": ((1920, 1080), 16e6)}
CLIP_FRAMES = 150
FPS = 30.0


def ensure_videos(work: Path, long: bool) -> dict[str, Path]:
    work.mkdir(parents=True, exist_ok=True)
    videos = {}
    for name, (size, bitrate) in SIZES.items():
        clip = work / f"clip-{name}.mp4"
        if not clip.exists():
            print(f"rendering {clip} ...", file=sys.stderr, flush=True)
            render_clip(clip, size=size, frames=CLIP_FRAMES, fps=FPS, bitrate=bitrate)
        minute = work / f"{name}-1min.mp4"
        if not minute.exists():
            loop_clip(clip, minute, repeats=round(60 * FPS / CLIP_FRAMES))
        videos[name] = minute
    if long:
        for name in SIZES:
            ten = work / f"{name}-10min.mp4"
            if not ten.exists():
                loop_clip(work / f"clip-{name}.mp4", ten, repeats=round(600 * FPS / CLIP_FRAMES))
            videos[f"{name}-10min"] = ten
    return videos


# ----------------------------------------------------------------------------- decode only
def _decode_range(path: str, start: int, stop: int) -> int:
    from icemap.io.sources import open_source

    n = 0
    with open_source(path, threads=1) as src:
        for _ in src.read_range(start, stop):
            n += 1
    return n


def _warm(_):
    import icemap.io.sources  # noqa: F401

    return os.getpid()


def decode_fps(path: Path, processes: int) -> float:
    from icemap.io.sources import open_source

    with open_source(path) as src:
        total = src.frame_count
    edges = np.linspace(0, total, processes + 1).round().astype(int)
    import multiprocessing

    with ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn")) as pool:
        list(pool.map(_warm, range(processes)))
        t = time.perf_counter()
        done = sum(pool.map(_decode_range, [str(path)] * processes, edges[:-1], edges[1:]))
        return done / (time.perf_counter() - t)


# ----------------------------------------------------------------------------- algorithms
def algorithm_ms(path: Path, n_frames: int = 30) -> dict[str, float]:
    import cv2

    from icemap.config import AnalysisConfig
    from icemap.core.color import _hue_anomalies, hue_planes
    from icemap.core.features import all_points, gftt_keypoints, surf_keypoints, to_gray
    from icemap.core.frame import analyze_frame
    from icemap.core.points import point_anomalies
    from icemap.core.texture import cover_of_keypoints
    from icemap.io.sources import open_source
    from icemap.pipeline.chunks import tune_allocator

    cv2.setNumThreads(1)
    tune_allocator()
    config = AnalysisConfig()
    with open_source(path) as src:
        step = max(1, CLIP_FRAMES // n_frames)
        frames = [f for _, _, f in src.read_range(0, CLIP_FRAMES, step)]
    analyze_frame(frames[0], config=config)  # compile / load the numba kernels
    steps = {"grey": [], "GFTT": [], "SURF": [], "texture": [], "points": [], "HSV+masks": [],
             "hue-peaks": [], "hue-thresh": [], "all four": []}
    counts = {"GFTT points": [], "SURF points": []}

    def timed(name, fn):
        t = time.thread_time()
        out = fn()
        steps[name].append(time.thread_time() - t)
        return out

    for frame in frames:
        gray = timed("grey", lambda: to_gray(frame))
        gftt = timed("GFTT", lambda: gftt_keypoints(gray, None, config.gftt))
        surf = timed("SURF", lambda: surf_keypoints(gray, None, config.surf))
        timed("texture", lambda: cover_of_keypoints(gftt, surf, gray.shape, None, config.texture,
                                              False))
        pts = all_points(gftt, surf)
        timed("points", lambda: point_anomalies(pts, shape=gray.shape, params=config.points))
        planes = timed("HSV+masks", lambda: hue_planes(frame, None, config.color))
        timed("hue-peaks", lambda: _hue_anomalies(planes, "hue-peaks", config.hue))
        timed("hue-thresh", lambda: _hue_anomalies(planes, "hue-threshold", config.hue))
        timed("all four", lambda: analyze_frame(frame, config=config))
        counts["GFTT points"].append(len(gftt))
        counts["SURF points"].append(len(surf))
    row = {k: 1000 * float(np.mean(v)) for k, v in steps.items()}
    row.update({k: float(np.mean(v)) for k, v in counts.items()})
    return row


# ----------------------------------------------------------------------------- pipeline
# Runs the CLI with chunk boundaries not moved onto keyframes (as before issue 6), to show what
# that saves: such a chunk first decodes the frames since the keyframe before its start.
_ALIGNED_CHUNKS = """
import icemap.pipeline.plan as plan_module
plan = plan_module.plan_chunks
def planned(*args, **kwargs):
    kwargs["keyframes"] = None
    return plan(*args, **kwargs)
plan_module.plan_chunks = planned
from icemap.cli.main import cli
cli()
"""


def pipeline(path: Path, workers: int, out: Path, aligned: bool = False) -> dict[str, float]:
    import psutil

    code = _ALIGNED_CHUNKS if aligned else "from icemap.cli.main import cli; cli()"
    cmd = [sys.executable, "-c", code, "analyze", str(path),
           "-o", str(out), "--workers", str(workers), "--no-report", "-q", "--overwrite"]
    t = time.perf_counter()
    proc = subprocess.Popen(cmd)
    root = psutil.Process(proc.pid)
    peak_sum = peak_max = 0
    while proc.poll() is None:
        try:
            tree = [root] + root.children(recursive=True)
            rss = []
            for p in tree:
                try:
                    rss.append(p.memory_info().rss)
                except psutil.NoSuchProcess:
                    pass
            peak_sum, peak_max = max(peak_sum, sum(rss)), max(peak_max, max(rss, default=0))
        except psutil.NoSuchProcess:
            pass
        time.sleep(0.2)
    wall = time.perf_counter() - t
    if proc.returncode:
        raise SystemExit(f"icemap analyze failed ({proc.returncode}): {' '.join(cmd)}")
    run = json.loads((out / "run.json").read_text())
    frames = run["frames"]["analysed"]
    return {"fps": run["timings"]["frames_per_s"], "fps_wall": frames / wall,
            "rss_sum_mib": peak_sum / 2**20, "rss_max_mib": peak_max / 2**20}


# ----------------------------------------------------------------------------- table
def _best(repeat: int):
    # The fastest of ``repeat`` runs (frames/s; for a pipeline run, by its frames/s).
    def run(measure):
        results = [measure() for _ in range(repeat)]
        return max(results, key=lambda r: r["fps"] if isinstance(r, dict) else r)

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path,
                        default=Path(tempfile.gettempdir()) / "icemap-throughput")
    parser.add_argument("--long", action="store_true",
                        help="also 10-minute videos (sustained rate, peak RSS; about 15 "
                             "minutes more)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeat", type=int, default=1,
                        help="run each decode and 1-minute pipeline measurement this many times "
                             "and keep the fastest (the machine's other load only slows down)")
    parser.add_argument("--only", choices=("short", "long"),
                        help="only the 1-minute or only the 10-minute measurements")
    args = parser.parse_args()
    best = _best(args.repeat)
    load_before = os.getloadavg()
    videos = ensure_videos(args.work, args.long or args.only == "long")
    cols = {}
    w = max(args.workers)
    for name in SIZES:
        path = videos[name]
        col = {"bitrate": bitrate_of(path) / 1e6}
        for n in args.workers:
            col[f"decode {n}"] = best(lambda: decode_fps(path, n))
        if args.only != "long":
            col.update(algorithm_ms(path))
            for n in args.workers:
                res = best(lambda: pipeline(path, n, args.work / f"run-{name}-w{n}"))
                col[f"pipe {n}"], col[f"wall {n}"] = res["fps"], res["fps_wall"]
                col[f"rss {n}"], col[f"rssmax {n}"] = res["rss_sum_mib"], res["rss_max_mib"]
            col[f"pipe al {w}"] = best(
                lambda: pipeline(path, w, args.work / f"run-{name}-aligned", True))["fps"]
            cols[name] = col
        if args.long or args.only == "long":
            res = pipeline(videos[f"{name}-10min"], w, args.work / f"run-{name}-10min")
            cols[f"{name} 10 min"] = {
                f"pipe {w}": res["fps"], f"wall {w}": res["fps_wall"],
                f"rss {w}": res["rss_sum_mib"], f"rssmax {w}": res["rss_max_mib"],
                f"decode {w}": col[f"decode {w}"]}
    load_after = os.getloadavg()

    rows = [("video bitrate, Mbit/s", "bitrate", "{:.1f}")]
    rows += [(f"decode-only fps, {w} process{'es' if w > 1 else ''}", f"decode {w}", "{:.1f}")
             for w in args.workers]
    rows += [(f"{k}, ms/frame", k, "{:.2f}") for k in
             ("grey", "GFTT", "SURF", "texture", "points", "HSV+masks", "hue-peaks",
              "hue-thresh", "all four")]
    rows += [("GFTT / SURF points per frame", "GFTT points", "{:.0f}"),
             ("", "SURF points", "{:.0f}")]
    for w in args.workers:
        rows += [(f"pipeline fps, --workers {w}", f"pipe {w}", "{:.1f}"),
                 ("  whole command (wall time)", f"wall {w}", "{:.1f}")]
    w = max(args.workers)
    rows += [(f"  chunks not on keyframes, --workers {w}", f"pipe al {w}", "{:.1f}"),
             (f"pipeline / decode-only, {w} proc.", "ratio", "{:.2f}")]
    for name, col in cols.items():
        if f"pipe {w}" in col and f"decode {w}" in col:
            col["ratio"] = col[f"pipe {w}"] / col[f"decode {w}"]
    for w in args.workers:
        rows += [(f"peak RSS, all processes, w{w}, MiB", f"rss {w}", "{:.0f}"),
                 ("peak RSS, largest process, MiB", f"rssmax {w}", "{:.0f}")]

    import cv2
    import numba

    print(f"icemap throughput benchmark, {time.strftime('%Y-%m-%d %H:%M')}, "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"load average {load_before[0]:.2f} before, {load_after[0]:.2f} after; "
          f"numba {numba.__version__}, OpenCV {cv2.__version__}")
    names = list(cols)
    print(f"{'':<36}" + "".join(f"{n:>14}" for n in names))
    for label, key, fmt in rows:
        cells = "".join(f"{fmt.format(cols[n][key]):>14}" if key in cols[n] else f"{'':>14}"
                        for n in names)
        print(f"{label:<36}{cells}")


if __name__ == "__main__":
    main()
