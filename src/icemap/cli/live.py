"""``icemap live SOURCE -o OUT``: score a vehicle's video stream while the dive goes on
(docs/live.md). Parses, makes one call to :func:`icemap.live.run_live`, and reports."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import click

from icemap.cli.options import config_option, mask_option, setup_logging, verbosity_options
from icemap.live.loop import LiveOptions

_D = LiveOptions()


@click.command("live")
@click.argument("source", metavar="SOURCE")
@click.option("-o", "--out", type=click.Path(path_type=Path), required=True,
              help="Output folder (created; must be empty unless --overwrite).")
@click.option("--nav", help="Navigation: a CSV the logger is writing (followed as it grows; "
                            "columns as for analyze) or udp://[HOST]:PORT for NMEA 0183 "
                            "(GGA/RMC, HDT/HDG, DBT/DPT).")
@click.option("--nav-offset", "nav_offset_s", type=float, default=_D.nav_offset_s,
              show_default=True, help="Seconds added to nav times to align them with the video.")
@click.option("--serve", metavar="HOST:PORT",
              help="Serve the dashboard here (e.g. 127.0.0.1:8765; a bare :PORT binds "
                   "127.0.0.1).")
@config_option
@mask_option
@click.option("--replay", is_flag=True,
              help="SOURCE is a video file: play it at its own frame rate as if it were live.")
@click.option("--duration", "duration_s", type=click.FloatRange(min=0, min_open=True),
              help="End after this many seconds.")
@click.option("--idle-timeout", "idle_timeout_s", type=click.FloatRange(min=0, min_open=True),
              help="End after this many seconds without a frame (default: wait for a network "
                   "stream or folder; a replayed file ends at its end).")
@click.option("--max-wait", "max_wait_s", type=click.FloatRange(min=0), default=_D.max_wait_s,
              show_default=True, help="Skip a frame that waited this long for the analysis "
                                      "(keeps the latency bounded).")
@click.option("--fit-seconds", "fit_s", type=click.FloatRange(min=0, min_open=True),
              default=_D.fit_s, show_default=True,
              help="adaptive: fit the background model on at most this many s of the stream "
                   "(the paper's methods alone until then).")
@click.option("--model", type=click.Path(path_type=Path, dir_okay=False),
              help="adaptive: use this background model (OUT/.icemap/adaptive_model.npz of an "
                   "earlier run) throughout instead of fitting one on the stream.")
@click.option("--refit-seconds", "refit_s", type=click.FloatRange(min=1), default=_D.refit_s,
              show_default=True, help="adaptive: refit the model this often, in the background.")
@click.option("--alert-score", type=click.FloatRange(0, 1), default=0.5, show_default=True,
              help="Dashboard: alert for a new anomaly whose best score reaches this.")
@click.option("--workers", type=click.IntRange(min=1), default=_D.workers,
              show_default="number of cores", help="Analysis threads.")
@click.option("--overwrite", is_flag=True, help="Replace the results in a non-empty OUT.")
@click.option("--record/--no-record", default=_D.record, show_default=True,
              help="Keep a network stream's packets in OUT/recording.ts (not decoded again; "
                   "about the stream's bit rate on disk), so the report can draw its frames.")
@click.option("--report/--no-report", default=True, show_default=True,
              help="Build report.html, maps and exports at the end.")
@verbosity_options
@click.pass_context
def live(ctx, source, out, nav, nav_offset_s, serve, config_path, mask, replay, duration_s,
         idle_timeout_s, max_wait_s, fit_s, model, refit_s, alert_score, workers, overwrite, record,
         report, verbose, quiet):
    """Analyse the live video SOURCE into OUT as it arrives, until Ctrl-C, SIGTERM, the end of
    a replayed file, --duration or --idle-timeout; then finish the run as `icemap analyze`
    does (anomalies, frames of interest, run.json, report).

    SOURCE: udp://HOST:PORT (MPEG-TS), rtsp://... (over TCP), tcp://, http://, srt://
    (where FFmpeg has SRT), an .sdp file (RTP, e.g. BlueOS on UDP 5600), a V4L2 device (/dev/video0), a folder that
    images are written into, or a video file with --replay. frames.csv and detections.csv
    grow as frames are scored.

    \b
    Examples:
      icemap live udp://0.0.0.0:5000 --nav nav.csv --serve :8765 -o dive-live
      icemap live rtsp://192.168.2.10:554/stream1 -o dive-live
      icemap live gopro/DCIM/100GOPRO -o stills-live --idle-timeout 600
      icemap live dive.mp4 --replay --serve :8765 -o rehearsal
    """
    setup_logging(ctx, verbose, quiet)
    from icemap.config import load_config
    from icemap.live.loop import LiveRun

    config = load_config(config_path)
    command = "icemap " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv else ""
    opts = LiveOptions(replay=replay, nav=nav, nav_offset_s=nav_offset_s, mask=mask,
                       duration_s=duration_s, idle_timeout_s=idle_timeout_s, workers=workers,
                       max_wait_s=max_wait_s, fit_s=fit_s, model=model, refit_s=refit_s,
                       overwrite=overwrite, record=record, command=command)
    hub = board = None
    if serve is not None:
        from icemap.live.dashboard import Hub, parse_address

        host, port = parse_address(serve)
        hub = Hub()
    run = LiveRun(source, out, config=config, options=opts,
                  publish=None if hub is None else hub.publish)
    if hub is not None:
        from icemap.live.dashboard import Dashboard

        board = Dashboard(hub, run.status, out, host=host, port=port, alert_score=alert_score,
                          lead=config.pipeline.lead).start()
        if not quiet:
            click.echo(f"dashboard: {board.url}", err=True)
    import signal

    signal.signal(signal.SIGTERM, lambda signum, frame: run.stop("SIGTERM"))
    # a process started with SIGINT ignored (a script's `cmd &`, a parent that ignores it)
    # would otherwise never hear Ctrl-C
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        run.start()
        if not quiet:
            click.echo(f"live: reading {source} into {out}; Ctrl-C ends and finishes the run",
                       err=True)
        try:
            run.wait()
        except KeyboardInterrupt:
            run.stop("Ctrl-C")
        if not quiet:
            click.echo(f"live: {run.stop_reason or 'stopped'}; finishing the run ...", err=True)
        info = run.finish(report=report)
    finally:
        if board is not None:
            board.stop()
    if not quiet:
        s = info["live"]
        click.echo(f"received {s['frames_received']} frames, analysed {s['frames_analysed']}, "
                   f"skipped {s['frames_skipped']}; latency p50 {s['latency_p50_s']} s, p95 "
                   f"{s['latency_p95_s']} s; {info['anomalies']['unique']} unique anomalies "
                   f"({info['anomalies']['primary']}); "
                   f"{len(s['gaps'])} gap(s) in the stream; results in {out}", err=True)
        if report:
            click.echo(f"report: {out / 'report.html'}", err=True)
