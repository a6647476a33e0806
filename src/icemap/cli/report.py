"""``icemap report OUT``: rebuild the maps, plots, report.html and exports from OUT's tables."""

from __future__ import annotations

from pathlib import Path

import click

from icemap.cli.options import setup_logging, truth_option, verbosity_options


@click.command("report")
@click.argument("out", type=click.Path(path_type=Path, file_okay=False))
@truth_option("Truth of a simulated mission (folder, JSON or truth_map.png): its "
              "truth_map.png is shown beside the maps.", exists=True)
@click.option("--max-gallery", type=click.IntRange(min=0), default=24, show_default=True,
              help="Frames of interest drawn in the gallery, best ranks first.")
@verbosity_options
@click.pass_context
def report(ctx, out, truth_path, max_gallery, verbose, quiet):
    """Rebuild OUT/report.html, its assets/ and the exports (viame.csv, anomalies.geojson,
    anomalies.kml) from the tables `icemap analyze` wrote, without re-analysing.

    The frames of interest are drawn from the run's source video or images when they are
    still where run.json says.
    """
    setup_logging(ctx, verbose, quiet)
    from icemap.report import build_report

    progress = None
    if not quiet and verbose == 0:
        def progress(stage, done, total):
            if done == total:
                click.echo(f"  {stage}: done", err=True)

    page = build_report(out, truth=truth_path, max_gallery=max_gallery, progress=progress)
    if not quiet:
        click.echo(f"report: {page}")
