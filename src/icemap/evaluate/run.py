"""Reads an ``icemap analyze`` output folder, scores it against a truth and writes the result."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from icemap import __version__
from icemap.errors import InputError, OutputError
from icemap.evaluate.paper import PAPER
from icemap.evaluate.scoring import (MatchRules, annotate_do_not_flag, colour_accuracy,
                                     match_detections, score_boxes, score_method, straddling,
                                     texture_consistency)
from icemap.evaluate.truth import Truth, load_truth
from icemap.io.atomic import write_text
from icemap.io.tables import load_run as read_run
from icemap.io.tables import parquet_beside
from icemap.methods import METHODS, default_methods

log = logging.getLogger(__name__)

DEFAULT_IOU = 0.5
"""A detection hits a truth box when their intersection over union is at least this (the
threshold of Pascal VOC and of COCO's AP50)."""



def load_run(run_dir: str | Path) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """``frames.csv``, ``detections.csv`` and ``run.json`` of an analysis folder, read by the
    one reader of an output folder (:func:`icemap.io.tables.load_run`; a folder without
    run.json is scored too, its provenance unknown)."""
    run_dir = Path(run_dir)
    if run_dir.is_dir():
        path = run_dir / "detections.csv"
        if not path.is_file() and parquet_beside(path) is None:
            raise InputError(f"{path} is missing: is {run_dir} the OUT folder of a finished "
                             "icemap analyze?")
    tables = read_run(run_dir, tables=("frames", "detections"), run_json=False)
    frames, det = tables.frames.copy(), tables.detections.copy()
    for c in ("frame", "x0", "y0", "x1", "y1"):
        det[c] = det[c].astype(np.int64)
    frames["frame"] = frames["frame"].astype(np.int64)
    det["method"] = det["method"].astype(str)
    return frames, det, tables.run


def run_methods(det: pd.DataFrame, info: dict) -> list[str]:
    """Methods to score: those the run used (run.json) and any seen in its detections."""
    ran = info.get("config", {}).get("pipeline", {}).get("methods") or list(default_methods())
    names = [m.name for m in METHODS.values() if m.paper and m.name in ran]
    names += [m for m in ran if m not in names]
    names += sorted(set(det["method"]) - set(names))
    return names


def frame_size(info: dict, truth: Truth) -> tuple[int, int]:
    """(W, H) of the analysed frames: from run.json, else from the truth."""
    src = info.get("inputs", {}).get("source", {})
    run_size = (int(src["width"]), int(src["height"])) if src.get("width") else None
    if run_size and truth.frame_size and tuple(truth.frame_size) != run_size:
        raise InputError(f"the run analysed {run_size[0]}x{run_size[1]} frames but the truth "
                         f"is for {truth.frame_size[0]}x{truth.frame_size[1]}: evaluate against "
                         "the truth of the same mission, unresized")
    size = run_size or truth.frame_size
    if size is None:
        raise InputError("the frame size is unknown: run.json of the run has no "
                         "inputs.source width/height and VIAME truth does not say it")
    return size


def evaluate(frames: pd.DataFrame, det: pd.DataFrame, truth: Truth, *, size: tuple[int, int],
             methods: list[str], rules: MatchRules = MatchRules()) -> dict:
    """All figures of docs/evaluation.md for one run (pure: tables in, a dict out)."""
    frame_area = int(size[0]) * int(size[1])
    analysed = pd.Index(frames["frame"].unique(), name="frame")
    if truth.kind == "sim":
        known = analysed.intersection(truth.frames.index)
        not_in_truth = len(analysed) - len(known)
    else:
        known, not_in_truth = analysed, 0
    if len(known) == 0:
        raise InputError("no analysed frame is in the truth: is the truth for this video?")
    fr = frames.set_index("frame").loc[known]
    ice_type = truth.frames["ice_type"].reindex(known) if truth.kind == "sim" else None
    straddle = straddling(truth.frames, rules).reindex(known) if truth.kind == "sim" else None
    out: dict[str, Any] = dict(
        icemap_version=__version__,
        truth=dict(path=truth.path, kind=truth.kind, anomalies=len(truth.anomalies),
                   anomalies_by_class={c: int((truth.anomalies["color_class"] == c).sum())
                                       for c in ("non-blue", "achromatic", "texture-only")}),
        frames=dict(evaluated=len(known), not_in_truth=int(not_in_truth),
                    straddling=int(straddle.sum()) if straddle is not None else None,
                    frame_size=list(size)),
        rules=rules.as_dict(),
        methods={},
    )
    if not truth.do_not_flag.empty:
        det = annotate_do_not_flag(det[det["frame"].isin(known)], truth, size)
    for m in methods:
        out["methods"][m] = score_method(det, truth, known, method=m, frame_area=frame_area,
                                         rules=rules, ice_type=ice_type, straddle=straddle)
    out["matches"] = truth_matches(det[det["frame"].isin(known)], truth, methods=methods,
                                   frame_area=frame_area, rules=rules)
    if truth.kind == "sim":
        out["ice_types"] = {t: int(n) for t, n in ice_type.value_counts().items()}
        if "texture_pct" in fr:
            tex = texture_consistency(fr["texture_pct"], ice_type, straddle)
            for t, row in tex["per_type"].items():
                sel = (ice_type == t).to_numpy()
                for col in ("texture_px", "n_surf", "n_gftt"):
                    if col in fr:
                        row[f"median_{col}"] = float(np.nanmedian(fr[col].to_numpy(float)[sel]))
            out["texture"] = tex
        if "nonice_pct" in fr:
            # the share a colour score should report: non-blue anomalies plus the algae that
            # cover the background (a change of scene, which a colour score should follow)
            target = truth.frames["nonice_fraction"] + truth.frames["algae_coverage"]
            out["colour"] = colour_accuracy(fr["nonice_pct"], target.reindex(known),
                                            tolerance_pp=rules.colour_tolerance_pp)
    out["paper"] = PAPER
    return out


def truth_matches(det: pd.DataFrame, truth: Truth, *, methods: list[str], frame_area: int,
                  rules: MatchRules = MatchRules()) -> list[dict]:
    """Which icemap anomalies found which truth anomaly, and from which frame on.

    One row per (truth anomaly, method, icemap anomaly) whose true detections matched it, in
    order of truth id then first frame; a truth anomaly no method found gets one row with
    ``method`` None.  ``anomaly_id`` is None for detections not linked to an anomaly.
    """
    rows: list[dict] = []
    found: set[int] = set()
    for m in methods:
        scored, _ = match_detections(det, truth, method=m, frame_area=frame_area, rules=rules)
        true = scored[scored["outcome"] == "true"]
        if not len(true):
            continue
        aid = (pd.to_numeric(true["anomaly_id"], errors="coerce") if "anomaly_id" in true
               else pd.Series(np.nan, index=true.index))
        true = true.assign(_aid=aid.fillna(-1).astype(np.int64))
        for (tid, a), g in true.groupby(["truth_id", "_aid"]):
            first = g.sort_values("frame").iloc[0]
            rows.append(dict(truth_id=int(tid), method=m, anomaly_id=None if a < 0 else int(a),
                             first_frame=int(first["frame"]),
                             first_time_s=(float(first["time_s"]) if "time_s" in g
                                           and pd.notna(first["time_s"]) else None),
                             detections=len(g), frames=int(g["frame"].nunique())))
            found.add(int(tid))
    kinds = truth.anomalies.set_index("anomaly_id") if len(truth.anomalies) else None
    for tid in sorted(int(t) for t in truth.visible["anomaly_id"].unique()):
        if tid not in found:
            rows.append(dict(truth_id=tid, method=None, anomaly_id=None, first_frame=None,
                             first_time_s=None, detections=0, frames=0))
    for r in rows:
        k = kinds.loc[r["truth_id"]] if kinds is not None and r["truth_id"] in kinds.index \
            else None
        r["kind"] = None if k is None else str(k["kind"])
        r["color_class"] = None if k is None else str(k["color_class"])
    order = {m: i for i, m in enumerate(methods)}
    rows.sort(key=lambda r: (r["truth_id"], r["first_frame"] is None, r["first_frame"] or 0,
                             order.get(r["method"], len(order)), r["anomaly_id"] or 0))
    return rows


def evaluate_run(run_dir: str | Path, truth_path: str | Path, *, out_dir: str | Path | None = None,
                 rules: MatchRules = MatchRules(),
                 nonblue_classes: tuple[str, ...] | None = None, frame_offset: int = 0,
                 min_iou: float = DEFAULT_IOU, exhaustive: bool = False) -> dict:
    """Score the analysis in ``run_dir`` against ``truth_path``; write evaluation.json and .md.

    Parameters
    ----------
    run_dir : path
        The OUT folder of ``icemap analyze``.
    truth_path : path
        ``truth.json`` of ``icemap simulate``; or box annotations: a VIAME CSV, a COCO JSON, a
        Pascal VOC XML file or a folder of them.
    out_dir : path, optional
        Where to write (default: ``run_dir``).
    rules : MatchRules
        The simulator truth's matching rules.
    nonblue_classes : tuple of str, optional
        Annotations: the classes that are coloured (non-blue).
    frame_offset : int
        Annotations: added to the frame numbers they give (-1 when they count from 1).
    min_iou : float
        Annotations: the IoU of a detection with a truth box that makes it a hit.
    exhaustive : bool
        VIAME: frames the CSV does not list hold nothing (are scored as annotated-empty).

    Returns
    -------
    dict
        The content of ``evaluation.json``.

    Raises
    ------
    InputError
        The run or the truth is unreadable, or no annotated frame is a frame of the run.
    """
    from icemap.evaluate.annotations import load_annotations, on_run, sniff
    from icemap.evaluate.report import evaluation_markdown

    if not 0.0 < float(min_iou) <= 1.0:
        raise InputError(f"--iou must lie in (0, 1], got {min_iou!r}")
    frames, det, info = load_run(run_dir)
    truth_path = Path(truth_path)
    if not truth_path.exists():
        raise InputError(f"truth {truth_path} does not exist: pass --truth truth.json (from "
                         "icemap simulate), a VIAME CSV, a COCO JSON or Pascal VOC XML")
    if sniff(truth_path) == "sim":
        truth = load_truth(truth_path, nonblue_classes=nonblue_classes)
        size = frame_size(info, truth)
        result = evaluate(frames, det, truth, size=size, methods=run_methods(det, info),
                          rules=rules)
    else:
        ann = load_annotations(truth_path, exhaustive=exhaustive)
        size = _run_size(info)
        placed = on_run(ann, frames, size, frame_offset=frame_offset)
        result = evaluate_boxes(det, ann, placed, size=size, methods=run_methods(det, info),
                                min_iou=min_iou, nonblue_classes=nonblue_classes)
    result["run"] = dict(path=str(run_dir), run_id=info.get("run_id"),
                         command=info.get("command"))
    out = Path(out_dir) if out_dir is not None else Path(run_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        write_text(out / "evaluation.json", json.dumps(result, indent=2) + "\n")
        write_text(out / "evaluation.md", evaluation_markdown(result))
    except OSError as exc:
        raise OutputError(f"cannot write the evaluation into {out}: {exc.strerror}") from None
    log.info("evaluation written to %s", out)
    return result


def _run_size(info: dict) -> tuple[int, int]:
    src = info.get("inputs", {}).get("source", {})
    if not src.get("width") or not src.get("height"):
        raise InputError("the run's frame size is unknown (run.json has no inputs.source "
                         "width/height): re-run icemap analyze")
    return int(src["width"]), int(src["height"])


def evaluate_boxes(det: pd.DataFrame, ann, placed, *, size: tuple[int, int],
                   methods: list[str], min_iou: float = DEFAULT_IOU,
                   nonblue_classes: tuple[str, ...] | None = None) -> dict:
    """The evaluation against box annotations (``placed``: them on the run's frames)."""
    from icemap.evaluate.truth import annotation_color_class

    labels = sorted(set(placed.boxes["label"]) | set(ann.boxes["label"]))
    color_class = {lab: annotation_color_class(lab, nonblue_classes) for lab in labels}
    objects = placed.boxes.drop_duplicates("truth_id")
    by_class = {c: int(sum(color_class.get(lab, "non-blue") == c for lab in objects["label"]))
                for c in ("non-blue", "achromatic", "texture-only")}
    out: dict[str, Any] = dict(
        icemap_version=__version__,
        truth=dict(path=ann.path, kind=ann.kind, anomalies=len(objects),
                   anomalies_by_class=by_class, boxes=len(placed.boxes),
                   classes={lab: color_class[lab] for lab in labels if lab},
                   annotated_frames=placed.annotated, unmatched_frames=placed.unmatched,
                   exhaustive=ann.exhaustive, rescaled_from=placed.rescaled_from),
        frames=dict(evaluated=len(placed.frames), not_in_truth=None, straddling=None,
                    frame_size=list(size)),
        rules=dict(min_iou=min_iou, one_to_one=True, scored="annotated frames only"),
        methods={},
    )
    matches: list[dict] = []
    for m in methods:
        scores, scored = score_boxes(det, placed, method=m, min_iou=min_iou,
                                     color_class=color_class)
        out["methods"][m] = scores
        true = scored[scored["outcome"] == "true"]
        aid = (pd.to_numeric(true["anomaly_id"], errors="coerce") if "anomaly_id" in true
               else pd.Series(np.nan, index=true.index)).fillna(-1).astype(np.int64)
        for (tid, a), g in true.assign(_aid=aid).groupby(["truth_id", "_aid"]):
            first = g.sort_values("frame").iloc[0]
            matches.append(dict(truth_id=int(tid), method=m,
                                anomaly_id=None if a < 0 else int(a),
                                first_frame=int(first["frame"]),
                                first_time_s=float(first["time_s"]) if "time_s" in g
                                and pd.notna(first["time_s"]) else None,
                                detections=len(g), frames=int(g["frame"].nunique())))
    found = {r["truth_id"] for r in matches}
    label_of = dict(zip(objects["truth_id"], objects["label"]))
    for tid in sorted(int(t) for t in objects["truth_id"]):
        if tid not in found:
            matches.append(dict(truth_id=tid, method=None, anomaly_id=None, first_frame=None,
                                first_time_s=None, detections=0, frames=0))
    for r in matches:
        lab = label_of.get(r["truth_id"], "")
        r["kind"] = lab or None
        r["color_class"] = color_class.get(lab, "non-blue")
    order = {m: i for i, m in enumerate(methods)}
    matches.sort(key=lambda r: (r["truth_id"], r["first_frame"] is None, r["first_frame"] or 0,
                                order.get(r["method"], len(order)), r["anomaly_id"] or 0))
    out["matches"] = matches
    return out
