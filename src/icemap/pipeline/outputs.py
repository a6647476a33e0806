"""A run's results on disk: the chunks merged into tables, the tables written in the schema's
column order (docs/outputs.md), and ``run.json``, the run's provenance."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import pandas as pd

from icemap import __version__
from icemap.io.atomic import atomic_path, write_json
from icemap.io.tables import RunTables
from icemap.pipeline.chunks import Chunk, load_chunk
from icemap.pipeline.planner import PLAN_FILE
from icemap.pipeline.resume import STATE_DIR
from icemap.schema import count_column, output_columns

__all__ = ["RunTables", "merge_chunks", "run_info", "write_tables"]


def merge_chunks(work: Path, chunks: list[Chunk]) -> tuple[pd.DataFrame, pd.DataFrame, list]:
    """The frames and detections of every chunk, in frame order, and the skipped frames."""
    frames, dets, skipped = [], [], []
    for chunk in chunks:
        f, d, summary = load_chunk(work, chunk)
        frames.append(f)
        if len(d):
            dets.append(d)
        skipped.extend(summary["skipped"])
    # a chunk whose frames were all lost (a truncated file) has an empty table; leaving it out
    # of the concatenation keeps integer columns integers
    frames = [f for f in frames if len(f)] or frames[:1]
    frame_df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    det_df = (pd.concat(dets, ignore_index=True) if dets
              else load_chunk(work, chunks[0])[1].iloc[0:0])
    frame_df = frame_df.sort_values("frame", kind="stable").reset_index(drop=True)
    det_df = det_df.sort_values(["frame", "method", "x0", "y0"], kind="stable")
    return frame_df, det_df.reset_index(drop=True), sorted(skipped)


def in_schema(tables: RunTables, methods, source=None) -> RunTables:
    """The tables with the schema's columns in its order; every method that ran has its
    ``n_<method>_anomalies`` count (0 where a frame has none), and frames of an image folder
    (``source``) their ``file``."""
    frames = tables.frames
    for name in map(count_column, methods):
        if name not in frames:
            frames[name] = 0
    if source is not None:
        files = getattr(source, "files", None)
        if files is not None and source.kind == "images":
            # image folders: which file each frame is (frame numbers follow the sorted names)
            frames["file"] = [files[i].name for i in frames["frame"]]
    return RunTables(
        frames=frames[output_columns("frames", frames, methods)],
        detections=tables.detections[output_columns("detections", tables.detections, methods)],
        anomalies=tables.anomalies[output_columns("anomalies", tables.anomalies, methods)],
        foi=tables.foi[output_columns("frames_of_interest", tables.foi, methods)])


TABLE_FILES = ("frames", "detections", "anomalies", "frames_of_interest")


def write_tables(out: Path, tables: RunTables) -> None:
    """``frames``, ``detections``, ``anomalies`` and ``frames_of_interest``, each as ``.csv``
    and then ``.parquet`` (so the Parquet copy is the newer: readers take it), atomically."""
    for name, df in zip(TABLE_FILES, (tables.frames, tables.detections, tables.anomalies,
                                      tables.foi)):
        write_csv(df, out / f"{name}.csv")
        write_parquet(df, out / f"{name}.parquet")


def write_parquet(df: pd.DataFrame, path: Path) -> None:
    """The table as the CSV holds it (the same rounding), with its types kept."""
    with atomic_path(path) as tmp:
        df.round(_digits(df)).to_parquet(tmp, index=False)


def _digits(df: pd.DataFrame) -> dict[str, int]:
    # Six decimals everywhere (micro-units: um, 1e-6 %), eight for degrees (~1 mm).
    return {c: 8 if c in ("lat", "lon") else 6 for c in df.select_dtypes("float").columns}


def write_csv(df: pd.DataFrame, path: Path) -> None:
    with atomic_path(path) as tmp:
        df.round(_digits(df)).to_csv(tmp, index=False)


def run_info(plan, tables: RunTables, skipped: list, *, wall_s: float, analysis_s: float
             ) -> dict[str, Any]:
    """The content of ``run.json`` (docs/outputs.md) for a finished ``plan``."""
    opts, config, nav = plan.opts, plan.config, plan.nav
    frames, det, anomalies = tables.frames, tables.detections, tables.anomalies
    source_desc = plan.source_desc
    inputs: dict[str, Any] = {"source": source_desc}
    if nav is not None:
        inputs["nav"] = nav.describe()
    if opts.mask is not None:
        from icemap.io.masks import describe_mask, load_mask

        valid = load_mask(opts.mask, (plan.source.height, plan.source.width))
        inputs["mask"] = describe_mask(opts.mask, valid)
    positioned = int(frames["x"].notna().sum()) if "x" in frames else 0
    return {
        "icemap_version": __version__,
        "command": opts.command,
        "config": config.as_dict(),
        "config_differences": {k: list(v) for k, v in config.differences().items()},
        "inputs": inputs,
        "frames": {
            "in_source": source_desc.get("frame_count"),
            "selected": plan.selected,
            "analysed": len(frames),
            "skipped": len(skipped),
            "skipped_frames": [dict(frame=i, reason=r) for i, r in skipped],
            "without_position": (len(frames) - positioned) if nav is not None else None,
            "stride": opts.stride,
            "first": int(frames["frame"].iloc[0]),
            "last": int(frames["frame"].iloc[-1]),
        },
        "detections": {m: int((det["method"] == m).sum()) for m in config.pipeline.methods},
        "anomalies": _anomaly_counts(anomalies, config.pipeline.methods, config.pipeline.lead),
        "adaptive_model": None if plan.model is None else plan.model.describe(
            config.pipeline.auto_mask, config.pipeline.methods),
        "coordinates": nav.coordinates if nav is not None else None,
        "time": {"video_start_utc": None if plan.video_start is None
                 else plan.video_start.isoformat(),
                 "video_start_from": None if plan.video_start is None else (
                     "video_start" if opts.video_start is not None
                     else plan.source.start_time_from),
                 "nav_offset_s": opts.nav_offset_s},
        "timings": {"wall_s": round(wall_s, 3), "analysis_s": round(analysis_s, 3),
                    "model_fit_s": None if plan.model is None else round(plan.model.fit_s, 3),
                    "frames_per_s": round(len(frames) / analysis_s, 3) if analysis_s else None,
                    "workers": opts.workers, "engine": opts.engine,
                    "compile_s": None if opts.compile_s is None else round(opts.compile_s, 3)},
        "chunks": None if plan.chunk_plan is None else {
            k: v for k, v in plan.chunk_plan.describe().items() if k != "chunks"}
        | {"count": len(plan.chunk_plan.chunks), "file": f"{STATE_DIR}/{PLAN_FILE}"},
        # of the analysis settings only: the evaluation's [match] rules do not change a run
        "run_id": hashlib.sha256(json.dumps([source_desc.get("sha256"),
                                             plan.fingerprint["config"]],
                                            default=str).encode()).hexdigest()[:12],
    }


def _anomaly_counts(anomalies: pd.DataFrame, methods, primary: str) -> dict[str, Any]:
    """run.json ``anomalies``: the primary method's unique and static counts, and each
    method's."""
    by = {}
    for m in [primary] + [m for m in methods if m != primary]:
        mine = anomalies[anomalies["method"] == m] if len(anomalies) else anomalies
        by[m] = {"unique": len(mine), "static": int(mine["static"].sum()) if len(mine) else 0}
    return {"primary": primary, **by[primary], "by_method": by}


def write_run_info(out: Path, info: dict[str, Any]) -> None:
    write_json(out / "run.json", info)
