"""Where a worker's time goes, and what quiet tiles save SURF; prints two tables.

    python benchmarks/where_time_goes.py [--work DIR]

Uses the benchmark videos of ``benchmarks/throughput.py`` (made there if missing):

- one 300-frame chunk (frames 300-600: two passes of the clip) of each 1-minute video, run by
  ``run_chunk`` in this process under cProfile after ``init_worker()``, as ms per frame of each
  stage (cumulative times, so a stage includes what it calls);
- SURF on each of the clip's 30 sampled frames (every 5th), with and without skipping quiet tiles
  (``fast_hessian(..., skip_quiet=...)``), the fastest of 5 runs each, one thread.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from throughput import CLIP_FRAMES, SIZES, ensure_videos  # noqa: E402

# (row label, how the function shows in cProfile's key)
STAGES = [
    ("decoding (libavcodec H.264)", "'decode' of 'av"),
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
    ("analyze_frame, in all", "(analyze_frame)"),
]


def chunk_profile(path: Path) -> dict[str, float]:
    from icemap.config import AnalysisConfig
    from icemap.io.sources import open_source
    from icemap.pipeline.chunks import Chunk, ChunkTask, run_chunk

    with open_source(path, threads=1) as src:
        index = src.index_state()
    work = tempfile.mkdtemp(prefix="icemap-profile-")

    def task(start: int, stop: int, cid: int) -> ChunkTask:
        return ChunkTask(chunk=Chunk(cid, start, stop), source=str(path), source_options={},
                         index=index, stride=1, config=AnalysisConfig(), mask=None,
                         work_dir=work)

    run_chunk(task(0, 10, 0))  # loads the numba kernels
    profile = cProfile.Profile()
    t = time.perf_counter()
    profile.enable()
    run_chunk(task(300, 600, 1))
    profile.disable()
    total = time.perf_counter() - t
    row = {label: 0.0 for label, _ in STAGES}
    for (file, line, func), (_, _, _, cumulative, _) in pstats.Stats(profile).stats.items():
        name = f"{file}:{line}({func})"
        for label, pattern in STAGES:
            if pattern in name:
                row[label] += 1000 * cumulative / 300
    row["total (run_chunk)"] = 1000 * total / 300
    return row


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path,
                        default=Path(tempfile.gettempdir()) / "icemap-throughput")
    args = parser.parse_args()
    from icemap.pipeline.chunks import init_worker

    init_worker()  # one OpenCV thread, allocator settings, kernels loaded: a worker
    videos = ensure_videos(args.work, long=False)
    cols = {name: chunk_profile(videos[name]) for name in SIZES}
    print(f"ms per frame, one process, {time.strftime('%Y-%m-%d %H:%M')}")
    print(f"{'':42s}" + "".join(f"{name:>10s}" for name in SIZES))
    for label in cols["720p"]:
        print(f"{label:42s}" + "".join(f"{cols[name][label]:10.2f}" for name in SIZES))
    for name in SIZES:
        rows = surf_per_frame(args.work / f"clip-{name}.mp4")
        quiet, full = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
        print(f"\nSURF per clip frame, {name}: ms with quiet tiles / without / keypoints")
        print(" ".join(f"{q:.1f}/{f:.1f}/{n}" for q, f, n in rows))
        print(f"mean {quiet.mean():.2f} ms with quiet tiles, {full.mean():.2f} ms without")


if __name__ == "__main__":
    main()
