"""The output folder's state between runs: what may be resumed, and what must not change.

``OUT/.icemap/plan.json`` records the fingerprint of a run (source, configuration, frame range,
stride, mask); ``--resume`` continues only a run with the same fingerprint, and reuses only the
chunk markers that cover the same frames (:func:`~icemap.pipeline.chunks.chunk_done`).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from icemap.config import AnalysisConfig
from icemap.errors import OutputError
from icemap.io.atomic import write_json, write_text

__all__ = ["FINISHED", "OUTPUT_FILES", "STATE_DIR", "check_out", "fingerprint", "finished",
           "mark_finished", "prepare_out", "record_plan", "resume_conflict"]

STATE_DIR = ".icemap"
FINISHED = "finished"   # in STATE_DIR: the run finished and its chunks were removed
OUTPUT_FILES = ("frames.csv", "frames.parquet", "detections.csv", "detections.parquet",
                "anomalies.csv", "anomalies.parquet", "frames_of_interest.csv",
                "frames_of_interest.parquet", "run.json")


def check_out(out: Path, *, resume: bool, overwrite: bool) -> None:
    """Refuse an output that is a file, or a non-empty folder without ``resume``/``overwrite``."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"output {out} is a file: give a folder for `out`")
    busy = out.exists() and any(out.iterdir())
    if busy and not (resume or overwrite):
        raise OutputError(f"output folder {out} is not empty: add `resume` to continue the run "
                          f"in it, or `overwrite` to replace its results")


def prepare_out(out: Path, *, resume: bool, overwrite: bool) -> None:
    """Check ``out``, clear an earlier run's results when overwriting, make the state folder."""
    check_out(out, resume=resume, overwrite=overwrite)
    if overwrite and not resume:
        from icemap.pipeline.background import STATIC_MASK_FILE

        shutil.rmtree(out / STATE_DIR, ignore_errors=True)
        for name in (*OUTPUT_FILES, STATIC_MASK_FILE):
            (out / name).unlink(missing_ok=True)
    (out / STATE_DIR / "chunks").mkdir(parents=True, exist_ok=True)


def fingerprint(source_desc: dict, config: AnalysisConfig, *, stride: int, start: int,
                stop: int, mask_digest: str | None) -> dict[str, Any]:
    """What must not change between a run and its resumption (the ``[match]`` rules of the
    evaluation do not change an analysis)."""
    analysis = {k: v for k, v in config.as_dict().items() if k != "match"}
    keys = ("path", "size_bytes", "sha256", "frame_count", "image_topic")
    return dict(source={k: source_desc[k] for k in keys if k in source_desc},
                config=analysis, stride=stride, start=start, stop=stop, mask=mask_digest)


def resume_conflict(state: Path, fingerprint: dict, resume: bool) -> None:
    """Refuse to resume a run made with other settings (reads only)."""
    plan = state / "plan.json"
    if plan.exists() and resume:
        before = json.loads(plan.read_text())
        if before != json.loads(json.dumps(fingerprint)):
            changed = [k for k in fingerprint if before.get(k) != json.loads(
                json.dumps(fingerprint[k]))]
            raise OutputError(
                f"cannot resume: the run in {state.parent} used other {', '.join(changed)}; "
                f"repeat its settings, or use `overwrite` to start again")


def finished(out: Path, fingerprint: dict) -> bool:
    """The run in ``out`` finished with these settings and its chunks were removed."""
    state = out / STATE_DIR
    return ((state / FINISHED).is_file() and (out / "run.json").is_file()
            and (state / "plan.json").is_file()
            and json.loads((state / "plan.json").read_text()) == json.loads(
                json.dumps(fingerprint)))


def mark_finished(out: Path, run_id: str) -> None:
    """Once the outputs are written the chunks are not needed: remove them, and mark the run
    finished so that ``resume`` keeps its outputs instead of analysing it again."""
    shutil.rmtree(out / STATE_DIR / "chunks", ignore_errors=True)
    write_text(out / STATE_DIR / FINISHED, run_id + "\n")


def record_plan(state: Path, fingerprint: dict, resume: bool) -> None:
    """Check a resumption against the recorded fingerprint, then record this run's."""
    resume_conflict(state, fingerprint, resume)
    write_json(state / "plan.json", fingerprint, indent=1)
