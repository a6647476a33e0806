"""One input of a run, opened, checked and cut into chunk tasks: the :class:`MissionPlan` every
later step (engines, merge, mapping, outputs) reads instead of long argument lists."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from icemap.config import AnalysisConfig
from icemap.errors import InputError
from icemap.io.readers import READERS
from icemap.pipeline.chunks import Chunk, ChunkTask, chunk_done
from icemap.pipeline.options import AnalyzeOptions
from icemap.pipeline.planner import decode_share_of, stored_or_new
from icemap.pipeline.resume import (STATE_DIR, check_out, finished, fingerprint, prepare_out,
                                    record_plan, resume_conflict)

__all__ = ["AnalyzeOptions", "MissionPlan", "check_dive_name", "count_selected", "load_navigation", "open_mission",
           "plan_mission", "select_frames"]

logger = logging.getLogger(__name__)


@dataclass
class MissionPlan:
    """One input of a run: opened and checked, then (after :func:`plan_mission`) its chunks."""

    source_path: Path
    out: Path
    config: AnalysisConfig
    opts: AnalyzeOptions
    source: Any            # the FrameSource, closed once planned; its size and rate remain
    source_desc: dict[str, Any]
    source_options: dict[str, Any]
    nav: Any
    video_start: datetime | None
    start: int
    stop: int
    selected: int
    fingerprint: dict[str, Any]
    chunks: list[Chunk] = field(default_factory=list)
    tasks: list[ChunkTask] = field(default_factory=list)
    done_frames: int = 0
    model: Any = None      # the run's background model (RunModel), once fitted
    finished: bool = False   # resuming a run that had finished: its outputs stand
    chunk_plan: Any = None   # the ChunkPlan (planner.py) the chunks come from

    @property
    def work(self) -> Path:
        """The folder of the chunk files."""
        return self.out / STATE_DIR / "chunks"


def select_frames(times: np.ndarray, *, start_s: float | None, end_s: float | None
                  ) -> tuple[int, int]:
    """Source index range ``[start, stop)`` of the frames timed within ``start_s..end_s``."""
    n = len(times)
    start = 0 if start_s is None else int(np.searchsorted(times, start_s, "left"))
    stop = n if end_s is None else int(np.searchsorted(times, end_s, "right"))
    if start >= stop:
        span = f"{times[0]:.3f}..{times[-1]:.3f} s" if n else "no frames"
        raise InputError(f"`start_s`/`end_s` select no frame: the source spans {span}")
    return start, stop


def first_multiple(start: int, stride: int) -> int:
    """The first multiple of ``stride`` at or after ``start``."""
    return -(-start // stride) * stride


def count_selected(start: int, stop: int, stride: int) -> int:
    """Frames of ``[start, stop)`` whose index is a multiple of ``stride``."""
    first = first_multiple(start, stride)
    return max(0, (stop - 1 - first) // stride + 1) if stop > first else 0


def file_digest(path: Path) -> str:
    from icemap.io.sources import sha256_file

    return sha256_file(path)


def open_mission(source_path, out: str | Path, *, config: AnalysisConfig,
                 options: AnalyzeOptions) -> MissionPlan:
    """Open and check one input (source, mask, navigation) and its output folder.

    ``source_path``: a path, or with ``options.dive`` the list of the dive's segment files in
    order (one source, one time line: :mod:`icemap.io.segments`). Writes nothing, so a batch
    can check all its inputs before it starts any of them.
    """
    from icemap.io.masks import load_mask
    from icemap.io.sources import open_source

    opts = options
    out = Path(out)
    if opts.stride < 1:
        raise InputError(f"`stride` must be >= 1, got {opts.stride}")
    source_options = {}
    if opts.fps is not None:
        source_options["fps"] = opts.fps
    if opts.times is not None:
        source_options["times"] = str(opts.times)
    if opts.image_topic is not None:
        source_options["image_topic"] = opts.image_topic
    if opts.exif_utc_offset is not None:
        source_options["exif_utc_offset"] = opts.exif_utc_offset
    # the parent decodes only the background model's sample, while the workers wait for the
    # chunks: with every core (decoded frames are the same with any number of threads)
    if opts.dive is not None:
        check_dive_name(opts.dive)
        source = open_source(list(source_path), dive=opts.dive,
                             threads=min(os.cpu_count() or 1, 4))
        source_path = source.path
    else:
        source = open_source(source_path, threads=min(os.cpu_count() or 1, 4),
                             **source_options)
    if READERS[source.kind].index_is_enough:  # its index holds all a worker needs
        source_options = {}
    mask_digest = None
    if opts.mask is not None:
        load_mask(opts.mask, (source.height, source.width))  # fail early on a wrong size
        mask_digest = file_digest(Path(opts.mask))
    video_start = opts.video_start or source.start_time
    nav = load_navigation(source, opts, config, video_start)
    times = source.frame_times()
    start, stop = select_frames(times, start_s=opts.start_s, end_s=opts.end_s)
    if nav is not None:
        nav.check_overlap(times[first_multiple(start, opts.stride):stop:opts.stride])
    check_out(out, resume=opts.resume, overwrite=opts.overwrite)
    source_desc = source.describe(hash=True)
    fp = fingerprint(source_desc, config, stride=opts.stride, start=start, stop=stop,
                     mask_digest=mask_digest)
    resume_conflict(out / STATE_DIR, fp, opts.resume)
    return MissionPlan(source_path=Path(source_path), out=out, config=config, opts=opts,
                       source=source, source_desc=source_desc, source_options=source_options,
                       nav=nav, video_start=video_start, start=start, stop=stop,
                       selected=count_selected(start, stop, opts.stride), fingerprint=fp)


def check_dive_name(name: str) -> None:
    """A dive's name names its output folder in a batch: one plain folder name."""
    if not name.strip() or name in (".", "..") or any(c in name for c in "/\\"):
        raise InputError(f"dive name {name!r} cannot name a folder: use letters, digits, '-' "
                         f"and '_'")


def load_navigation(source, opts: AnalyzeOptions, config: AnalysisConfig, video_start):
    """The run's navigation: a CSV (``--nav``), a bag's topic (``--nav-topic``), an image
    folder's EXIF GPS, or None."""
    if opts.nav is not None and opts.nav_topic is not None:
        raise InputError("give the navigation either as `nav` (a CSV) or as `nav_topic` of "
                         "the bag, not both")
    if opts.nav is not None:
        from icemap.io.nav import load_nav

        return load_nav(opts.nav, params=config.nav, video_start=video_start,
                        nav_offset_s=opts.nav_offset_s,
                        altitude_as_range=config.camera.model == "down")
    reader = READERS[source.kind]
    if opts.nav_topic is not None and "nav_topic" not in reader.nav_options:
        raise InputError(f"`nav_topic` reads navigation from a ROS bag, but {source.path} is "
                         f"not one: give the navigation as `nav` (a CSV)")
    if reader.navigation is None:
        return None
    return reader.navigation(source, nav_topic=opts.nav_topic, params=config.nav,
                             video_start=video_start, nav_offset_s=opts.nav_offset_s)


def plan_mission(plan: MissionPlan, progress=None) -> MissionPlan:
    """Prepare the output folder, fit the run's background model when a method needs one, and
    list the chunk tasks still to do (all but finished ones when resuming). ``progress``: a
    :class:`~icemap.pipeline.run.Progress` (its ``stage`` hears of the fit)."""
    from icemap.pipeline.background import fit_run_model, needs_model

    opts = plan.opts
    if opts.resume and finished(plan.out, plan.fingerprint):
        plan.source.close()
        plan.finished, plan.done_frames = True, plan.selected
        return plan
    prepare_out(plan.out, resume=opts.resume, overwrite=opts.overwrite)
    record_plan(plan.out / STATE_DIR, plan.fingerprint, opts.resume)
    if needs_model(plan.config):
        from icemap.io.masks import load_mask

        user = (None if opts.mask is None
                else load_mask(opts.mask, (plan.source.height, plan.source.width)) != 0)
        plan.model = fit_run_model(plan.source, plan.out, config=plan.config, start=plan.start,
                                   stop=plan.stop, stride=opts.stride,
                                   source_desc=plan.source_desc, mask=user,
                                   mask_digest=plan.fingerprint["mask"], resume=opts.resume,
                                   progress=progress)
    work = plan.work
    # chunks on keyframes, or between them where that keeps the workers busy (planner.py);
    # a resumed run continues with the plan it stored
    keyframes = getattr(plan.source, "keyframe_indices", None)
    plan.chunk_plan = stored_or_new(
        plan.out / STATE_DIR, resume=opts.resume, start=plan.start, stop=plan.stop,
        stride=opts.stride, chunk_frames=plan.config.pipeline.chunk_frames,
        keyframes=None if keyframes is None else keyframes(), workers=opts.workers,
        decode_share=decode_share_of(getattr(plan.source, "codec", None)))
    chunks = plan.chunk_plan.chunks
    index = plan.source.index_state()
    plan.source.close()
    todo = [c for c in chunks if not (opts.resume and chunk_done(work, c))]
    plan.chunks = chunks
    plan.tasks = [ChunkTask(chunk=c, source=str(plan.source_path),
                            source_options=plan.source_options, index=index,
                            stride=opts.stride, config=plan.config,
                            mask=None if opts.mask is None else str(opts.mask),
                            work_dir=str(work),
                            model=None if plan.model is None else plan.model.path)
                  for c in todo]
    plan.done_frames = sum(count_selected(c.start, c.stop, opts.stride) for c in chunks
                           if c not in todo)
    return plan
