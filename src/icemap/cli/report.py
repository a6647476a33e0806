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
@click.option("--review", type=click.Path(path_type=Path, dir_okay=False),
              help="decisions.json exported from the report's review: show each method's "
                   "precision against the analyst's decisions (the page starts from them).")
@click.option("--tiles-for", "tiles_for", multiple=True, metavar="METHOD",
              help="Draw the thumbnail and chip of every anomaly of METHOD, beyond "
                   "report.max_tiles (repeatable).")
@click.option("--max-tiles", type=click.IntRange(min=0),
              help="Anomaly tiles drawn per method, best score first (default: the run's "
                   "report.max_tiles, 200).")
@verbosity_options
@click.pass_context
def report(ctx, out, truth_path, max_gallery, review, tiles_for, max_tiles, verbose, quiet):
    """Rebuild OUT/report.html, its assets/ and the exports (viame.csv, coco.json,
    anomalies.geojson, anomalies.kml, maps/*.tif) from the tables `icemap analyze` wrote,
    without re-analysing.

    Given a batch folder (`icemap analyze a.mp4 b.mp4 -o SEASON`: one sub-folder per dive), it
    writes SEASON/season.html instead: a row per dive, every track on one map
    (season.geojson too when positions are geographic), the season's best frames of interest;
    dives already read are taken from SEASON/.season/ unless their tables changed.

    The frames of interest are drawn from the run's source video or images when they are
    still where run.json says.
    """
    setup_logging(ctx, verbose, quiet)
    from icemap.errors import InputError
    from icemap.report import build_report
    from icemap.report.season import build_season, is_season

    progress = None
    if not quiet and verbose == 0:
        def progress(stage, done, total):
            if done == total:
                click.echo(f"  {stage}: done", err=True)

    if is_season(out):
        if truth_path is not None or review is not None or tiles_for:
            raise InputError("--truth, --review and --tiles-for apply to one dive: give its "
                             f"folder ({out}/DIVE), not the season's")
        page = build_season(out, progress=progress)
        if not quiet:
            click.echo(f"season: {page}")
        return

    page = build_report(out, truth=truth_path, max_gallery=max_gallery, progress=progress,
                        review=review, max_tiles=max_tiles, tiles_for=tuple(tiles_for))
    if not quiet:
        click.echo(f"report: {page}")
        if review is not None:
            _echo_precision(page.parent, review)


def _echo_precision(out, review):
    from icemap.report import review_precision

    for r in review_precision(out, review):
        p = "n/a" if r["precision_pct"] is None else f"{r['precision_pct']:.1f} %"
        click.echo(f"  {r['method']:14s} reviewed {r['reviewed']}/{r['anomalies']} anomalies, "
                   f"accepted {r['accepted']}, rejected {r['rejected']}: precision {p}")
