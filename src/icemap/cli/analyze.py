"""``icemap analyze INPUT... -o OUT``: analyse dives' videos (or images) and write their tables.

One input writes into OUT; several inputs, or a ``--manifest``, write one sub-folder each
(docs/scaling.md). The command parses, makes one call to
:func:`icemap.pipeline.batch.analyze_inputs`, and reports.
"""

from __future__ import annotations

import shlex
import sys
import time
from datetime import datetime
from pathlib import Path

import click

from icemap.cli.options import (config_option, mask_option, option_default, plural,
                                setup_logging, verbosity_options, workers_option)
from icemap.config import CameraParams, PipelineParams
from icemap.pipeline.engines import ENGINES


def _parse_time(ctx, param, value: str | None) -> datetime | None:
    if value is None:
        return None
    try:
        return datetime.fromisoformat(value.replace("Z", "+00:00"))
    except ValueError:
        raise click.BadParameter(f"{value!r} is not an ISO 8601 time: write e.g. "
                                 f"2024-11-20T03:15:00Z") from None


def _choices(section, name: str) -> click.Choice:
    """The allowed values of a config field, as a click choice."""
    return click.Choice(list(section.__dataclass_fields__[name].metadata["choices"]))


@click.command("analyze")
@click.argument("inputs", nargs=-1, type=click.Path(path_type=Path), metavar="INPUT...")
@click.option("-o", "--out", type=click.Path(path_type=Path), required=True,
              help="Output folder (created; must be empty unless --resume/--overwrite).")
@click.option("--manifest", type=click.Path(path_type=Path),
              help="Batch: CSV of input,nav,mask,nav_offset,dive (one row per input; rows of "
                   "one dive are its segments) instead of INPUT arguments.")
@click.option("--dive", metavar="NAME",
              help="The INPUTs are the segment files of one dive, in order: one time line "
                   "(from their creation times, else end to end), one set of tables in OUT.")
@click.option("--nav", type=click.Path(path_type=Path),
              help="Navigation CSV: time, lat/lon or x/y, heading, range (columns "
                   "recognised by name: docs/inputs.md).")
@click.option("--image-topic", help="ROS bags: the sensor_msgs/Image or CompressedImage topic "
                                    "to analyse (without it, the bag's topics are listed).")
@click.option("--nav-topic", help="ROS bags: the navigation topic (nav_msgs/Odometry, "
                                  "sensor_msgs/NavSatFix or geometry_msgs/PoseStamped).")
@click.option("--nav-offset", "nav_offset_s", type=float, default=option_default("nav_offset_s"),
              show_default=True, help="Seconds added to nav times to align them with the video.")
@click.option("--video-start", callback=_parse_time,
              help="UTC start of the video (ISO 8601), for ISO nav times.")
@config_option
@mask_option
@click.option("--auto-mask", "auto_mask",
              type=click.Choice([c for c in _choices(PipelineParams, "auto_mask").choices
                                 if c != "off"]),
              help="Apply the run's static mask (burned-in text, vehicle parts; written to "
                   f"OUT/static_mask.png) to the {PipelineParams().auto_mask} method only "
                   "(default) or to all methods; config pipeline.auto_mask.")
@click.option("--no-auto-mask", is_flag=True,
              help="Do not apply the run's static mask to any method.")
@click.option("--camera", type=_choices(CameraParams, "model"),
              help="Camera looking up at the ice (default), down at the sea floor (range = "
                   "the nav's altitude) or forward.")
@click.option("--nav-timezone", metavar="ZONE",
              help="Time zone of nav times written without an offset: an IANA name "
                   "(America/Los_Angeles) or +HH:MM; config nav.timezone (default UTC).")
@click.option("--hfov", type=float, help="Horizontal field of view, degrees.")
@click.option("--vfov", type=float, help="Vertical field of view, degrees.")
@click.option("--stride", type=click.IntRange(min=1), default=option_default("stride"),
              show_default=True, help="Analyse every N-th frame.")
@click.option("--start", "start_s", type=float, help="Start at this time, s.")
@click.option("--end", "end_s", type=float, help="Stop at this time, s.")
@click.option("--fps", type=float, help="Image folders: frames per second (time = index / fps).")
@click.option("--times", type=click.Path(path_type=Path),
              help="Image folders: CSV of file name and time (without it: --fps, else the "
                   "images' EXIF DateTimeOriginal).")
@click.option("--exif-utc-offset", metavar="+HH:MM",
              help="Image folders timed by EXIF (no --times/--fps): the camera clock's offset "
                   "from UTC, for images without OffsetTimeOriginal.")
@workers_option()
@click.option("--engine", type=click.Choice(list(ENGINES)), default=option_default("engine"),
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
def analyze(ctx, inputs, out, manifest, config_path, auto_mask, no_auto_mask, camera,
            nav_timezone, hfov, vfov, report, verbose, quiet, **options):
    """Analyse INPUT (a video, a folder of images, one image or a ROS bag) into OUT.

    Writes frames.csv/.parquet, detections.csv, anomalies.csv, frames_of_interest.csv and
    run.json (docs/outputs.md), then the report. Ctrl-C stops cleanly; --resume continues.
    Several INPUTs (or --manifest) write one sub-folder of OUT each, named after the input,
    and share the workers; --nav/--mask/--nav-offset then apply to inputs whose manifest
    cells are empty. With --dive NAME, the INPUTs are one dive's segment files in order,
    written into OUT as one run.

    \b
    Examples:
      icemap analyze dive.mp4 --nav nav.csv --mask vehicle.png -o dive-out
      icemap analyze dive.bag --image-topic /camera/image_raw/compressed --nav-topic /odom -o out
      icemap analyze dive1.mp4 dive2.mp4 --mask vehicle.png -o season-out
      icemap analyze seg1.mp4 seg2.mp4 seg3.mp4 --dive dive-07 --nav nav.csv -o dive-07
      icemap analyze --manifest dives.csv --engine dask --scheduler tcp://head:8786 -o out
    """
    setup_logging(ctx, verbose, quiet)
    from icemap.cli.progress import BarProgress
    from icemap.config import load_config
    from icemap.errors import InputError
    from icemap.pipeline.batch import analyze_inputs
    from icemap.pipeline.run import AnalyzeOptions, Interrupted

    if manifest is not None and inputs:
        raise InputError("give the inputs either as INPUT arguments or in --manifest, not both")
    if manifest is None and not inputs:
        raise InputError("no input: give a video, image folder or image (or --manifest CSV)")
    if options["scheduler"] is not None and options["engine"] != "dask":
        raise InputError("--scheduler is the address of a Dask cluster: add --engine dask")
    if auto_mask is not None and no_auto_mask:
        raise InputError("--auto-mask and --no-auto-mask contradict each other: give one")
    config = load_config(config_path).with_values(
        camera__model=camera, camera__hfov_deg=hfov, camera__vfov_deg=vfov,
        nav__timezone=nav_timezone,
        pipeline__auto_mask="off" if no_auto_mask else auto_mask)
    command = "icemap " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv else ""
    opts = AnalyzeOptions(command=command, **options)

    started = time.perf_counter()

    def finished(folder: Path, info: dict) -> None:
        t_report = time.perf_counter()
        if report:
            _build_report(folder, quiet)
        if not quiet:
            now = time.perf_counter()
            f, t = info["frames"], info["timings"]
            unique = plural(info["anomalies"]["unique"], "unique anomaly", "unique anomalies")
            click.echo(f"analysed {plural(f['analysed'], 'frame')} ({f['skipped']} skipped); "
                       f"{unique} ({info['anomalies']['primary']}); results in {folder}",
                       err=True)
            click.echo(_timing_line(now - started, t, now - t_report if report else None),
                       err=True)

    try:
        analyze_inputs(inputs, out, manifest=manifest, config=config, options=opts,
                       progress=BarProgress(quiet), on_finished=finished)
    except Interrupted as stop:
        resume_cmd = _resume_command(sys.argv[1:] if sys.argv else [], inputs, manifest, out)
        click.echo(f"icemap: interrupted, {stop.done} of {stop.total} chunks are saved in "
                   f"{out}. Resume with:\n  {resume_cmd}", err=True)
        sys.exit(130)


def _timing_line(total_s: float, timings: dict, report_s: float | None) -> str:
    """``took 24.2 s: analysis 9.2 s, linking and tables 0.4 s, report 14.6 s (60 %) ...``"""
    analysis = float(timings.get("analysis_s") or 0.0)
    tables = max(float(timings.get("wall_s") or analysis) - analysis, 0.0)
    parts = [f"analysis {analysis:.1f} s", f"linking and tables {tables:.1f} s"]
    if report_s is not None:
        parts.append(f"report {report_s:.1f} s ({100 * report_s / max(total_s, 1e-9):.0f} %)")
    rest = total_s - analysis - tables - (report_s or 0.0)
    if rest >= 0.05:
        parts.append(f"start-up and waiting {rest:.1f} s")
    return f"took {total_s:.1f} s: " + ", ".join(parts)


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
    except ImportError as exc:  # a broken installation: say what is missing
        from icemap.errors import IcemapError

        raise IcemapError(f"the report needs {exc.name or exc}, which cannot be imported: "
                          f"reinstall icemap, or add --no-report (the tables are written)"
                          ) from None
    path = build_report(out)
    if not quiet:
        click.echo(f"report: {path}", err=True)
