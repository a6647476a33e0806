"""``icemap evaluate RUN --truth TRUTH``: score an analysis against ground truth."""

from __future__ import annotations

from pathlib import Path

import click

from icemap.cli.options import (config_option, plural, setup_logging, truth_option,
                                verbosity_options)
from icemap.config import MatchRules


@click.command("evaluate")
@click.argument("run", type=click.Path(path_type=Path))
@truth_option("truth.json of icemap simulate, or annotations in VIAME CSV (DIVE export).",
              required=True)
@click.option("-o", "--out", type=click.Path(path_type=Path),
              help="Folder for evaluation.json and evaluation.md (default: RUN).")
@click.option("--nonblue-class", "nonblue", multiple=True, metavar="CLASS",
              help="VIAME truth: an annotation class that is coloured (repeatable; default: "
                   "every class not named as a crack, hole, deformation, white or black).")
@config_option
@click.option("--grow", type=click.IntRange(min=0),
              help="A detection matches pixels of an anomaly this close, px (match.grow_px; "
                   f"default {MatchRules().grow_px}).")
@verbosity_options
@click.pass_context
def evaluate(ctx, run, truth_path, out, nonblue, config_path, grow, verbose, quiet):
    """Score the icemap analyze output in RUN against TRUTH; write evaluation.json and .md.

    Example: icemap evaluate RUN --truth mission/truth.json
    """
    setup_logging(ctx, verbose, quiet)
    from icemap.config import load_config
    from icemap.evaluate import evaluate_run

    rules = load_config(config_path).with_values(match__grow_px=grow).match
    result = evaluate_run(run, truth_path, out_dir=out, rules=rules,
                          nonblue_classes=tuple(nonblue) or None)
    if quiet:
        return
    where = out or run
    click.echo(f"icemap evaluate: {plural(result['frames']['evaluated'], 'frame')} against "
               f"{result['truth']['kind']} truth -> {where}/evaluation.md")
    for name, s in result["methods"].items():
        acc = s["frame_accuracy_pct"]
        click.echo(f"  {name:14s} frames correct {'n/a' if acc is None else f'{acc:.1f} %'}, "
                   f"anomalies {s['anomalies']['detected']}/{s['anomalies']['total']}, "
                   f"false detections {s['detections']['false']} "
                   f"in {s['frames']['with_false_detection']} frames")
    tex, col = result.get("texture"), result.get("colour")
    if tex and tex.get("consistency_pct") is not None:
        click.echo(f"  texture consistency {tex['consistency_pct']:.1f} %, ranking "
                   f"{' < '.join(tex['ranking'])}")
    if col and col.get("within_pct") is not None:
        click.echo(f"  colour estimate within {col['tolerance_pp']} pp: {col['within_pct']:.1f} %")
