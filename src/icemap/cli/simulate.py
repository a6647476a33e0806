"""``icemap simulate OUT``: render an under-ice mission with known ground truth."""

from __future__ import annotations

from pathlib import Path

import click
from click.core import ParameterSource

from icemap.cli.options import parse_size, setup_logging, verbosity_options
from icemap.sim.config import PRESET_NAMES
from icemap.sim.mission import MissionParams

_M = MissionParams()


@click.command("simulate")
@click.argument("out", type=click.Path(path_type=Path), required=False)
@click.option("--preset", type=click.Choice(PRESET_NAMES), default="paper", show_default=True,
              help="Which effects: 'paper' is the paper's evenly lit mission; lit, sediment, "
                   "algae, murky, overlay and artefacts each add a group of real-footage "
                   "effects (and more anomalies); 'hard' is all of them; 'hover' stops the "
                   "vehicle 5 s over a still animal (docs/simulator.md).")
@click.option("--config", "config_path", type=click.Path(path_type=Path),
              help="TOML with [mission], [lamps], [sediment], [algae], [water], [overlay], "
                   "[artefacts], [anomalies] keys that override the preset "
                   "(icemap simulate --print-config lists them all).")
@click.option("--frames", type=int, default=_M.frames, show_default=True,
              help="Frames of the mission (the rectangle is flown once in this many).")
@click.option("--size", default=f"{_M.width_px}x{_M.height_px}", show_default=True,
              callback=parse_size,
              help="Frame size WIDTHxHEIGHT (the paper's tables use 1600x900).")
@click.option("--fps", type=float, default=_M.fps, show_default=True, help="Frame rate.")
@click.option("--seed", type=int, default=_M.seed, show_default=True,
              help="Random seed: the same seed gives the same mission.")
@click.option("--vehicle-mask", is_flag=True,
              help="Draw a vehicle part into a corner of every frame and write vehicle_mask.png.")
@click.option("--origin", nargs=2, type=float, default=(_M.origin_lat, _M.origin_lon),
              show_default=True, metavar="LAT LON",
              help="WGS84 position of the start (local x = y = 0).")
@click.option("--heading", type=float, default=_M.heading_deg, show_default=True,
              help="Constant heading of the vehicle, degrees clockwise from north.")
@click.option("--crf", type=int, default=_M.crf, show_default=True,
              help="libx264 quality (lower = better and larger; the artefacts preset uses 33).")
@click.option("--keyint", type=int, default=_M.keyint, show_default=True,
              help="Frames between keyframes; 0 = one every 2 s (the hard preset uses x264's "
                   "default, 250).")
@click.option("--print-config", is_flag=True,
              help="Print the preset's full configuration as TOML and exit (OUT is not used).")
@click.option("--overwrite", is_flag=True, help="Replace the files of a non-empty OUT.")
@verbosity_options
@click.pass_context
def simulate(ctx, out, preset, config_path, frames, size, fps, seed, vehicle_mask, origin,
             heading, crf, keyint, print_config, overwrite, verbose, quiet):
    """Simulate an upward-looking camera under ice with known anomalies; write it to OUT.

    OUT receives mission.mp4, nav.csv, camera.toml, truth.json and truth_map.png (see
    docs/simulator.md). Analyse and score it with:

      icemap analyze OUT/mission.mp4 --nav OUT/nav.csv --config OUT/camera.toml -o RUN

      icemap evaluate RUN --truth OUT/truth.json

    Options given on the command line override --config, which overrides the preset.
    """
    setup_logging(ctx, verbose, quiet)
    from icemap.sim.config import load_sim_config, preset_config, sim_config_toml
    from icemap.sim.writer import simulate as run

    given = {
        "frames": frames, "width_px": size[0], "height_px": size[1], "fps": fps, "seed": seed,
        "vehicle_mask": vehicle_mask, "origin_lat": origin[0], "origin_lon": origin[1],
        "heading_deg": heading, "crf": crf, "keyint": keyint,
    }
    option_of = {"width_px": "size", "height_px": "size", "origin_lat": "origin",
                 "origin_lon": "origin", "heading_deg": "heading"}
    mission = {k: v for k, v in given.items()
               if ctx.get_parameter_source(option_of.get(k, k)) != ParameterSource.DEFAULT}
    overrides = load_sim_config(config_path) if config_path else None
    sim = preset_config(preset, overrides=overrides, mission=mission)
    if print_config:
        click.echo(sim_config_toml(sim), nl=False)
        return
    if out is None:
        raise click.UsageError("missing OUT: name the folder to write the mission into")
    params = sim.mission
    if quiet:
        summary = run(out, sim=sim, overwrite=overwrite)
    else:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

        with Progress("[progress.description]{task.description}", BarColumn(),
                      MofNCompleteColumn(), TimeRemainingColumn(), transient=True) as bar:
            task = bar.add_task(f"rendering ({preset})", total=params.frames)
            summary = run(out, sim=sim, overwrite=overwrite,
                          progress=lambda done, total: bar.update(task, completed=done))
        click.echo(f"icemap simulate: {summary.frames} frames of {params.width_px}x"
                   f"{params.height_px} ({preset}) with {summary.n_anomalies} anomalies "
                   f"({summary.n_nonblue} non-blue) in {summary.total_s:.1f} s -> {out}/")
        click.echo(f"  next: icemap analyze {out}/mission.mp4 --nav {out}/nav.csv "
                   f"--config {out}/camera.toml -o RUN")
