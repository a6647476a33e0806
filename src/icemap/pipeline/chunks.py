"""Work units of a mission analysis: a range of frames, analysed and written atomically.

A chunk is a half-open range of source frame indices. A worker (a local process or a Dask
worker) opens the source itself, decodes the chunk frame-exactly, runs the four algorithms on
every selected frame and writes two small Parquet tables plus a ``.done.json`` marker under
``OUT/.icemap/chunks``; the marker is written last, so a chunk is either finished or absent.
"""

from __future__ import annotations

import ctypes
import functools
import json
import logging
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from icemap.config import AnalysisConfig
from icemap.io.atomic import atomic_path, write_json
from icemap.methods import model_methods
from icemap.pipeline.planner import Chunk
from icemap.schema import chunk_columns

if TYPE_CHECKING:
    import pandas as pd

logger = logging.getLogger(__name__)

# Frames between two progress reports of a chunk.
_TICK_FRAMES = 4


@dataclass(frozen=True)
class ChunkTask:
    """Everything a worker needs to analyse one chunk, picklable for processes and Dask."""

    chunk: Chunk
    source: str
    source_options: dict[str, Any]
    index: Any
    stride: int
    config: AnalysisConfig
    mask: str | None
    work_dir: str
    model: str | None = None  # the run's background model file (OUT/.icemap), when fitted


def init_worker(warm: bool = True) -> None:
    """Process set-up: one thread per library, allocator settings; with ``warm``, everything a
    chunk needs is loaded now (see :func:`warm_up`)."""
    # Ctrl-C reaches the whole process group: the parent stops the run, workers just end.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import cv2

    cv2.setNumThreads(1)
    tune_allocator()
    if warm:
        warm_up()


def warm_up() -> bool:
    """Import what a chunk needs and load the numba kernels from their cache (about 1 s in
    all), compiling them first when this is the first run (:mod:`icemap.pipeline.warmup`): a worker
    started early does this while the parent still reads its inputs, instead of on its first
    chunk. Returns whether it compiled."""
    import pandas  # noqa: F401
    import pyarrow.parquet  # noqa: F401

    import icemap.io.sources  # noqa: F401
    from icemap.pipeline.warmup import warm_up as compile_or_load

    return compile_or_load()


def tune_allocator() -> None:
    """glibc malloc settings that keep frame-sized buffers instead of returning them to the OS
    after every frame (measured to halve GFTT's time; docs/performance.md)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    m_trim_threshold, m_top_pad, m_mmap_threshold = -1, -2, -3
    libc.mallopt(m_mmap_threshold, 32 << 20)
    libc.mallopt(m_trim_threshold, 1 << 30)
    libc.mallopt(m_top_pad, 64 << 20)


@functools.lru_cache(maxsize=4)
def _load_mask(path: str | None, shape: tuple[int, int]):
    if path is None:
        return None
    from icemap.io.masks import load_mask

    return load_mask(path, shape)


def chunk_paths(work_dir: str | Path, chunk: Chunk) -> dict[str, Path]:
    base = Path(work_dir) / chunk.name
    return {"frames": base.with_suffix(".frames.parquet"),
            "detections": base.with_suffix(".detections.parquet"),
            "done": base.with_suffix(".done.json")}


def chunk_done(work_dir: str | Path, chunk: Chunk) -> bool:
    """Whether this chunk's tables are complete: its marker exists and covers the same frames
    (a marker from a run planned differently, e.g. by another icemap version, does not count)."""
    marker = chunk_paths(work_dir, chunk)["done"]
    try:
        summary = json.loads(marker.read_text())
    except (OSError, ValueError):
        return False
    return (summary.get("start"), summary.get("stop")) == (chunk.start, chunk.stop)


def run_chunk(task: ChunkTask, on_frames: Callable[[int], Any] | None = None
              ) -> dict[str, Any]:
    """Analyse one chunk and write its tables; return its summary (frames, skipped).

    ``on_frames(n)`` is called every few frames with the frames done since the last call.
    """
    from icemap.core.frame import analyze_frame
    from icemap.io.sources import open_source
    from icemap.pipeline.background import frame_mask, load_model

    chunk = task.chunk
    started, cpu = time.time(), time.process_time()
    frames, detections = [], []
    done_since_tick = 0
    with open_source(task.source, index=task.index, threads=1, **task.source_options) as src:
        model = load_model(task.model, task.config.pipeline.auto_mask)
        mask = frame_mask(model, _load_mask(task.mask, (src.height, src.width)),
                          task.config.pipeline.auto_mask)
        # the model goes to the methods that score against it; the others only see its mask
        # (auto_mask all)
        with_model = ({"model": model} if model_methods(task.config.pipeline.methods)
                      and model is not None else {})
        for index, time_s, frame in src.read_range(chunk.start, chunk.stop, task.stride):
            result = analyze_frame(frame, mask=mask, config=task.config, **with_model)
            frames.append(dict(frame=index, time_s=time_s, **result.as_record()))
            records = result.detection_records()
            for rec, lab in zip(records, box_colours(frame, records)):
                detections.append(dict(frame=index, time_s=time_s, **rec, **lab))
            done_since_tick += 1
            if on_frames is not None and done_since_tick >= _TICK_FRAMES:
                on_frames(done_since_tick)
                done_since_tick = 0
        skipped = [(int(i), str(why)) for i, why in src.skipped]
    if on_frames is not None and done_since_tick:
        on_frames(done_since_tick)
    import pandas as pd

    paths = chunk_paths(task.work_dir, chunk)
    # The merge relies on these columns even for empty chunks.
    methods = task.config.pipeline.methods
    frame_df = pd.DataFrame(frames)
    frame_df = frame_df.reindex(columns=list(dict.fromkeys(chunk_columns("frames", methods)
                                                           + list(frame_df))))
    det_df = pd.DataFrame(detections).reindex(columns=chunk_columns("detections", methods))
    for df, path in ((frame_df, paths["frames"]), (det_df, paths["detections"])):
        with atomic_path(path) as tmp:
            df.to_parquet(tmp, index=False)
    # when, where and how long: what the benchmarks read (workers' busy time, imbalance)
    summary = dict(chunk=chunk.id, start=chunk.start, stop=chunk.stop, frames=len(frames),
                   detections=len(detections), skipped=skipped, pid=os.getpid(),
                   started=round(started, 3), wall_s=round(time.time() - started, 3),
                   cpu_s=round(time.process_time() - cpu, 3))
    write_json(paths["done"], summary, indent=1)
    return summary


def box_colours(frame: np.ndarray, boxes: list[dict[str, Any]]) -> list[dict[str, float]]:
    """The mean colour of each detection's box, in CIELAB (``mean_l`` 0..100, ``mean_a``,
    ``mean_b``): what a revisit compares to tell the same object from another one."""
    if not boxes:
        return []
    import cv2

    pixels = [frame[max(b["y0"], 0):b["y1"], max(b["x0"], 0):b["x1"]].reshape(-1, 3)
              for b in boxes]
    means = np.array([p.mean(0) if len(p) else (0, 0, 0) for p in pixels], np.float32)
    lab = cv2.cvtColor((means / 255.0).reshape(-1, 1, 3), cv2.COLOR_BGR2LAB).reshape(-1, 3)
    return [dict(mean_l=float(l_), mean_a=float(a), mean_b=float(b)) if len(p) else
            dict(mean_l=np.nan, mean_a=np.nan, mean_b=np.nan)
            for (l_, a, b), p in zip(lab, pixels)]


def load_chunk(work_dir: str | Path, chunk: Chunk) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    import pandas as pd

    paths = chunk_paths(work_dir, chunk)
    summary = json.loads(paths["done"].read_text())
    return (pd.read_parquet(paths["frames"]), pd.read_parquet(paths["detections"]), summary)
