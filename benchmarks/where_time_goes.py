"""Where the time of ``icemap analyze`` goes, in CPU time (ratios hold on a busy machine).

    python benchmarks/where_time_goes.py [--work DIR] [--sizes 720p 1080p] [--clip PATH ...]
    python benchmarks/where_time_goes.py --surf-tiles     # what quiet tiles save SURF

For each clip (default: the textured H.264 1-minute clips of ``benchmarks/throughput.py`` with
a keyframe every 250 frames, made there if missing), with the default methods:

- **the whole command** ``icemap analyze CLIP -o OUT --workers 2 --no-report -q``: its wall
  time cut into phases (start-up to the fit pass, the fit pass, the chunks, the merge and the
  tables), from run.json and the chunk markers (each chunk records when it started, its wall
  and CPU time and its process); the workers' idle share while chunks run (the planner's
  imbalance and the wait for the last chunk); the CPU time of all processes together, of the
  chunks and of the rest (the parent, the workers' start-up), per frame;
- **a worker's CPU time per frame by stage**: one 300-frame chunk (frames 300-600) through
  ``run_chunk`` in this process under cProfile with a CPU clock (cumulative: a stage includes
  what it calls), after ``init_worker()`` and with the run's background model fitted as the
  pipeline fits it; and the fit pass itself (reading its sample, fitting).

``--surf-tiles`` lists SURF on the simulated clip's frames with and without skipping quiet
tiles (``fast_hessian(..., skip_quiet=...)``), the fastest of 5 runs each, one thread.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from throughput import CLIP_FRAMES, SIZES, ensure_clips, ensure_videos  # noqa: E402

# (row label, how the function shows in cProfile's key)
STAGES = [
    ("decoding (libavcodec)", "'decode' of 'av"),
    ("conversion to BGR (to_ndarray)", "to_ndarray"),
    ("SURF, in all (fast_hessian)", "(fast_hessian)"),
    ("- middle layers' det(H) (_layer_det)", "(_layer_det)"),
    ("- candidates, neighbours, interpolation", "(_find_maxima)"),
    ("- phase splits, octaves 1-3 (_halve)", "(_halve)"),
    ("GFTT (good_features)", "(good_features)"),
    ("grey (to_gray)", "(to_gray)"),
    ("HSV planes, non-ice mask (hue_planes)", "(hue_planes)"),
    ("hue anomalies, both (_hue_anomalies)", "(_hue_anomalies)"),
    ("point cover (cover_of_keypoints)", "(cover_of_keypoints)"),
    ("point anomalies", "(point_anomalies)"),
    ("adaptive, in all (adaptive_method)", "(adaptive_method)"),
    ("- cells: CIELAB, texture (_cells)", "(_cells)"),
    ("- novelty kernel (cell_novelty)", "(cell_novelty)"),
    ("- scene kinds around (_kinds_around)", "(_kinds_around)"),
    ("- regions (_components)", "(_components)"),
    ("analyze_frame, in all", "(analyze_frame)"),
    ("detection box colours (box_colours)", "(box_colours)"),
    ("chunk tables (Parquet)", "(to_parquet)"),
]
CHUNK = (300, 600)


# ----------------------------------------------------------------------------- whole command
def command_profile(path: Path, out: Path, workers: int = 2) -> dict[str, float]:
    """Phases and CPU time of one ``icemap analyze`` run of ``path`` (see the module doc)."""
    cmd = [sys.executable, "-c", "from icemap.cli.main import cli; cli()", "analyze",
           str(path), "-o", str(out), "--workers", str(workers), "--no-report", "-q",
           "--overwrite", "--keep-chunks"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.time()
    subprocess.run(cmd, check=True)
    t1 = time.time()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    run = json.loads((out / "run.json").read_text())
    frames = run["frames"]["analysed"]
    marks = [json.loads(p.read_text())
             for p in sorted((out / ".icemap" / "chunks").glob("*.done.json"))]
    first = min(m["started"] for m in marks)
    last = max(m["started"] + m["wall_s"] for m in marks)
    busy = sum(m["wall_s"] for m in marks)
    chunk_cpu = sum(m["cpu_s"] for m in marks)
    span = last - first
    fit = run["timings"].get("model_fit_s") or 0.0
    per_worker = {}
    for m in marks:
        per_worker[m["pid"]] = per_worker.get(m["pid"], 0.0) + m["wall_s"]
    return {
        "frames": frames, "wall": t1 - t0, "fps": frames / (t1 - t0),
        "start-up": first - t0 - fit, "fit pass": fit, "chunks": span, "merge, tables": t1 - last,
        "idle": 1 - busy / (workers * span),
        "busiest": max(per_worker.values()) / span,
        "cpu ms/frame": 1000 * cpu / frames, "chunk cpu ms/frame": 1000 * chunk_cpu / frames,
        "other cpu ms/frame": 1000 * (cpu - chunk_cpu) / frames,
        "cpu share": cpu / (workers * (t1 - t0)), "chunks n": len(marks),
    }


COMMAND_ROWS = [
    ("frames", "frames", "{:.0f}"),
    ("whole command, wall s", "wall", "{:.1f}"),
    ("  frames/s", "fps", "{:.1f}"),
    ("  start-up (to the fit pass), s", "start-up", "{:.1f}"),
    ("  fit pass, s", "fit pass", "{:.1f}"),
    ("  chunks (first start to last end), s", "chunks", "{:.1f}"),
    ("  merge and tables, s", "merge, tables", "{:.1f}"),
    ("workers idle while chunks run", "idle", "{:.1%}"),
    ("busiest worker busy share of that", "busiest", "{:.1%}"),
    ("CPU, all processes, ms/frame", "cpu ms/frame", "{:.1f}"),
    ("  in chunks, ms/frame", "chunk cpu ms/frame", "{:.1f}"),
    ("  outside chunks (parent, start-up), ms/frame", "other cpu ms/frame", "{:.1f}"),
    ("CPU used / (2 cores x wall)", "cpu share", "{:.1%}"),
    ("chunks", "chunks n", "{:.0f}"),
]


# ----------------------------------------------------------------------------- one worker
def chunk_profile(path: Path) -> dict[str, float]:
    """CPU ms per frame of each stage of a 300-frame chunk, and of the fit pass."""
    from icemap.config import AnalysisConfig
    from icemap.io.sources import open_source
    from icemap.pipeline.background import fit_run_model, needs_model
    from icemap.pipeline.chunks import Chunk, ChunkTask, run_chunk

    config = AnalysisConfig()
    work = Path(tempfile.mkdtemp(prefix="icemap-profile-"))
    row = {}
    model = None
    with open_source(path, threads=1) as src:
        index = src.index_state()
        first, stop = min(CHUNK[0], src.frame_count // 2), min(CHUNK[1], src.frame_count)
        if needs_model(config):
            profile = cProfile.Profile(time.process_time)
            t = time.process_time()
            profile.enable()
            fitted = fit_run_model(src, work, config=config, start=0, stop=src.frame_count,
                                   stride=1, source_desc={"sha256": "profile"}, mask=None,
                                   mask_digest=None, resume=False)
            profile.disable()
            model = fitted.path
            stats = _cumulative(profile)
            row["fit pass, s"] = time.process_time() - t
            row["- reading the sample, s"] = _pick(stats, "(_read)")
            row["- of it decoding, s"] = _pick(stats, "'decode' of 'av")
            row["- fitting (fit_background), s"] = _pick(stats, "(fit_background)")
            row["- sample frames"] = len(fitted.sample)

    def task(start: int, stop: int, cid: int) -> ChunkTask:
        return ChunkTask(chunk=Chunk(cid, start, stop), source=str(path), source_options={},
                         index=index, stride=1, config=config, mask=None,
                         work_dir=str(work / "chunks"), model=model)

    (work / "chunks").mkdir()
    run_chunk(task(0, 10, 0))  # loads the numba kernels and the model
    profile = cProfile.Profile(time.process_time)
    t = time.process_time()
    profile.enable()
    run_chunk(task(first, stop, 1))
    profile.disable()
    total = time.process_time() - t
    n = stop - first
    stats = _cumulative(profile)
    for label, pattern in STAGES:
        row[label] = 1000 * _pick(stats, pattern) / n
    row["run_chunk, in all"] = 1000 * total / n
    row["decoding share of run_chunk"] = row["decoding (libavcodec)"] / row["run_chunk, in all"]
    return row


def _cumulative(profile) -> dict[str, float]:
    return {f"{file}:{line}({func})": cumulative for (file, line, func), (_, _, _, cumulative, _)
            in pstats.Stats(profile).stats.items()}


def _pick(stats: dict[str, float], pattern: str) -> float:
    return sum(v for name, v in stats.items() if pattern in name)


# ----------------------------------------------------------------------------- SURF tiles
def surf_per_frame(clip: Path) -> list[tuple[float, float, int]]:
    import cv2

    from icemap.core.fasthessian import fast_hessian
    from icemap.io.sources import open_source

    with open_source(clip) as src:
        grays = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY)
                 for _, _, f in src.read_range(0, CLIP_FRAMES, CLIP_FRAMES // 30)]
    fast_hessian(grays[0])
    fast_hessian(grays[0], skip_quiet=False)

    def best(gray, skip):
        times = []
        for _ in range(5):
            t = time.thread_time()
            kps = fast_hessian(gray, skip_quiet=skip)
            times.append(time.thread_time() - t)
        return 1000 * min(times), len(kps)

    out = []
    for gray in grays:
        (quiet_ms, n), (full_ms, _) = best(gray, True), best(gray, False)
        out.append((quiet_ms, full_ms, n))
    return out


def _print(title: str, cols: dict[str, dict], rows) -> None:
    print(title)
    print(f"{'':48s}" + "".join(f"{name:>12s}" for name in cols))
    for label, key, fmt in rows:
        print(f"{label:48s}" + "".join(
            f"{fmt.format(col[key]):>12s}" if key in col else f"{'':>12s}"
            for col in cols.values()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path,
                        default=Path(tempfile.gettempdir()) / "icemap-throughput")
    parser.add_argument("--sizes", nargs="+", choices=list(SIZES), default=list(SIZES))
    parser.add_argument("--clip", type=Path, nargs="+", help="these videos instead")
    parser.add_argument("--no-command", action="store_true",
                        help="only a worker's stages (not the whole command)")
    parser.add_argument("--surf-tiles", action="store_true")
    args = parser.parse_args()
    from icemap.pipeline.chunks import init_worker

    init_worker()  # one OpenCV thread, allocator settings, kernels loaded: a worker
    if args.surf_tiles:
        ensure_videos(args.work, long=False)
        for name in args.sizes:
            rows = surf_per_frame(args.work / f"clip-{name}.mp4")
            quiet, full = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
            print(f"\nSURF per clip frame, {name}: ms with quiet tiles / without / keypoints")
            print(" ".join(f"{q:.1f}/{f:.1f}/{n}" for q, f, n in rows))
            print(f"mean {quiet.mean():.2f} ms with quiet tiles, {full.mean():.2f} ms without")
        return
    if args.clip:
        clips = {p.stem: p for p in args.clip}
    else:
        clips = {c.size: c.path for c in ensure_clips(args.work, args.sizes, long=False,
                                                      sim=False)
                 if c.codec == "h264" and c.gop == 250 and c.length == "1 min"}
    import os

    load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    started = time.strftime("%Y-%m-%d %H:%M")
    if not args.no_command:
        whole = {name: command_profile(path, args.work / f"profile-{name}")
                 for name, path in clips.items()}
    stages = {name: chunk_profile(path) for name, path in clips.items()}
    print(f"where the time goes, {started}, load average {load} before, "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())} after")
    if not args.no_command:
        _print("\nthe whole command, icemap analyze --workers 2 --no-report", whole,
               COMMAND_ROWS)
    keys = list(next(iter(stages.values())))
    _print(f"\none worker, CPU ms per frame (frames {CHUNK[0]}-{CHUNK[1]}); the fit pass in CPU s",
           stages, [(k, k, "{:.3f}" if "share" in k else "{:.2f}") for k in keys])


if __name__ == "__main__":
    main()
