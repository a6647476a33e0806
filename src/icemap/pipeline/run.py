"""Analysing a whole mission: plan chunks, run them on an engine, merge, map, link, rank, write.

``analyze_mission`` is what ``icemap analyze`` calls. Work is resumable: chunk results live in
``OUT/.icemap/chunks`` and a finished chunk is never recomputed by ``resume=True``; once the
outputs are written the chunks are removed (unless ``keep_chunks``).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from icemap import __version__
from icemap.config import AnalysisConfig
from icemap.core.geometry import footprint, pixel_to_world
from icemap.errors import InputError, OutputError
from icemap.pipeline.background import STATIC_MASK_FILE, fit_run_model, needs_model
from icemap.pipeline.chunks import Chunk, ChunkTask, chunk_done, load_chunk
from icemap.pipeline.interest import frames_of_interest
from icemap.pipeline.linking import link_detections, summarise_anomalies
from icemap.pipeline.planner import PLAN_FILE, decode_share_of, stored_or_new
from icemap.schema import count_column, output_columns

logger = logging.getLogger(__name__)

STATE_DIR = ".icemap"
FINISHED = "finished"   # in STATE_DIR: the run finished and its chunks were removed
OUTPUT_FILES = ("frames.csv", "frames.parquet", "detections.csv", "anomalies.csv",
                "frames_of_interest.csv", "run.json")


class Interrupted(Exception):
    """The run stopped before all chunks were done (Ctrl-C, or a test's abort setting)."""

    def __init__(self, done: int, total: int):
        super().__init__(f"stopped after {done} of {total} chunks")
        self.done, self.total = done, total


@dataclass
class AnalyzeOptions:
    """What ``icemap analyze`` was asked to do, beyond the algorithm parameters."""

    nav: Path | None = None
    nav_offset_s: float = 0.0
    video_start: datetime | None = None
    mask: Path | None = None
    stride: int = 1
    start_s: float | None = None
    end_s: float | None = None
    fps: float | None = None
    times: Path | None = None
    image_topic: str | None = None   # ROS bags: the image topic, and the navigation topic
    nav_topic: str | None = None
    exif_utc_offset: str | None = None  # image folders timed by EXIF: the camera's UTC offset
    workers: int = field(default_factory=lambda: os.cpu_count() or 1)
    engine: str = "local"
    scheduler: str | None = None
    resume: bool = False
    overwrite: bool = False
    keep_chunks: bool = False        # keep OUT/.icemap/chunks once the outputs are written
    command: str = ""
    compile_s: float | None = None          # kernels compiled before this run (first run)
    abort_after_chunks: int | None = None   # tests: behave as if Ctrl-C came after N chunks
    fail_first_chunk_once: bool = False     # tests: a worker dies mid-way through chunk 0


class Progress:
    """Callbacks the pipeline reports to; the CLI draws a bar from them."""

    def start(self, total_frames: int, done_frames: int) -> None: ...
    def stage(self, text: str) -> None: ...
    def advance(self, frames: int) -> None: ...
    def stop(self) -> None: ...


# --------------------------------------------------------------------------- preparation
def _check_out(out: Path, opts: AnalyzeOptions) -> None:
    if out.exists() and not out.is_dir():
        raise OutputError(f"output {out} is a file: give a folder for -o")
    busy = out.exists() and any(out.iterdir())
    if busy and not (opts.resume or opts.overwrite):
        raise OutputError(f"output folder {out} is not empty: add --resume to continue the run "
                          f"in it, or --overwrite to replace its results")


def _prepare_out(out: Path, opts: AnalyzeOptions) -> None:
    _check_out(out, opts)
    if opts.overwrite and not opts.resume:
        shutil.rmtree(out / STATE_DIR, ignore_errors=True)
        for name in (*OUTPUT_FILES, STATIC_MASK_FILE):
            (out / name).unlink(missing_ok=True)
    (out / STATE_DIR / "chunks").mkdir(parents=True, exist_ok=True)


def _select_frames(times: np.ndarray, opts: AnalyzeOptions) -> tuple[int, int]:
    """Source index range ``[start, stop)`` inside ``--start``/``--end`` (seconds)."""
    n = len(times)
    start = 0 if opts.start_s is None else int(np.searchsorted(times, opts.start_s, "left"))
    stop = n if opts.end_s is None else int(np.searchsorted(times, opts.end_s, "right"))
    if start >= stop:
        span = f"{times[0]:.3f}..{times[-1]:.3f} s" if n else "no frames"
        raise InputError(f"--start/--end select no frame: the source spans {span}")
    return start, stop


def _fingerprint(source_desc: dict, config: AnalysisConfig, opts: AnalyzeOptions,
                 start: int, stop: int, mask_digest: str | None) -> dict[str, Any]:
    """What must not change between a run and its resumption."""
    keys = ("path", "size_bytes", "sha256", "frame_count", "image_topic")
    return dict(source={k: source_desc[k] for k in keys if k in source_desc},
                config=config.as_dict(), stride=opts.stride, start=start, stop=stop,
                mask=mask_digest)


def _check_resume(state: Path, fingerprint: dict, resume: bool) -> None:
    _resume_conflict(state, fingerprint, resume)
    plan = state / "plan.json"
    tmp = plan.with_suffix(".tmp")
    tmp.write_text(json.dumps(fingerprint, indent=1))
    os.replace(tmp, plan)


def _resume_conflict(state: Path, fingerprint: dict, resume: bool) -> None:
    """Refuse to resume a run made with other settings (reads only)."""
    plan = state / "plan.json"
    if plan.exists() and resume:
        before = json.loads(plan.read_text())
        if before != json.loads(json.dumps(fingerprint)):
            changed = [k for k in fingerprint if before.get(k) != json.loads(
                json.dumps(fingerprint[k]))]
            raise OutputError(
                f"cannot resume: the run in {state.parent} used other {', '.join(changed)}; "
                f"repeat its settings, or use --overwrite to start again")


def _file_digest(path: Path) -> str:
    from icemap.io.sources import sha256_file

    return sha256_file(path)


# --------------------------------------------------------------------------- execution
def _run_engine(tasks: list[ChunkTask], opts: AnalyzeOptions, on_done, on_frames,
                pool=None) -> None:
    from icemap.pipeline import engines

    if opts.engine == "dask":
        from icemap.pipeline.dask_engine import run_dask

        return run_dask(tasks, on_done, on_frames, scheduler=opts.scheduler,
                        workers=opts.workers)
    if opts.engine != "local":
        raise InputError(f"--engine {opts.engine!r} is unknown: use one of "
                         f"{', '.join(engines.ENGINES)}")
    return engines.run_local(tasks, on_done, on_frames, workers=opts.workers, pool=pool)


def _merge(work: Path, chunks: list[Chunk]) -> tuple[pd.DataFrame, pd.DataFrame, list]:
    frames, dets, skipped = [], [], []
    for chunk in chunks:
        f, d, summary = load_chunk(work, chunk)
        frames.append(f)
        if len(d):
            dets.append(d)
        skipped.extend(summary["skipped"])
    # a chunk whose frames were all lost (a truncated file) has an empty table; leaving it out
    # of the concatenation keeps integer columns integers
    frames = [f for f in frames if len(f)] or frames[:1]
    frame_df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    det_df = (pd.concat(dets, ignore_index=True) if dets
              else load_chunk(work, chunks[0])[1].iloc[0:0])
    frame_df = frame_df.sort_values("frame", kind="stable").reset_index(drop=True)
    det_df = det_df.sort_values(["frame", "method", "x0", "y0"], kind="stable")
    return frame_df, det_df.reset_index(drop=True), sorted(skipped)


# --------------------------------------------------------------------------- mapping
def _add_navigation(frames: pd.DataFrame, det: pd.DataFrame, nav, config: AnalysisConfig,
                    width: int, height: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Positions per frame, footprints, and each detection's place on the ice.

    Degrades rather than drops: without a range, ``camera.default_range_m`` (said); where a
    detection cannot be put on the ice (no heading, or no range), it is placed at the vehicle's
    position, and without a heading its offset from the vehicle as if the heading were 0 is
    kept (``off_x``, ``off_y``) for linking.
    """
    # utc comes from the video's start for every frame, with or without navigation.
    pose = nav.at(frames["time_s"].to_numpy()).drop(columns="utc", errors="ignore")
    cam = config.camera
    for column in pose:
        frames[column] = pose[column].to_numpy()
    if frames["range_m"].isna().all():
        if cam.default_range_m is not None:
            logger.warning("nav %s has no range to the ice: footprints use camera."
                           "default_range_m = %g m", nav.path.name, cam.default_range_m)
            frames["range_m"] = cam.default_range_m
        elif cam.model == "up":
            logger.warning("nav %s has no range to the ice and camera.default_range_m is not "
                           "set: detections are placed at the vehicle's position and footprints "
                           "are unknown (set camera.default_range_m)", nav.path.name)
    if cam.model == "up":
        w, h = footprint(frames["range_m"].to_numpy(float), hfov_deg=cam.hfov_deg,
                         vfov_deg=cam.vfov_deg)
        frames["footprint_w_m"], frames["footprint_h_m"] = w, h
    if det.empty:
        return frames, det.assign(world_x=pd.Series(dtype=float),
                                  world_y=pd.Series(dtype=float),
                                  m_per_px=pd.Series(dtype=float))
    at = frames.set_index("frame").reindex(det["frame"])
    x, y = at["x"].to_numpy(float), at["y"].to_numpy(float)
    heading, rng = at["heading_deg"].to_numpy(float), at["range_m"].to_numpy(float)
    u, v = det["cx"].to_numpy(float), det["cy"].to_numpy(float)
    wx, wy = pixel_to_world(u, v, width=width, height=height, x=x, y=y, heading_deg=heading,
                            range_m=rng, camera=cam)
    unplaced = ~np.isfinite(wx) & np.isfinite(x)
    det = det.assign(world_x=np.where(unplaced, x, wx), world_y=np.where(unplaced, y, wy))
    if not np.isfinite(heading).all():
        ox, oy = pixel_to_world(u, v, width=width, height=height, x=0.0, y=0.0, heading_deg=0.0,
                                range_m=rng, camera=cam)
        unoriented = ~np.isfinite(heading)
        det["off_x"], det["off_y"] = np.where(unoriented, ox, np.nan), np.where(unoriented, oy,
                                                                                np.nan)
    if cam.model == "up":
        det["m_per_px"] = at["footprint_w_m"].to_numpy(float) / width
    else:
        det["m_per_px"] = np.nan
    return frames, det


def _add_latlon(table: pd.DataFrame, nav, xcol: str, ycol: str) -> pd.DataFrame:
    if table.empty or xcol not in table:
        return table
    lat, lon = nav.to_latlon(table[xcol].to_numpy(float), table[ycol].to_numpy(float))
    return table.assign(lat=lat, lon=lon)


# --------------------------------------------------------------------------- output
def _write_csv(df: pd.DataFrame, path: Path) -> None:
    # Six decimals everywhere (micro-units: um, 1e-6 %), eight for degrees (~1 mm).
    digits = {c: 8 if c in ("lat", "lon") else 6 for c in df.select_dtypes("float").columns}
    tmp = path.with_name(f".{path.name}.tmp")
    df.round(digits).to_csv(tmp, index=False)
    os.replace(tmp, path)


def _write_json(data: dict, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str))
    os.replace(tmp, path)


def analyze_mission(source_path: str | Path, out: str | Path, *,
                    config: AnalysisConfig = AnalysisConfig(),
                    options: AnalyzeOptions | None = None,
                    progress: Progress | None = None, pool=None) -> dict[str, Any]:
    """Analyse a video, image folder or image; write the tables of docs/outputs.md into ``out``.

    Returns the ``run.json`` content. Raises :class:`Interrupted` when stopped early (the
    finished chunks stay on disk for ``resume=True``). ``pool``: an
    :class:`~icemap.pipeline.engines.LocalPool` started earlier, for the local engine.
    """
    opts = options or AnalyzeOptions()
    t0 = time.perf_counter()
    progress = progress or Progress()
    plan = plan_mission(open_mission(source_path, out, config=config, options=opts),
                        progress=progress)
    run_missions([plan], opts, progress, pool=pool)
    return finish_mission(plan, t0=t0, t_analysis=time.perf_counter() - t0)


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
        return self.out / STATE_DIR / "chunks"


def open_mission(source_path: str | Path, out: str | Path, *, config: AnalysisConfig,
                 options: AnalyzeOptions) -> MissionPlan:
    """Open and check one input (source, mask, navigation) and its output folder.

    Writes nothing, so a batch can check all its inputs before it starts any of them.
    """
    from icemap.io.masks import load_mask
    from icemap.io.sources import open_source

    opts = options
    out = Path(out)
    if opts.stride < 1:
        raise InputError(f"--stride must be >= 1, got {opts.stride}")
    source_options = {}
    if opts.fps is not None:
        source_options["fps"] = opts.fps
    if opts.times is not None:
        source_options["times"] = str(opts.times)
    if opts.image_topic is not None:
        source_options["image_topic"] = opts.image_topic
    if opts.exif_utc_offset is not None:
        source_options["exif_utc_offset"] = opts.exif_utc_offset
    source = open_source(source_path, threads=1, **source_options)
    if source.kind in ("video", "bag"):  # their index holds all a worker needs
        source_options = {}
    mask_digest = None
    if opts.mask is not None:
        load_mask(opts.mask, (source.height, source.width))  # fail early on a wrong size
        mask_digest = _file_digest(Path(opts.mask))
    video_start = opts.video_start or source.start_time
    nav = _load_navigation(source, opts, config, video_start)
    times = source.frame_times()
    start, stop = _select_frames(times, opts)
    if nav is not None:
        nav.check_overlap(times[_first_multiple(start, opts.stride):stop:opts.stride])
    _check_out(out, opts)
    source_desc = source.describe(hash=True)
    fingerprint = _fingerprint(source_desc, config, opts, start, stop, mask_digest)
    _resume_conflict(out / STATE_DIR, fingerprint, opts.resume)
    return MissionPlan(source_path=Path(source_path), out=out, config=config, opts=opts,
                       source=source, source_desc=source_desc, source_options=source_options,
                       nav=nav, video_start=video_start, start=start, stop=stop,
                       selected=_count_selected(start, stop, opts.stride),
                       fingerprint=fingerprint)


def _load_navigation(source, opts: AnalyzeOptions, config: AnalysisConfig, video_start):
    """The run's navigation: a CSV (``--nav``), a bag's topic (``--nav-topic``), or None."""
    if opts.nav is not None and opts.nav_topic is not None:
        raise InputError("give the navigation either as --nav CSV or as --nav-topic of the "
                         "bag, not both")
    if opts.nav is not None:
        from icemap.io.nav import load_nav

        return load_nav(opts.nav, params=config.nav, video_start=video_start,
                        nav_offset_s=opts.nav_offset_s)
    if opts.nav_topic is not None and source.kind != "bag":
        raise InputError(f"--nav-topic reads navigation from a ROS bag, but {source.path} is "
                         f"not one: give the navigation as --nav CSV")
    if source.kind == "images":
        from icemap.io.exif import exif_navigation

        return exif_navigation(source, params=config.nav, video_start=video_start,
                               nav_offset_s=opts.nav_offset_s)
    if source.kind != "bag":
        return None
    from icemap.io.bag import load_bag_nav, nav_topics

    if opts.nav_topic is None:
        found = nav_topics(source.path)
        if found:
            logger.warning("bag %s has navigation (%s): add --nav-topic to map the frames",
                           source.path.name, ", ".join(f"{t} {k}" for t, k, _ in found))
        return None
    desc = source.describe(hash=True)
    return load_bag_nav(source.path, opts.nav_topic, params=config.nav, video_start=video_start,
                        nav_offset_s=opts.nav_offset_s,
                        digest=(desc["size_bytes"], desc["sha256"]))


def plan_mission(plan: MissionPlan, progress: Progress | None = None) -> MissionPlan:
    """Prepare the output folder, fit the run's background model when a method needs one, and
    list the chunk tasks still to do (all but finished ones when resuming)."""
    opts = plan.opts
    if opts.resume and _finished(plan):
        plan.source.close()
        plan.finished, plan.done_frames = True, plan.selected
        return plan
    _prepare_out(plan.out, opts)
    _check_resume(plan.out / STATE_DIR, plan.fingerprint, opts.resume)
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
                            model=None if plan.model is None else plan.model.path,
                            fail_after_frames=3 if (opts.fail_first_chunk_once and c.id == 0)
                            else None)
                  for c in todo]
    plan.done_frames = sum(_count_selected(c.start, c.stop, opts.stride) for c in chunks
                           if c not in todo)
    return plan


def run_missions(plans: list[MissionPlan], opts: AnalyzeOptions, progress: Progress,
                 pool=None) -> None:
    """Run the tasks of every plan through one engine call (one pool or cluster for a batch).

    ``opts`` gives the engine settings and the tests' abort setting; ``pool`` a local pool
    started earlier (see :func:`analyze_mission`).
    """
    tasks = [task for plan in plans for task in plan.tasks]
    total = sum(len(plan.chunks) for plan in plans)
    before = total - len(tasks)
    finished = before

    def on_done(summary):
        nonlocal finished
        finished += 1
        if opts.abort_after_chunks is not None and finished - before >= \
                opts.abort_after_chunks and finished < total:
            raise Interrupted(finished, total)

    progress.start(sum(plan.selected for plan in plans),
                   sum(plan.done_frames for plan in plans))
    try:
        _run_engine(tasks, opts, on_done, progress.advance, pool=pool)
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
    frames, det, skipped = _merge(plan.work, plan.chunks)
    if frames.empty:
        raise InputError(f"no frame of {plan.source_path} could be decoded "
                         f"({len(skipped)} skipped): check the file with ffprobe")
    return _finish(plan.out, frames, det, skipped, plan.source, plan.source_desc, plan.nav,
                   plan.config, plan.opts, plan.video_start, plan.selected, t0, t_analysis,
                   plan.model, plan.chunk_plan)


def _finished(plan: MissionPlan) -> bool:
    """The run in ``plan.out`` finished with these settings and its chunks were removed."""
    state = plan.out / STATE_DIR
    return ((state / FINISHED).is_file() and (plan.out / "run.json").is_file()
            and (state / "plan.json").is_file()
            and json.loads((state / "plan.json").read_text()) == json.loads(
                json.dumps(plan.fingerprint)))


def _remove_chunks(out: Path, run_id: str) -> None:
    """Once the outputs are written the chunks are not needed: remove them, and mark the run
    finished so that ``--resume`` keeps its outputs instead of analysing it again."""
    shutil.rmtree(out / STATE_DIR / "chunks", ignore_errors=True)
    (out / STATE_DIR / FINISHED).write_text(run_id + "\n")


def _first_multiple(start: int, stride: int) -> int:
    return -(-start // stride) * stride


def _count_selected(start: int, stop: int, stride: int) -> int:
    first = _first_multiple(start, stride)
    return max(0, (stop - 1 - first) // stride + 1) if stop > first else 0


def _anomaly_counts(anomalies: pd.DataFrame, methods, primary: str) -> dict[str, Any]:
    """run.json ``anomalies``: the primary method's unique and static counts, and each
    method's."""
    by = {}
    for m in [primary] + [m for m in methods if m != primary]:
        mine = anomalies[anomalies["method"] == m] if len(anomalies) else anomalies
        by[m] = {"unique": len(mine), "static": int(mine["static"].sum()) if len(mine) else 0}
    return {"primary": primary, **by[primary], "by_method": by}


def _finish(out, frames, det, skipped, source, source_desc, nav, config, opts, video_start,
            selected, t0, t_analysis, model=None, chunk_plan=None) -> dict[str, Any]:
    width, height = source.width, source.height
    if video_start is not None:
        start_utc = video_start if video_start.tzinfo else video_start.replace(
            tzinfo=timezone.utc)
        frames["utc"] = [(start_utc + timedelta(seconds=float(t))).isoformat(
            timespec="milliseconds") for t in frames["time_s"]]
    geographic = nav is not None and nav.geographic
    if nav is not None:
        frames, det = _add_navigation(frames, det, nav, config, width, height)
        if geographic:
            det = _add_latlon(det, nav, "world_x", "world_y")
    n_frames = len(frames)
    primary = config.pipeline.lead
    anomaly_id, static = link_detections(det, n_frames=n_frames, frame_step=opts.stride,
                                         params=config.pipeline, frame_size=(width, height),
                                         methods=config.pipeline.methods)
    det = det.assign(anomaly_id=anomaly_id)
    anomalies = summarise_anomalies(det, static)
    if geographic and "world_x" in anomalies:
        anomalies = _add_latlon(anomalies, nav, "world_x", "world_y")
    fps = source.fps or 1.0
    foi = frames_of_interest(frames, anomalies, fps=fps, frame_step=opts.stride, detections=det,
                             params=config.pipeline, primary=primary)

    methods = config.pipeline.methods
    for name in map(count_column, methods):
        if name not in frames:
            frames[name] = 0
    files = getattr(source, "files", None)
    if files is not None and source.kind == "images":
        # image folders: which file each frame is (frame numbers follow the sorted names)
        frames["file"] = [files[i].name for i in frames["frame"]]
    frames = frames[output_columns("frames", frames, methods)]
    det = det[output_columns("detections", det, methods)]
    anomalies = anomalies[output_columns("anomalies", anomalies, methods)]
    foi = foi[output_columns("frames_of_interest", foi, methods)]
    _write_csv(frames, out / "frames.csv")
    frames.to_parquet(out / "frames.parquet", index=False)
    _write_csv(det, out / "detections.csv")
    _write_csv(anomalies, out / "anomalies.csv")
    _write_csv(foi, out / "frames_of_interest.csv")

    wall = time.perf_counter() - t0
    inputs: dict[str, Any] = {"source": source_desc}
    if nav is not None:
        inputs["nav"] = nav.describe()
    if opts.mask is not None:
        from icemap.io.masks import load_mask

        valid = load_mask(opts.mask, (height, width))
        inputs["mask"] = dict(path=str(opts.mask), sha256=_file_digest(Path(opts.mask)),
                              valid_px=int(np.count_nonzero(valid)))
    positioned = int(frames["x"].notna().sum()) if "x" in frames else 0
    run_info = {
        "icemap_version": __version__,
        "command": opts.command,
        "config": config.as_dict(),
        "config_differences": {k: list(v) for k, v in config.differences().items()},
        "inputs": inputs,
        "frames": {
            "in_source": source_desc.get("frame_count"),
            "selected": selected,
            "analysed": len(frames),
            "skipped": len(skipped),
            "skipped_frames": [dict(frame=i, reason=r) for i, r in skipped],
            "without_position": (len(frames) - positioned) if nav is not None else None,
            "stride": opts.stride,
            "first": int(frames["frame"].iloc[0]),
            "last": int(frames["frame"].iloc[-1]),
        },
        "detections": {m: int((det["method"] == m).sum()) for m in config.pipeline.methods},
        "anomalies": _anomaly_counts(anomalies, config.pipeline.methods, primary),
        "adaptive_model": None if model is None else model.describe(
            config.pipeline.auto_mask, config.pipeline.methods),
        "coordinates": nav.coordinates if nav is not None else None,
        "time": {"video_start_utc": None if video_start is None else video_start.isoformat(),
                 "video_start_from": None if video_start is None else (
                     "video_start" if opts.video_start is not None else source.start_time_from),
                 "nav_offset_s": opts.nav_offset_s},
        "timings": {"wall_s": round(wall, 3), "analysis_s": round(t_analysis, 3),
                    "model_fit_s": None if model is None else round(model.fit_s, 3),
                    "frames_per_s": round(len(frames) / t_analysis, 3) if t_analysis else None,
                    "workers": opts.workers, "engine": opts.engine,
                    "compile_s": None if opts.compile_s is None else round(opts.compile_s, 3)},
        "chunks": None if chunk_plan is None else {
            k: v for k, v in chunk_plan.describe().items() if k != "chunks"}
        | {"count": len(chunk_plan.chunks), "file": f"{STATE_DIR}/{PLAN_FILE}"},
        "run_id": hashlib.sha256(json.dumps([source_desc.get("sha256"), config.as_dict()],
                                            default=str).encode()).hexdigest()[:12],
    }
    _write_json(run_info, out / "run.json")
    if not opts.keep_chunks:
        _remove_chunks(out, run_info["run_id"])
    return run_info
