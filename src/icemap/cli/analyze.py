"""``icemap analyze INPUT... -o OUT``: analyse dives' videos (or images) and write their tables.

One input writes into OUT; several inputs, or a ``--manifest``, write one sub-folder each
(docs/scaling.md).
"""

from __future__ import annotations

import os
import shlex
import sys
from datetime import datetime
from pathlib import Path

import click

from icemap.cli.options import plural, setup_logging, verbosity_options


class BarProgress:
    """A rich progress bar: frames done / total, frames per second, time left."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.bar = None

    def start(self, total_frames: int, done_frames: int) -> None:
        if self.quiet:
            return
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TaskProgressColumn,
                                   TextColumn, TimeElapsedColumn, TimeRemainingColumn)

        class FpsColumn(TextColumn):
            def render(self, task):
                speed = task.finished_speed or task.speed
                return super().render(task) if speed is None else \
                    TextColumn(f"{speed:5.1f} frames/s").render(task)

        self.bar = Progress(TextColumn("analysing"), BarColumn(), MofNCompleteColumn(),
                            TaskProgressColumn(), FpsColumn("  ... frames/s"),
                            TimeElapsedColumn(), TextColumn("elapsed,"),
                            TimeRemainingColumn(), TextColumn("left"),
                            transient=False, console=_console())
        self.bar.start()
        self.task = self.bar.add_task("frames", total=total_frames, completed=done_frames)
        # rich measures speed from advances only, so resumed frames do not inflate it.

    def stage(self, text: str) -> None:
        """A step before the frames, e.g. the background model's fit: one line on stderr."""
        if not self.quiet:
            _console().print(text, highlight=False)

    def advance(self, frames: int) -> None:
        if self.bar is not None:
            self.bar.advance(self.task, frames)

    def stop(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


def _console():
    from rich.console import Console

    return Console(stderr=True)


def _parse_time(value: str | None) -> datetime | None:
    if value is None:
        return None
    from icemap.errors import InputError

    try:
        return datetime.fromisoformat(value.replace("Z", "+00:00"))
    except ValueError:
        raise InputError(f"--video-start {value!r} is not an ISO 8601 time: write e.g. "
                         f"2024-11-20T03:15:00Z") from None


@click.command("analyze")
@click.argument("inputs", nargs=-1, type=click.Path(path_type=Path), metavar="INPUT...")
@click.option("-o", "--out", type=click.Path(path_type=Path), required=True,
              help="Output folder (created; must be empty unless --resume/--overwrite).")
@click.option("--manifest", type=click.Path(path_type=Path),
              help="Batch: CSV of input,nav,mask,nav_offset (one row per input) instead of "
                   "INPUT arguments.")
@click.option("--nav", type=click.Path(path_type=Path),
              help="Navigation CSV: time, lat/lon or x/y, heading, range (columns "
                   "recognised by name: docs/inputs.md).")
@click.option("--image-topic", help="ROS bags: the sensor_msgs/Image or CompressedImage topic "
                                    "to analyse (without it, the bag's topics are listed).")
@click.option("--nav-topic", help="ROS bags: the navigation topic (nav_msgs/Odometry, "
                                  "sensor_msgs/NavSatFix or geometry_msgs/PoseStamped).")
@click.option("--nav-offset", type=float, default=0.0, show_default=True,
              help="Seconds added to nav times to align them with the video.")
@click.option("--video-start", help="UTC start of the video (ISO 8601), for ISO nav times.")
@click.option("--config", "config_path", type=click.Path(path_type=Path),
              help="TOML file of parameters (docs/configuration.md).")
@click.option("--mask", type=click.Path(path_type=Path),
              help="PNG of the frame size: white = analysed, black = ignored (vehicle, tether).")
@click.option("--auto-mask", "auto_mask", type=click.Choice(["adaptive", "all"]),
              help="Apply the run's static mask (burned-in text, vehicle parts; written to "
                   "OUT/static_mask.png) to the adaptive method only (default) or to all "
                   "methods; config pipeline.auto_mask.")
@click.option("--no-auto-mask", is_flag=True,
              help="Do not apply the run's static mask to any method.")
@click.option("--camera", type=click.Choice(["up", "forward"]),
              help="Camera looking up at the ice (default) or forward.")
@click.option("--hfov", type=float, help="Horizontal field of view, degrees.")
@click.option("--vfov", type=float, help="Vertical field of view, degrees.")
@click.option("--stride", type=int, default=1, show_default=True,
              help="Analyse every N-th frame.")
@click.option("--start", "start_s", type=float, help="Start at this time, s.")
@click.option("--end", "end_s", type=float, help="Stop at this time, s.")
@click.option("--fps", type=float, help="Image folders: frames per second (time = index / fps).")
@click.option("--times", type=click.Path(path_type=Path),
              help="Image folders: CSV of file name and time (without it: --fps, else the "
                   "images' EXIF DateTimeOriginal).")
@click.option("--exif-utc-offset", metavar="+HH:MM",
              help="Image folders timed by EXIF (no --times/--fps): the camera clock's offset "
                   "from UTC, for images without OffsetTimeOriginal.")
@click.option("--workers", type=int, default=lambda: os.cpu_count() or 1,
              show_default="number of cores", help="Worker processes.")
@click.option("--engine", type=click.Choice(["local", "dask"]), default="local",
              show_default=True, help="Local process pool, or a Dask cluster.")
@click.option("--scheduler", help="Dask scheduler address (tcp://HOST:8786); default: a "
                                  "LocalCluster.")
@click.option("--resume", is_flag=True, help="Continue an interrupted run in OUT.")
@click.option("--overwrite", is_flag=True, help="Replace the results in a non-empty OUT.")
@click.option("--keep-chunks", is_flag=True,
              help="Keep the chunk results in OUT/.icemap/chunks after a finished run.")
@click.option("--report/--no-report", default=True, show_default=True,
              help="Build report.html, maps and exports at the end.")
@verbosity_options
@click.pass_context
def analyze(ctx, inputs, out, manifest, nav, image_topic, nav_topic, nav_offset, video_start,
            config_path, mask, auto_mask, no_auto_mask, camera, hfov, vfov, stride, start_s,
            end_s, fps, times, exif_utc_offset, workers, engine, scheduler, resume, overwrite,
            keep_chunks, report, verbose, quiet):
    """Analyse INPUT (a video, a folder of images, one image or a ROS bag) into OUT.

    Writes frames.csv/.parquet, detections.csv, anomalies.csv, frames_of_interest.csv and
    run.json (docs/outputs.md), then the report. Ctrl-C stops cleanly; --resume continues.
    Several INPUTs (or --manifest) write one sub-folder of OUT each, named after the input,
    and share the workers; --nav/--mask/--nav-offset then apply to inputs whose manifest
    cells are empty.

    \b
    Examples:
      icemap analyze dive.mp4 --nav nav.csv --mask vehicle.png -o dive-out
      icemap analyze dive.bag --image-topic /camera/image_raw/compressed --nav-topic /odom -o out
      icemap analyze dive1.mp4 dive2.mp4 --mask vehicle.png -o season-out
      icemap analyze --manifest dives.csv --engine dask --scheduler tcp://head:8786 -o out
    """
    setup_logging(ctx, verbose, quiet)
    from icemap.errors import InputError

    if manifest is not None and inputs:
        raise InputError("give the inputs either as INPUT arguments or in --manifest, not both")
    if manifest is None and not inputs:
        raise InputError("no input: give a video, image folder or image (or --manifest CSV)")
    if workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    if auto_mask is not None and no_auto_mask:
        raise InputError("--auto-mask and --no-auto-mask contradict each other: give one")
    if no_auto_mask:
        auto_mask = "off"
    if scheduler is not None and engine != "dask":
        raise InputError("--scheduler is the address of a Dask cluster: add --engine dask")
    with _early_pool(engine, workers) as pool:
        compile_s = _first_run(pool, engine, quiet)
        from icemap.config import load_config
        from icemap.pipeline.run import AnalyzeOptions, Interrupted, analyze_mission

        config = load_config(config_path).with_values(
            camera__model=camera, camera__hfov_deg=hfov, camera__vfov_deg=vfov,
            pipeline__auto_mask=auto_mask)
        command = "icemap " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv else ""
        options = AnalyzeOptions(
            nav=nav, image_topic=image_topic, nav_topic=nav_topic, nav_offset_s=nav_offset,
            video_start=_parse_time(video_start), mask=mask,
            stride=stride, start_s=start_s, end_s=end_s, fps=fps, times=times,
            exif_utc_offset=exif_utc_offset, workers=workers,
            engine=engine, scheduler=scheduler, resume=resume, overwrite=overwrite,
            keep_chunks=keep_chunks,
            command=command, compile_s=compile_s,
            abort_after_chunks=_int_env("ICEMAP_TEST_ABORT_AFTER_CHUNKS"),
            fail_first_chunk_once=bool(_int_env("ICEMAP_TEST_KILL_WORKER_ONCE")))

        def finished(folder: Path, info: dict) -> None:
            if report:
                _build_report(folder, quiet)
            if not quiet:
                f = info["frames"]
                unique = plural(info["anomalies"]["unique"], "unique anomaly",
                                "unique anomalies")
                click.echo(f"analysed {plural(f['analysed'], 'frame')} ({f['skipped']} "
                           f"skipped) in {info['timings']['analysis_s']:.1f} s, start-up "
                           f"included; {unique} "
                           f"({info['anomalies']['primary']}); "
                           f"results in {folder}", err=True)

        try:
            if manifest is None and len(inputs) == 1:
                finished(out, analyze_mission(inputs[0], out, config=config, options=options,
                                              progress=BarProgress(quiet), pool=pool))
            else:
                from icemap.pipeline.batch import BatchInput, analyze_batch, read_manifest

                items = (read_manifest(manifest) if manifest is not None
                         else [BatchInput(source=p) for p in inputs])
                analyze_batch(items, out, config=config, options=options,
                              progress=BarProgress(quiet), on_finished=finished, pool=pool)
        except Interrupted as stop:
            resume_cmd = _resume_command(sys.argv[1:] if sys.argv else [], inputs, manifest,
                                         out)
            click.echo(f"icemap: interrupted, {stop.done} of {stop.total} chunks are saved in "
                       f"{out}. Resume with:\n  {resume_cmd}", err=True)
            sys.exit(130)


def _early_pool(engine: str, workers: int):
    """The local engine's worker processes, started before anything else so that they set up
    while the inputs are read (a no-op context for other engines or one worker)."""
    from contextlib import nullcontext

    if engine != "local" or workers < 2:
        return nullcontext()
    from icemap.pipeline.engines import LocalPool

    return LocalPool(workers)


def _first_run(pool, engine: str, quiet: bool) -> float | None:
    """On the first run after installing, say so and compile the kernels now, timed apart from
    the analysis (the local workers compile them in parallel, as they start); None when they
    are already compiled, or the engine is Dask (whose workers compile their own)."""
    if engine != "local":
        return None
    from icemap.warmup import is_warm

    if is_warm():
        return None
    if not quiet:
        click.echo("icemap: first run after installing: compiling the analysis kernels once "
                   "(about 15 s of one core; `icemap warm-up` does this ahead) ...", err=True)
    if pool is None:
        from icemap.warmup import timed_warm_up

        seconds = timed_warm_up()[1]
    else:
        seconds = pool.wait_ready()
    if not quiet:
        click.echo(f"icemap: compiled in {seconds:.1f} s", err=True)
    return seconds


def _int_env(name: str) -> int | None:
    value = os.environ.get(name)
    return int(value) if value else None


def _resume_command(argv: list[str], inputs: tuple[Path, ...], manifest: Path | None,
                    out: Path) -> str:
    args = [a for a in argv if a not in ("--overwrite", "--resume")]
    if not args or args[0] != "analyze":
        given = ["--manifest", str(manifest)] if manifest is not None else list(map(str, inputs))
        args = ["analyze", *given, "-o", str(out)]
    return "icemap " + " ".join(shlex.quote(a) for a in args) + " --resume"


def _build_report(out: Path, quiet: bool) -> None:
    try:
        from icemap.report import build_report
    except ImportError:
        return
    path = build_report(out)
    if not quiet:
        click.echo(f"report: {path}", err=True)
