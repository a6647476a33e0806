"""Cost of each per-frame algorithm at 720p and 1080p: prints one table (ms per frame), in CPU
time and in wall time.

The `adaptive` row is icemap's own method on the same frame (its per-run fit not included);
`adaptive %` is its cost as a share of the four paper algorithms ("all four": `analyze_frame`
with the paper's three anomaly methods, as the paper has them, without `adaptive`).

    python benchmarks/algorithms.py [--repeat 20]

Frames are textured under-ice-like scenes made here (blue ice with bright and dark platelets,
a few coloured blobs), so the keypoint counts are realistic for platelet ice. Single thread, as
in a pipeline worker. Each figure is the median of ``--repeat`` calls (those of "all four" and
``adaptive`` taking turns, so that the share is measured under one load); CPU time
(``time.process_time``: this process's CPU, whatever else runs on the machine) is the one to
compare on a shared machine, wall time (``time.perf_counter``) grows with the machine's load.
The load average is printed with the table.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import cv2
import numpy as np

from icemap.config import AnalysisConfig
from icemap.core.adaptive import adaptive_anomalies, fit_background
from icemap.core.color import _hue_anomalies, hue_planes, nonice_pct_of
from icemap.core.features import all_points, gftt_keypoints, surf_keypoints, to_gray
from icemap.core.frame import analyze_frame
from icemap.core.points import point_anomalies
from icemap.core.texture import cover_of_keypoints
from icemap.pipeline.chunks import tune_allocator

PAPER_METHODS = ("points", "hue-peaks", "hue-threshold")


def scene(width: int, height: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = np.zeros((height, width, 3), np.uint8)
    base[:] = (190, 120, 40)
    shade = cv2.GaussianBlur(rng.normal(0, 1, (height // 8, width // 8)), (0, 0), 6)
    shade = cv2.resize(shade, (width, height))
    img = base.astype(np.float32) * (1 + 0.25 * shade[..., None] / max(shade.std(), 1e-6))
    n = int(width * height / 900)  # platelets
    for _ in range(n):
        x, y = rng.integers(0, width), rng.integers(0, height)
        a, b = rng.integers(4, 14), rng.integers(2, 6)
        tone = rng.choice([0.7, 1.25])
        cv2.ellipse(img, (int(x), int(y)), (int(a), int(b)), float(rng.uniform(0, 180)), 0, 360,
                    tuple(float(c) * tone for c in base[0, 0]), -1)
    for _ in range(3):  # coloured sponges
        x, y = rng.integers(50, width - 50), rng.integers(50, height - 50)
        cv2.circle(img, (int(x), int(y)), int(rng.integers(10, 30)), (20, 200, 230), -1)
    img = cv2.GaussianBlur(img, (3, 3), 0) + rng.normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def timed(fn, repeat: int) -> tuple[float, float]:
    """(CPU, wall) ms of one call: medians of ``repeat`` calls after one to warm up (numba
    compile, caches)."""
    return timed_together([fn], repeat)[0]


def timed_together(fns, repeat: int) -> list[tuple[float, float]]:
    """:func:`timed` for each of ``fns``, their calls taking turns: a ratio of two is measured
    under the same load."""
    for fn in fns:
        fn()
    cpu, wall = [[] for _ in fns], [[] for _ in fns]
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            c, t = time.process_time(), time.perf_counter()
            fn()
            wall[k].append(time.perf_counter() - t)
            cpu[k].append(time.process_time() - c)
    return [(1000 * statistics.median(c), 1000 * statistics.median(w)) for c, w in zip(cpu, wall)]


def measure(width: int, height: int, repeat: int) -> dict[str, tuple[float, float]]:
    config = AnalysisConfig()
    paper = config.with_values(pipeline__methods=PAPER_METHODS)
    frame = scene(width, height)
    gray = to_gray(frame)
    gftt = gftt_keypoints(gray, None, config.gftt)
    surf = surf_keypoints(gray, None, config.surf)
    planes = hue_planes(frame, None, config.color)
    points = all_points(gftt, surf)
    row = {
        "grey": timed(lambda: to_gray(frame), repeat),
        "GFTT": timed(lambda: gftt_keypoints(gray, None, config.gftt), repeat),
        "SURF det.": timed(lambda: surf_keypoints(gray, None, config.surf), repeat),
        "texture": timed(lambda: cover_of_keypoints(gftt, surf, gray.shape, None, config.texture,
                                              False), repeat),
        "points": timed(lambda: point_anomalies(points, shape=gray.shape,
                                                params=config.points), repeat),
        "HSV+masks": timed(lambda: hue_planes(frame, None, config.color), repeat),
        "non-ice %": timed(lambda: nonice_pct_of(planes), repeat),
        "hue-peaks": timed(lambda: _hue_anomalies(planes, "hue-peaks", config.hue), repeat),
        "hue-thresh": timed(lambda: _hue_anomalies(planes, "hue-threshold", config.hue),
                            repeat),
    }
    # adaptive, given the grey plane the four already computed, against a model fitted on a
    # few frames of the same kind of scene (the fit is once per run, not per frame); timed
    # taking turns with the four, so that its share is measured under one load
    model = fit_background([scene(width, height, seed) for seed in range(1, 5)],
                           params=config.adaptive)
    row["all four"], row["adaptive"] = timed_together(
        [lambda: analyze_frame(frame, config=paper),
         lambda: adaptive_anomalies(frame, model=model, params=config.adaptive, gray=gray)], repeat)
    row["adaptive %"] = tuple(100 * a / p for a, p in zip(row["adaptive"], row["all four"]))
    row["n_gftt"], row["n_surf"] = (len(gftt),) * 2, (len(surf),) * 2
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    tune_allocator()
    load = os.getloadavg()
    rows = {f"{w}x{h}": measure(w, h, args.repeat) for w, h in ((1280, 720), (1920, 1080))}
    keys = list(next(iter(rows.values())))
    print("load average (1, 5, 15 min) " + " ".join(f"{v:.2f}" for v in load) + " before, "
          + " ".join(f"{v:.2f}" for v in os.getloadavg()) + f" after; median of {args.repeat}")
    print(f"{'ms per frame':<14}" + "".join(f"{name + ' ' + clock:>16}" for name in rows
                                            for clock in ("CPU", "wall")))
    for key in keys:
        cells = "".join(f"{v:>16.0f}" if key.startswith("n_") else f"{v:>16.2f}"
                        for r in rows.values() for v in r[key])
        print(f"{key:<14}{cells}")
    print(f"{'frames/s':<14}" + "".join(f"{1000 / v:>16.1f}" for r in rows.values()
                                        for v in r["all four"]))


if __name__ == "__main__":
    main()
