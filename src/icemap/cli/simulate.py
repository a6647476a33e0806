"""``icemap simulate OUT``: render an under-ice mission with known ground truth."""

from __future__ import annotations

from pathlib import Path

import click

from icemap.cli.options import parse_size, setup_logging, verbosity_options


@click.command("simulate")
@click.argument("out", type=click.Path(path_type=Path))
@click.option("--frames", type=int, default=600, show_default=True,
              help="Frames of the mission (the rectangle is flown once in this many).")
@click.option("--size", default="1280x720", show_default=True, callback=parse_size,
              help="Frame size WIDTHxHEIGHT (the paper's tables use 1600x900).")
@click.option("--fps", type=float, default=10.0, show_default=True, help="Frame rate.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Random seed: the same seed gives the same mission.")
@click.option("--vehicle-mask", is_flag=True,
              help="Draw a vehicle part into a corner of every frame and write vehicle_mask.png.")
@click.option("--origin", nargs=2, type=float, default=(-77.85, 166.67), show_default=True,
              metavar="LAT LON", help="WGS84 position of the start (local x = y = 0).")
@click.option("--heading", type=float, default=0.0, show_default=True,
              help="Constant heading of the vehicle, degrees clockwise from north.")
@click.option("--crf", type=int, default=23, show_default=True,
              help="libx264 quality (lower = better and larger).")
@click.option("--overwrite", is_flag=True, help="Replace the files of a non-empty OUT.")
@verbosity_options
@click.pass_context
def simulate(ctx, out, frames, size, fps, seed, vehicle_mask, origin, heading, crf, overwrite,
             verbose, quiet):
    """Simulate an upward-looking camera under ice with known anomalies; write it to OUT.

    OUT receives mission.mp4, nav.csv, camera.toml, truth.json and truth_map.png (see
    docs/simulator.md). Analyse and score it with:

      icemap analyze OUT/mission.mp4 --nav OUT/nav.csv --config OUT/camera.toml -o RUN

      icemap evaluate RUN --truth OUT/truth.json
    """
    setup_logging(ctx, verbose, quiet)
    from icemap.sim.mission import MissionParams
    from icemap.sim.writer import simulate as run

    params = MissionParams(frames=frames, width_px=size[0], height_px=size[1], fps=fps,
                           seed=seed, vehicle_mask=vehicle_mask, origin_lat=origin[0],
                           origin_lon=origin[1], heading_deg=heading, crf=crf)
    if quiet:
        summary = run(out, params, overwrite=overwrite)
    else:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

        with Progress("[progress.description]{task.description}", BarColumn(),
                      MofNCompleteColumn(), TimeRemainingColumn(), transient=True) as bar:
            task = bar.add_task("rendering", total=frames)
            summary = run(out, params, overwrite=overwrite,
                          progress=lambda done, total: bar.update(task, completed=done))
        click.echo(f"icemap simulate: {summary.frames} frames of {size[0]}x{size[1]} with "
                   f"{summary.n_anomalies} anomalies ({summary.n_nonblue} non-blue) in "
                   f"{summary.total_s:.1f} s -> {out}/")
        click.echo(f"  next: icemap analyze {out}/mission.mp4 --nav {out}/nav.csv "
                   f"--config {out}/camera.toml -o RUN")
