"""``icemap demo [OUT]``: simulate a short mission, analyse it, evaluate it, build the report."""

from __future__ import annotations

import json
from pathlib import Path

import click

from icemap.cli.options import (parse_size, plural, setup_logging, verbosity_options,
                                workers_option)

_MARKER = "icemap-demo.json"


def _prepare(out: Path) -> None:
    from icemap.errors import OutputError

    if out.exists() and not out.is_dir():
        raise OutputError(f"{out} is a file: give a folder for the demo")
    if out.exists() and any(out.iterdir()) and not (out / _MARKER).exists():
        raise OutputError(f"{out} is not empty and holds no earlier demo: give another folder, "
                          f"e.g. icemap demo icemap-demo")
    out.mkdir(parents=True, exist_ok=True)


@click.command("demo")
@click.argument("out", type=click.Path(path_type=Path), default="icemap-demo")
@click.option("--frames", type=int, default=300, show_default=True,
              help="Frames of the simulated mission.")
@click.option("--size", default="1280x720", show_default=True, callback=parse_size,
              help="Frame size WIDTHxHEIGHT.")
@click.option("--seed", type=int, default=0, show_default=True, help="Simulation seed.")
@workers_option("Worker processes for the analysis.")
@verbosity_options
@click.pass_context
def demo(ctx, out, frames, size, seed, workers, verbose, quiet):
    """Run the whole chain on a simulated under-ice mission and say where to look.

    OUT (default icemap-demo) receives mission/ (video, nav, truth of `icemap simulate`) and
    run/ (the tables of `icemap analyze`, evaluation.md of `icemap evaluate`, report.html).
    Running it again replaces an earlier demo in the same folder.
    """
    setup_logging(ctx, verbose, quiet)
    from icemap.cli.progress import BarProgress, render_bar
    from icemap.config import load_config
    from icemap.evaluate.run import evaluate_run
    from icemap.pipeline.run import AnalyzeOptions, analyze_mission
    from icemap.report import build_report
    from icemap.sim.mission import MissionParams
    from icemap.sim.writer import simulate

    _prepare(out)
    mission, run = out / "mission", out / "run"
    say = (lambda msg: None) if quiet else (lambda msg: click.echo(msg, err=True))

    say(f"1/4 simulating {frames} frames of {size[0]}x{size[1]} under the ice ...")
    params = MissionParams(frames=frames, width_px=size[0], height_px=size[1], seed=seed)
    with render_bar(frames, quiet=quiet) as progress:
        simulate(mission, params, overwrite=True, progress=progress)

    say("2/4 analysing the video with its navigation ...")
    config = load_config(mission / "camera.toml")
    options = AnalyzeOptions(nav=mission / "nav.csv", workers=workers, overwrite=True,
                             command=f"icemap demo {out}")
    info = analyze_mission(mission / "mission.mp4", run, config=config, options=options,
                           progress=BarProgress(quiet))

    say("3/4 scoring it against the simulation's truth ...")
    evaluation = evaluate_run(run, mission / "truth.json")

    say("4/4 building the report ...")
    page = build_report(run, truth=mission / "truth.json")
    (out / _MARKER).write_text(json.dumps({"frames": frames, "size": list(size), "seed": seed}))

    if not quiet:
        f = info["frames"]
        click.echo(f"\nanalysed {plural(f['analysed'], 'frame')} in "
                   f"{info['timings']['analysis_s']:.1f} s (start-up included); "
                   f"{plural(info['anomalies']['unique'], 'unique anomaly', 'unique anomalies')}")
        for line in _headline(evaluation, info["anomalies"].get("primary")):
            click.echo(f"  {line}")
        click.echo(f"\nopen the report:    {page}")
        click.echo(f"evaluation tables:  {run / 'evaluation.md'}")
        click.echo(f"ranked frames:      {run / 'frames_of_interest.csv'}")


def _headline(evaluation: dict, primary: str | None = None) -> list[str]:
    """A few lines of the evaluation: anomalies found and false frames per method, the
    primary method first."""
    methods = evaluation.get("methods", {})
    lines = []
    for method in sorted(methods, key=lambda m: m != primary):
        m = methods[method]
        a, f = m["anomalies"], m["frames"]
        lines.append(f"{method:<14} found {a['detected']} of {a['total']} anomalies "
                     f"({'/'.join(m['scored_on'])}); frame accuracy "
                     f"{m['frame_accuracy_pct']:.1f} %; "
                     f"{plural(f['with_false_detection'], 'frame')} with a false detection")
    return lines
