"""Analysing a whole mission: plan chunks, run them on an engine, merge, map, link, rank, write.

``analyze_mission`` is what ``icemap analyze`` calls. Each step has its module: the plan
(:mod:`~icemap.pipeline.plan`: inputs opened and checked, chunk tasks), the output folder's
state for resuming (:mod:`~icemap.pipeline.resume`), the engines
(:mod:`~icemap.pipeline.engines`), navigation mapping (:mod:`~icemap.pipeline.mapping`) and the
written tables and run.json (:mod:`~icemap.pipeline.outputs`). Work is resumable: chunk results
live in ``OUT/.icemap/chunks`` and a finished chunk is never recomputed by ``resume=True``; once
the outputs are written the chunks are removed (unless ``keep_chunks``).
"""

from __future__ import annotations

import dataclasses

import json
import logging
import time
from pathlib import Path
from typing import Any

from icemap.config import AnalysisConfig
from icemap.errors import InputError
from icemap.pipeline.chunks import chunk_done
from icemap.pipeline.engines import get_engine
from icemap.pipeline.interest import frames_of_interest
from icemap.pipeline.linking import link_detections, summarise_anomalies
from icemap.pipeline.mapping import add_latlon, add_navigation, add_utc
from icemap.pipeline.outputs import (RunTables, in_schema, merge_chunks, run_info, write_run_info,
                                     write_tables)
from icemap.pipeline.plan import AnalyzeOptions, MissionPlan, open_mission, plan_mission
from icemap.pipeline.resume import OUTPUT_FILES, STATE_DIR, mark_finished

__all__ = ["OUTPUT_FILES", "STATE_DIR", "AnalyzeOptions", "Interrupted", "MissionPlan",
           "Progress", "analyze_mission", "finish_mission", "finish_tables", "link_and_rank",
           "open_mission", "plan_mission", "run_missions"]

logger = logging.getLogger(__name__)


class Interrupted(Exception):
    """The run stopped before all chunks were done (Ctrl-C)."""

    def __init__(self, done: int, total: int):
        super().__init__(f"stopped after {done} of {total} chunks")
        self.done, self.total = done, total


class Progress:
    """Callbacks the pipeline reports to; the CLI draws a bar from them."""

    def start(self, total_frames: int, done_frames: int) -> None: ...
    def stage(self, text: str) -> None: ...
    def advance(self, frames: int) -> None: ...
    def stop(self) -> None: ...


def analyze_mission(source_path, out: str | Path, *,
                    config: AnalysisConfig = AnalysisConfig(),
                    options: AnalyzeOptions | None = None,
                    progress: Progress | None = None, pool=None) -> dict[str, Any]:
    """Analyse a video, image folder or image (or, with ``options.dive``, the list of a dive's
    segment files); write the tables of docs/outputs.md into ``out``.

    Returns the ``run.json`` content. Raises :class:`Interrupted` when stopped early (the
    finished chunks stay on disk for ``resume=True``). ``pool``: an
    :class:`~icemap.pipeline.local_engine.LocalPool` started earlier, for the local engine.
    """
    opts = options or AnalyzeOptions()
    t0 = time.perf_counter()
    progress = progress or Progress()
    plan = plan_mission(open_mission(source_path, out, config=config, options=opts),
                        progress=progress)
    run_missions([plan], opts, progress, pool=pool)
    return finish_mission(plan, t0=t0, t_analysis=time.perf_counter() - t0)


def run_missions(plans: list[MissionPlan], opts: AnalyzeOptions, progress: Progress,
                 pool=None) -> None:
    """Run the tasks of every plan through one engine call (one pool or cluster for a batch).

    ``opts`` gives the engine settings; ``pool`` a local pool started earlier (see
    :func:`analyze_mission`). Ctrl-C raises :class:`Interrupted` with the chunks saved so far.
    """
    tasks = [task for plan in plans for task in plan.tasks]
    total = sum(len(plan.chunks) for plan in plans)

    def on_done(summary):
        # the chunk's files are its result; its frames reached the progress already
        logger.debug("chunk %d (frames %d..%d) done: %d frames, %d detections",
                     summary["chunk"], summary["start"], summary["stop"] - 1,
                     summary["frames"], summary["detections"])

    engine = get_engine(opts.engine).from_options(opts, pool=pool)
    progress.start(sum(plan.selected for plan in plans),
                   sum(plan.done_frames for plan in plans))
    try:
        engine.run(tasks, on_done, progress.advance)
    except KeyboardInterrupt:
        raise Interrupted(sum(chunk_done(plan.work, c) for plan in plans for c in plan.chunks),
                          total) from None
    finally:
        progress.stop()


def finish_mission(plan: MissionPlan, *, t0: float, t_analysis: float) -> dict[str, Any]:
    """Merge the chunks of a planned and run input, map, link, rank; write its outputs.

    ``t0`` is when the run started and ``t_analysis`` the seconds spent analysing this input,
    for ``run.json``'s timings. Returns the ``run.json`` content.
    """
    if plan.finished:
        logger.info("%s: the run had finished; its outputs are kept", plan.out)
        return json.loads((plan.out / "run.json").read_text())
    frames, det, skipped = merge_chunks(plan.work, plan.chunks)
    if frames.empty:
        raise InputError(f"no frame of {plan.source_path} could be decoded "
                         f"({len(skipped)} skipped): check the file with ffprobe")
    return finish_tables(plan, frames, det, skipped, t0=t0, t_analysis=t_analysis)


def finish_tables(plan: MissionPlan, frames, det, skipped: list, *, t0: float,
                  t_analysis: float, unscored=None) -> dict[str, Any]:
    """Map, link and rank analysed ``frames`` and their ``det``; write the tables and run.json.

    ``skipped``: the ``(frame, reason)`` pairs of frames that could not be decoded.
    ``unscored``: rows of frames that were received but not analysed (``icemap live`` skips
    frames when it falls behind): written in ``frames.csv`` with their times and positions,
    left out of the linking and the ranking. Returns the ``run.json`` content.
    """
    tables = link_and_rank(plan, frames, det)
    if unscored is not None and len(unscored):
        tables = dataclasses.replace(tables, frames=_with_unscored(plan, tables.frames,
                                                                   unscored))
    tables = in_schema(tables, plan.config.pipeline.methods, source=plan.source)
    write_tables(plan.out, tables)
    info = run_info(plan, tables, skipped, wall_s=time.perf_counter() - t0,
                    analysis_s=t_analysis)
    if unscored is not None:
        info["frames"]["analysed"] = len(frames)
        info["frames"]["not_analysed"] = len(unscored)
        info["timings"]["frames_per_s"] = (round(len(frames) / t_analysis, 3) if t_analysis
                                           else None)
    write_run_info(plan.out, info)
    if not plan.opts.keep_chunks:
        mark_finished(plan.out, info["run_id"])
    return info


def link_and_rank(plan: MissionPlan, frames, det) -> RunTables:
    """Times and positions, detections linked into anomalies, the frames of interest."""
    nav, config = plan.nav, plan.config
    width, height = plan.source.width, plan.source.height
    frames = add_utc(frames, plan.video_start)
    geographic = nav is not None and nav.geographic
    if nav is not None:
        frames, det = add_navigation(frames, det, nav, config.camera, width, height)
        if geographic:
            det = add_latlon(det, nav)
    anomaly_id, static = link_detections(det, n_frames=len(frames), frame_step=plan.opts.stride,
                                         params=config.pipeline, frame_size=(width, height),
                                         methods=config.pipeline.methods)
    det = det.assign(anomaly_id=anomaly_id)
    anomalies = summarise_anomalies(det, static)
    if geographic and "world_x" in anomalies:
        anomalies = add_latlon(anomalies, nav)
    foi = frames_of_interest(frames, anomalies, fps=plan.source.fps or 1.0,
                             frame_step=plan.opts.stride, detections=det, params=config.pipeline,
                             primary=config.pipeline.lead)
    return RunTables(frames=frames, detections=det, anomalies=anomalies, foi=foi)


def _with_unscored(plan: MissionPlan, frames, unscored):
    """``frames`` and the ``unscored`` rows (times and positions added), in frame order; the
    integer columns stay integers, empty in the unscored rows."""
    import pandas as pd

    extra = add_utc(unscored.copy(), plan.video_start)
    if plan.nav is not None:
        extra, _ = add_navigation(extra, pd.DataFrame(), plan.nav, plan.config.camera,
                                  plan.source.width, plan.source.height)
    ints = [c for c in frames.columns if pd.api.types.is_integer_dtype(frames[c])
            and c != "frame"]
    both = pd.concat([frames.astype({c: "Int64" for c in ints}), extra], ignore_index=True)
    return both.sort_values("frame", kind="stable").reset_index(drop=True)
