"""End-to-end throughput of ``icemap analyze`` on camera-like video; prints tables.

    python benchmarks/throughput.py [--work DIR] [--sizes 720p 1080p] [--long] [--first-run]
    python benchmarks/throughput.py --stages [--long] [--repeat N]    # the per-stage table

The main table has one row per clip, all measured in the same run, one after the other, so
that their ratios hold under the machine's load whatever it is:

- clips: icemap's simulated mission (``sim``: 150 frames spread over the whole mission, H.264,
  a keyframe every 2 s, looped by remuxing to 1 minute) and a busy textured clip
  (``textured``: blue ice texture panning, a coloured blob crossing; ``benchmarks/clips.py``)
  with a keyframe every 30, 250 (x264's default) and 600 frames, in H.264 and (keyframes every
  250) H.265, each 1 minute; the textured H.264 clip with keyframes every 250 also 10 s
  (keyframes at 0 and 250) and, with ``--long``, 10 minutes at 720p only (``LONG_CLIPS``: the
  whole table then takes about 30 minutes on 2 idle cores). 16 Mbit/s at 1080p, 8 Mbit/s at
  720p;
- ``decode``: PyAV through icemap's frame source (seek, decode, convert to BGR) in 2
  processes, frames/s (first ``--decode-frames`` frames);
- ``plain``: ``benchmarks/plain.py``, a plain, simplified implementation of the per-frame work,
  on the same frames in 2 processes (decoding included), frames/s (first ``--plain-frames``);
- ``icemap``: the whole command ``icemap analyze VIDEO -o OUT --workers 2 --no-report -q``
  (and ``--keep-chunks``, whose markers say when each chunk ran) timed from start to exit
  (Python start-up, workers, indexing, the background model's fit pass, merge and tables
  included), frames/s; and run.json's own rate (reading the inputs to the last chunk);
- the ratios to plain and to decode-only; ``cpu ms``: the CPU time of all the command's
  processes per frame (what load on the machine does not change much); ``start``: seconds
  from the command's start to its first chunk, the fit pass left out; ``fit s``: the fit
  pass (run.json); ``end``: seconds from the last chunk's end to the command's exit (merge,
  tables); ``idle``: the workers' idle share between the first chunk's start and the
  last one's end (the chunk plan's imbalance); ``share``: a decoded-only frame's cost over a
  frame's whole work (see ``decode_share``); the chunk plan the run chose.

``--first-run`` adds the first run after a fresh install as the README says (a new virtual
environment, ``pip install -c constraints.txt .``, ``icemap warm-up``), timed against the
second run on the 10 s 720p clip, and the same without ``icemap warm-up`` (an empty kernel
cache: the first ``analyze`` compiles). The clips are kept in ``--work`` (default: a folder
under the system's temporary directory); making them (encoding) is the slow part of a first
benchmark run, so make them ahead (``--make-clips``) before a measurement.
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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from clips import bitrate_of, encode, loop_clip, render_clip, textured_frames  # noqa: E402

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


# ----------------------------------------------------------------------------- the clips
@dataclass(frozen=True)
class Clip:
    size: str       # "720p" or "1080p"
    content: str    # "sim" or "textured"
    codec: str      # "h264" or "h265"
    gop: int        # frames from one keyframe to the next
    length: str     # "10 s", "1 min" or "10 min"
    path: Path

    @property
    def label(self) -> str:
        return f"{self.size} {self.content} {self.codec} kf {self.gop} {self.length}"


# The textured clips loop an encoded segment by remuxing (each repeat starts on its keyframe,
# so the spacing holds). H.264 segments are encoded with the spacing itself (FFmpeg's H.264
# parser marks every IDR frame as a keyframe whatever the container says). The H.265 segment
# is 150 frames with a keyframe every 50, looped keeping only the keyframes at multiples of
# 250 marked in the container (``clips.loop_clip``): every frame decodes as before, but a
# reader can only start at the marked ones, as with a video encoded so. The 10 s clip is
# encoded on its own: 300 frames with keyframes at 0 and 250, as x264's default makes them.
_SEGMENTS = {("h264", 30): (300, 30), ("h264", 250): (250, 250), ("h264", 600): (600, 600),
             ("h265", 250): (150, 50)}   # (codec, spacing): (frames, keyframe every)


# The 10-minute clips (``--long``): 720p, x264's default keyframe spacing only, so that the
# whole table runs in about 30 minutes on 2 cores (one 10-minute 720p clip alone takes ~9).
LONG_CLIPS = {("720p", "h264", 250)}


def ensure_clips(work: Path, sizes, *, long: bool, sim: bool = True) -> list[Clip]:
    """The benchmark's clips, made (encoded, looped) when missing from ``work``; the
    10-minute ones last."""
    work.mkdir(parents=True, exist_ok=True)
    clips = []
    for size_name in sizes:
        size, bitrate = SIZES[size_name]
        if sim:
            videos = ensure_videos(work, False)
            clips.append(Clip(size_name, "sim", "h264", 60, "1 min", videos[size_name]))
        for codec, gop in (("h264", 30), ("h264", 250), ("h264", 600), ("h265", 250)):
            n, keyint = _SEGMENTS[codec, gop]
            segment = work / f"tex-{size_name}-{codec}-kf{keyint}-{n}f.mp4"
            if not segment.exists():
                print(f"encoding {segment} ...", file=sys.stderr, flush=True)
                encode(segment, textured_frames(size, n), size=size, fps=FPS, bitrate=bitrate,
                       gop=keyint, codec=codec)
            lengths = [("1 min", 60)] + ([("10 min", 600)] if long and (size_name, codec, gop)
                                         in LONG_CLIPS else [])
            if codec == "h264" and gop == 250:
                ten = work / f"tex-{size_name}-{codec}-kf{gop}-10s.mp4"
                if not ten.exists():
                    print(f"encoding {ten} ...", file=sys.stderr, flush=True)
                    encode(ten, textured_frames(size, 300), size=size, fps=FPS,
                           bitrate=bitrate, gop=gop, codec=codec)
                clips.append(Clip(size_name, "textured", codec, gop, "10 s", ten))
            for length, seconds in lengths:
                tag = length.replace(" ", "")
                path = work / f"tex-{size_name}-{codec}-kf{gop}-{tag}.mp4"
                if not path.exists():
                    loop_clip(segment, path, repeats=round(seconds * FPS / n),
                              keyframe_every=gop)
                clips.append(Clip(size_name, "textured", codec, gop, length, path))
    return sorted(clips, key=lambda c: c.length == "10 min")


# ----------------------------------------------------------------------------- plain
def _plain_range(path: str, start: int, stop: int) -> int:
    import cv2

    import plain
    from icemap.io.sources import open_source

    cv2.setNumThreads(1)
    n = 0
    with open_source(path, threads=1) as src:
        for _, _, frame in src.read_range(start, stop):
            plain.analyse(frame)
            n += 1
    return n


def _warm_plain(_):
    import cv2

    import plain

    cv2.setNumThreads(1)
    plain.warm()
    return os.getpid()


def plain_fps(path: Path, processes: int = 2, limit: int | None = None) -> float:
    """Frames/s of the plain implementation (decoding included) on ``processes`` processes,
    over the first ``limit`` frames (all by default)."""
    return _pool_rate(path, processes, limit, _warm_plain, _plain_range)


def _pool_rate(path, processes, limit, warm, work) -> float:
    import multiprocessing

    from icemap.io.sources import open_source
    from icemap.pipeline.local_engine import one_thread_each

    with open_source(path) as src:
        total = src.frame_count if limit is None else min(limit, src.frame_count)
    edges = np.linspace(0, total, processes + 1).round().astype(int)
    ctx = multiprocessing.get_context("spawn")
    with one_thread_each(), ProcessPoolExecutor(processes, mp_context=ctx) as pool:
        # one warm-up per process (each blocks until both have started)
        list(pool.map(warm, range(processes)))
        t = time.perf_counter()
        done = sum(pool.map(work, [str(path)] * processes, edges[:-1], edges[1:]))
        return done / (time.perf_counter() - t)


# ----------------------------------------------------------------------------- decode share
def decode_share(path: Path, frames: int = 90, analysed: int = 15) -> float:
    """Measured cost of decoding a frame without converting or analysing it (what a chunk
    that starts between keyframes pays for each frame before its start), as a share of a
    frame's whole work (decoding, conversion to BGR, the analysis); one thread, CPU time.
    The planner models it as ``icemap.pipeline.planner.DECODE_SHARE``."""
    import av
    import cv2

    from icemap.config import AnalysisConfig
    from icemap.core.adaptive import fit_background
    from icemap.core.frame import analyze_frame
    from icemap.pipeline.background import needs_model
    from icemap.pipeline.chunks import tune_allocator
    from icemap.pipeline.warmup import warm_up

    cv2.setNumThreads(1)
    tune_allocator()
    warm_up()
    decode = convert = analyse = 0.0
    n_conv = 0
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        stream.thread_count = 1
        t = time.thread_time()
        decoded = []
        for k, frame in enumerate(container.decode(stream)):
            if k >= frames:
                break
            if k % (frames // analysed) == 0:
                decoded.append(frame)
        decode = (time.thread_time() - t) / frames
    # the adaptive method compares each frame with the run's background model: fitted here
    # on the frames analysed (without one it would fit a model on every frame alone)
    config = AnalysisConfig()
    model = None
    if needs_model(config):
        model = fit_background([f.to_ndarray(format="bgr24") for f in decoded],
                               params=config.adaptive)
    for frame in decoded:
        t = time.thread_time()
        image = frame.to_ndarray(format="bgr24")
        t1 = time.thread_time()
        analyze_frame(image, config=config, model=model)
        convert += t1 - t
        analyse += time.thread_time() - t1
        n_conv += 1
    return decode / (decode + (convert + analyse) / n_conv)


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


def decode_fps(path: Path, processes: int, limit: int | None = None) -> float:
    """Frames/s of decoding and converting to BGR through icemap's frame source."""
    return _pool_rate(path, processes, limit, _warm, _decode_range)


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
import icemap.pipeline.planner as planner
plan = planner.plan
def planned(*args, **kwargs):
    kwargs["keyframes"] = None
    return plan(*args, **kwargs)
planner.plan = planned
from icemap.cli.main import cli
cli()
"""


def pipeline(path: Path, workers: int, out: Path, aligned: bool = False) -> dict[str, float]:
    import psutil

    import resource

    code = _ALIGNED_CHUNKS if aligned else "from icemap.cli.main import cli; cli()"
    cmd = [sys.executable, "-c", code, "analyze", str(path),
           "-o", str(out), "--workers", str(workers), "--no-report", "-q", "--overwrite",
           "--keep-chunks"]  # the chunk markers say when each chunk ran (idle workers)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t, started = time.perf_counter(), time.time()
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
    wall, ended = time.perf_counter() - t, time.time()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode:
        raise SystemExit(f"icemap analyze failed ({proc.returncode}): {' '.join(cmd)}")
    run = json.loads((out / "run.json").read_text())
    frames = run["frames"]["analysed"]
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    fit = run["timings"].get("model_fit_s") or 0.0
    first, last = chunk_span(out)
    return {"fps": run["timings"]["frames_per_s"], "fps_wall": frames / wall, "wall": wall,
            "rss_sum_mib": peak_sum / 2**20, "rss_max_mib": peak_max / 2**20,
            "frames": frames, "plan": chunk_plan(path, out),
            "cpu_ms": 1000 * cpu / frames, "fit_s": fit, "idle": idle_share(out, workers),
            "start_s": first - started - fit, "end_s": ended - last}


def chunk_span(out: Path) -> tuple[float, float]:
    """When the first chunk started and the last one ended (time.time()), from the markers."""
    marks = [json.loads(p.read_text())
             for p in (out / ".icemap" / "chunks").glob("*.done.json")]
    if not marks or "started" not in marks[0]:
        return float("nan"), float("nan")
    return (min(m["started"] for m in marks),
            max(m["started"] + m["wall_s"] for m in marks))


def idle_share(out: Path, workers: int) -> float:
    """Share of the workers' time idle between the first chunk's start and the last one's end
    (the chunk plan's imbalance), from the chunk markers."""
    marks = [json.loads(p.read_text())
             for p in (out / ".icemap" / "chunks").glob("*.done.json")]
    if not marks or "started" not in marks[0]:
        return float("nan")
    span = (max(m["started"] + m["wall_s"] for m in marks)
            - min(m["started"] for m in marks))
    return 1.0 - sum(m["wall_s"] for m in marks) / (workers * span) if span > 0 else 0.0


def chunk_plan(path: Path, out: Path) -> str:
    """The chunks a run used: how many, and how many start between keyframes."""
    info = json.loads((out / "run.json").read_text()).get("chunks") or {}
    return f"{info.get('count', '?')} ({info.get('chunks_between_keyframes', '?')})"


# ----------------------------------------------------------------------------- first run
def first_run(work: Path, clip: Path) -> dict[str, float]:
    """A fresh install as the README says, in a new virtual environment; the first and second
    ``icemap analyze`` of ``clip`` after it, and a first run without ``icemap warm-up``."""
    import shutil

    repo = Path(__file__).resolve().parents[1]
    venv = work / "first-run-venv"
    shutil.rmtree(venv, ignore_errors=True)
    out = {}
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    pip = [str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet"]
    subprocess.run([*pip, "-c", str(repo / "constraints.txt"), str(repo)], check=True,
                   stdout=subprocess.DEVNULL)
    out["install"] = time.perf_counter() - t
    icemap = str(venv / "bin" / "icemap")

    def timed(args, env=None):
        t = time.perf_counter()
        subprocess.run([icemap, *map(str, args)], check=True, env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return time.perf_counter() - t

    analyze = ["analyze", clip, "--workers", "2", "--no-report", "-q", "--overwrite", "-o"]
    out["warm-up"] = timed(["warm-up"])
    out["first"] = timed([*analyze, work / "first-run-1"])
    out["second"] = timed([*analyze, work / "first-run-2"])
    cold = {**os.environ, "NUMBA_CACHE_DIR": str(work / "first-run-cold-cache")}
    shutil.rmtree(cold["NUMBA_CACHE_DIR"], ignore_errors=True)
    out["cold first"] = timed([*analyze, work / "first-run-3"], cold)
    out["cold second"] = timed([*analyze, work / "first-run-4"], cold)
    out["compile_s"] = json.loads((work / "first-run-3" / "run.json").read_text())[
        "timings"]["compile_s"]
    return out


# ----------------------------------------------------------------------------- table
def _best(repeat: int):
    # The fastest of ``repeat`` runs (frames/s; for a pipeline run, by its frames/s).
    def run(measure):
        results = [measure() for _ in range(repeat)]
        return max(results, key=lambda r: r["fps"] if isinstance(r, dict) else r)

    return run


def stages_main(argv=None) -> None:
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
    parser.add_argument("--stages", action="store_true")
    args = parser.parse_args(argv)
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


# ----------------------------------------------------------------------------- main table
def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def main() -> None:
    if "--stages" in sys.argv[1:]:
        return stages_main()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path,
                        default=Path(tempfile.gettempdir()) / "icemap-throughput")
    parser.add_argument("--sizes", nargs="+", choices=list(SIZES), default=list(SIZES))
    parser.add_argument("--long", action="store_true", help="also the 10-minute clips")
    parser.add_argument("--no-sim", action="store_true", help="leave out the simulated clips")
    parser.add_argument("--only", nargs="+", metavar="WORD",
                        help="only clips whose label holds every WORD (e.g. kf 250)")
    parser.add_argument("--decode-frames", type=int, default=300,
                        help="frames of each clip the decode-only rate is measured on")
    parser.add_argument("--plain-frames", type=int, default=60,
                        help="frames of each clip the plain implementation's rate is measured "
                             "on (it takes about 10 times as long as icemap per frame)")
    parser.add_argument("--first-run", action="store_true",
                        help="also a fresh install in a temporary virtual environment (a few "
                             "minutes)")
    parser.add_argument("--stages", action="store_true",
                        help="the per-stage table instead (see its own --help)")
    parser.add_argument("--make-clips", action="store_true",
                        help="only make the clips missing from --work, and list them")
    args = parser.parse_args()
    if args.make_clips:
        for clip in ensure_clips(args.work, args.sizes, long=args.long, sim=not args.no_sim):
            print(f"{clip.label:<34} {clip.path}")
        return
    started = time.strftime("%Y-%m-%d %H:%M")
    load_before = _load()
    clips = ensure_clips(args.work, args.sizes, long=args.long, sim=not args.no_sim)
    if args.only:
        clips = [c for c in clips if all(w in c.label.split() for w in args.only)]
    # first (a few minutes): the new virtual environment and its runs go to a new folder
    # under the system's temporary directory, not --work
    first = (first_run(Path(tempfile.mkdtemp(prefix="icemap-first-run-")),
                       _ten_second(clips, args.work)) if args.first_run else None)
    if first:
        print(_first_line(first), file=sys.stderr, flush=True)
    rows = []
    for clip in clips:
        load = os.getloadavg()[0]
        dec = decode_fps(clip.path, 2, args.decode_frames)
        pl = plain_fps(clip.path, 2, args.plain_frames)
        run = pipeline(clip.path, 2, args.work / "run")
        run["share"] = decode_share(clip.path)
        rows.append((clip, dec, pl, run, load))
        print(("" if len(rows) > 1 else HEAD + "\n") + _row(clip, dec, pl, run, load),
              file=sys.stderr, flush=True)
    load_after = _load()

    import cv2
    import numba

    print(f"icemap throughput benchmark, {started}, {platform.machine()}, {os.cpu_count()} "
          f"CPUs, load average (1, 5, 15 min) {load_before} before, {load_after} after; "
          f"numba {numba.__version__}, OpenCV {cv2.__version__}")
    print(HEAD)
    for clip, dec, pl, run, load in rows:
        print(_row(clip, dec, pl, run, load))
    by_label = {clip.label: run for clip, _, _, run, _ in rows}
    for clip, _, _, run, _ in rows:
        if clip.length == "10 s":
            minute = by_label.get(clip.label.replace("10 s", "1 min"))
            if minute:
                print(f"{clip.label}: {run['fps_wall'] / minute['fps_wall']:.2f} of the 1-minute "
                      f"clip's rate (whole command)")
    if first:
        print(_first_line(first))


def _first_line(first: dict) -> str:
    return (f"first run after a fresh install (README), 10 s 720p clip: install "
            f"{first['install']:.0f} s, icemap warm-up {first['warm-up']:.1f} s; first analyze "
            f"{first['first']:.1f} s, second {first['second']:.1f} s "
            f"({first['first'] / first['second']:.2f}x); without warm-up: first "
            f"{first['cold first']:.1f} s (compiling {first['compile_s']:.1f} s), second "
            f"{first['cold second']:.1f} s ({first['cold first'] / first['cold second']:.2f}x)")


HEAD = (f"{'clip':<34}{'frames':>7}{'load':>6}{'decode':>8}{'plain':>7}{'icemap':>8}"
        f"{'run.json':>9}{'x plain':>8}{'/decode':>8}{'cpu ms':>7}{'start':>6}{'fit s':>6}"
        f"{'end':>5}{'idle':>6}{'share':>6}  chunks (between keyframes)")


def _row(clip: Clip, dec: float, pl: float, run: dict, load: float) -> str:
    return (f"{clip.label:<34}{run['frames']:>7}{load:>6.1f}{dec:>8.1f}{pl:>7.1f}"
            f"{run['fps_wall']:>8.1f}{run['fps']:>9.1f}{run['fps_wall'] / pl:>8.2f}"
            f"{run['fps_wall'] / dec:>8.2f}{run['cpu_ms']:>7.1f}{run['start_s']:>6.1f}"
            f"{run['fit_s']:>6.1f}{run['end_s']:>5.1f}{run['idle']:>6.1%}{run['share']:>6.2f}"
            f"  {run['plan']}")


def _ten_second(clips: list[Clip], work: Path) -> Path:
    for clip in clips:
        if clip.length == "10 s" and clip.size == "720p":
            return clip.path
    return next(c.path for c in ensure_clips(work, ["720p"], long=False, sim=False)
                if c.length == "10 s")


if __name__ == "__main__":
    main()
