"""``icemap evaluate RUN --truth TRUTH``: score an analysis against ground truth."""

from __future__ import annotations

from pathlib import Path

import click

from icemap.cli.options import (config_option, plural, setup_logging, truth_option,
                                verbosity_options)
from icemap.config import MatchRules


@click.command("evaluate")
@click.argument("run", type=click.Path(path_type=Path))
@truth_option("truth.json of icemap simulate, or box annotations: a VIAME CSV (DIVE export), "
              "a COCO JSON, a Pascal VOC XML file or a folder of them.", required=True)
@click.option("--truth-frame-offset", "frame_offset", type=int, default=0, show_default=True,
              help="Annotations: added to the frame numbers they give (-1 when they count "
                   "frames from 1).")
@click.option("--iou", "min_iou", type=click.FloatRange(0, 1, min_open=True), default=0.5,
              show_default=True,
              help="Annotations: IoU with a truth box that makes a detection a hit.")
@click.option("--exhaustive", is_flag=True,
              help="VIAME: every frame the CSV does not list was looked at and holds nothing "
                   "(default: only listed frames are scored).")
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
def evaluate(ctx, run, truth_path, frame_offset, min_iou, exhaustive, out, nonblue,
             config_path, grow, verbose, quiet):
    """Score the icemap analyze output in RUN against TRUTH; write evaluation.json and .md.

    Against annotations only the annotated frames are scored; a detection is a hit when its
    IoU with a truth box is at least --iou, one per box (docs/evaluation.md).

    \b
    Examples:
      icemap evaluate RUN --truth mission/truth.json
      icemap evaluate RUN --truth annotations.csv --exhaustive
      icemap evaluate RUN --truth voc-folder/ --truth-frame-offset -1
    """
    setup_logging(ctx, verbose, quiet)
    from icemap.config import load_config
    from icemap.evaluate import evaluate_run

    rules = load_config(config_path).with_values(match__grow_px=grow).match
    result = evaluate_run(run, truth_path, out_dir=out, rules=rules,
                          nonblue_classes=tuple(nonblue) or None, frame_offset=frame_offset,
                          min_iou=min_iou, exhaustive=exhaustive)
    if quiet:
        return
    where = out or run
    click.echo(f"icemap evaluate: {plural(result['frames']['evaluated'], 'frame')} against "
               f"{result['truth']['kind']} truth -> {where}/evaluation.md")
    if result["truth"]["kind"] != "sim":
        _echo_boxes(result)
        return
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


def _echo_boxes(result: dict) -> None:
    t = result["truth"]
    click.echo(f"  {t['boxes']} truth boxes of {t['anomalies']} objects on the scored frames; "
               f"a hit: IoU >= {result['rules']['min_iou']}, one per box")
    for name, s in result["methods"].items():
        d, b = s["detections"], s["boxes"]
        prec = "n/a" if d["precision_pct"] is None else f"{d['precision_pct']:.1f} %"
        rec = "n/a" if b["recall_pct"] is None else f"{b['recall_pct']:.1f} %"
        click.echo(f"  {name:14s} precision {prec} ({d['true']} of {d['true'] + d['false']} "
                   f"detections), recall {rec} ({b['found']} of {b['truth']} boxes)")
        for cls, c in s.get("per_class", {}).items():
            if len(s["per_class"]) > 1:
                click.echo(f"  {'':14s}   {cls}: {c['found']} of {c['boxes']} found")
