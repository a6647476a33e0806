"""The run's background model: fitted once, before the chunks, on a bounded sample of its frames.

The ``adaptive`` method compares every frame with what this run's ice usually looks like
(:mod:`icemap.core.adaptive`). The pipeline fits that model here, in a first pass over a sample
spread over the selected frames - keyframes where the video has enough of them, since a keyframe
decodes alone, while any other frame costs the decoding of its group of pictures, so where they
are too few, frames soon after them (:func:`sample_indices`); a folder's images; the one
image - stores it in ``OUT/.icemap/adaptive_model.npz`` (so ``--resume`` reuses
it) and writes its static mask to ``OUT/static_mask.png``, white = analysed (the ``--mask``
convention), so it can be inspected, edited and given back as ``--mask``, and the optics' mask
(vignetted corners, a blown-out glare: too dark or bright to analyse) apart, to
``OUT/optics_mask.png``.

Chunk tasks carry the model file's path; every worker (local process or Dask) loads it once
(:func:`load_model`), so any number of workers and either engine see the same model.
``pipeline.auto_mask`` decides which methods the static mask applies to (:func:`frame_mask`).
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from icemap.config import AnalysisConfig, PipelineParams
from icemap.errors import OutputError
from icemap.io.atomic import atomic_path
from icemap.methods import model_methods

logger = logging.getLogger(__name__)

MODEL_FILE = "adaptive_model.npz"        # in OUT/.icemap
STATIC_MASK_FILE = "static_mask.png"     # in OUT
OPTICS_MASK_FILE = "optics_mask.png"     # in OUT
_KEY = "icemap_fit_key"                  # the fit's settings, stored beside the model's arrays


@dataclass(frozen=True)
class RunModel:
    """The fitted (or reused) background model of one run, as the rest of the pipeline sees it."""

    path: str                   # the model file, for the chunk tasks
    summary: dict[str, Any]     # BackgroundModel.describe()
    sample: tuple[int, ...]     # the source frames it was fitted on
    fit_s: float                # seconds spent sampling and fitting (0 when reused)
    reused: bool
    static_mask: str | None     # OUT/static_mask.png, when the model has a static mask
    masked_px: int              # pixels the static mask takes out
    optics_mask: str | None = None  # OUT/optics_mask.png, when the model has an optics mask
    optics_px: int = 0          # pixels the optics mask takes out
    warnings: tuple[str, ...] = ()  # what the run should be told about its masks

    def describe(self, auto_mask: str, methods) -> dict[str, Any]:
        """``run.json``'s ``adaptive_model`` entry."""
        applied = ([] if self.static_mask is None or auto_mask == "off"
                   else list(methods) if auto_mask == "all"
                   else [m for m in methods if m == auto_mask])
        return {"model": self.summary, "file": f".icemap/{MODEL_FILE}",
                "sample_frames": list(self.sample), "fit_s": round(self.fit_s, 3),
                "reused": self.reused,
                "static_mask": None if self.static_mask is None else {
                    "path": STATIC_MASK_FILE, "masked_px": self.masked_px,
                    "auto_mask": auto_mask, "applied_to": applied},
                "optics_mask": None if self.optics_mask is None else {
                    "path": OPTICS_MASK_FILE, "masked_px": self.optics_px,
                    "applied_to": applied},
                "warnings": list(self.warnings)}


def needs_model(config: AnalysisConfig) -> bool:
    """Whether the run fits a background model: a method that scores against one runs (its
    registry entry's ``run_model``), or the static mask is to be given to every method."""
    return bool(model_methods(config.pipeline.methods)) or config.pipeline.auto_mask == "all"


# Reading a frame between keyframes decodes the frames before it in its group of pictures. Where
# a video has too few keyframes for the sample, the sample is drawn from the frames close enough
# after a keyframe that reading it decodes at most about this many frames per sampled frame
# (icemap's choice: 16 x 40 = 640 frames, 2-3 s of one 1080p core; a clip of up to 640 frames,
# each preset's 600, keeps its evenly spread sample).
DECODE_PER_SAMPLE = 16


def sample_indices(start: int, stop: int, *, stride: int, n: int,
                   keyframes: np.ndarray | None = None) -> list[int]:
    """At most ``n`` source frames spread evenly over the selection ``[start, stop)``.

    With ``keyframes`` (a video's keyframe indices), the sample is drawn from the keyframes of
    the selection when it holds at least ``n`` of them (each decodes without its group of
    pictures). Otherwise it is drawn from the selected frames (``index % stride == 0``) - only
    from those within ``reach`` frames after a keyframe when the selection is longer than
    ``DECODE_PER_SAMPLE * n`` frames, ``reach`` being that budget shared out over the groups of
    pictures the selection touches: the sample still spans the whole selection, and reading it
    decodes a bounded number of frames however far apart the keyframes are. Each pick is the
    middle of one of ``n`` equal parts of what it is drawn from, so the sample depends on the
    selection and the keyframes alone.
    """
    first = -(-start // stride) * stride
    pool = np.arange(first, stop, stride, dtype=np.int64)
    if keyframes is not None and len(keyframes):
        every = np.sort(np.asarray(keyframes, np.int64))
        kf = every[(every >= start) & (every < stop)]
        if len(kf) >= n:
            pool = kf
        elif len(pool) > n and stop - start > DECODE_PER_SAMPLE * n:
            pool = _near_keyframes(pool, every, DECODE_PER_SAMPLE * n, n)
    if len(pool) <= n:
        return pool.tolist()
    picks = ((np.arange(n) + 0.5) * len(pool) / n).astype(np.int64)
    return pool[picks].tolist()


def _near_keyframes(pool: np.ndarray, keyframes: np.ndarray, budget: int, n: int
                    ) -> np.ndarray:
    """The frames of ``pool`` within ``budget`` / (groups of pictures it touches) frames after
    the keyframe before them (frames before the first keyframe count from frame 0); ``pool``
    itself when fewer than ``n`` of its frames are that close."""
    group = np.searchsorted(keyframes, pool, side="right") - 1
    since = pool - np.where(group >= 0, keyframes[np.maximum(group, 0)], 0)
    reach = -(-budget // len(np.unique(group)))
    near = pool[since < reach]
    return near if len(near) >= n else pool


def _fit_key(config: AnalysisConfig, source_desc: dict, sample: list[int],
             mask_digest: str | None) -> str:
    """What the model depends on: the source, the sample, the user mask, the parameters."""
    key = dict(source=source_desc.get("sha256"), sample=sample, mask=mask_digest,
               adaptive=config.adaptive.as_dict())
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()


def fit_run_model(source, out: str | Path, *, config: AnalysisConfig, start: int, stop: int,
                  stride: int, source_desc: dict, mask: np.ndarray | None,
                  mask_digest: str | None, resume: bool, progress=None) -> RunModel:
    """Fit the run's background model (or, resuming, reuse the stored one) and write it.

    Parameters
    ----------
    source : FrameSource
        The open input; its frames ``sample_indices(...)`` are read.
    out : path
        The output folder: ``.icemap/adaptive_model.npz`` and ``static_mask.png`` go there.
    start, stop, stride : int
        The selected frames.
    source_desc : dict
        ``source.describe()`` (its sha256 identifies the input).
    mask : (H, W) bool array, optional
        The user's ``--mask`` (True = analysed).
    mask_digest : str, optional
        The mask file's sha256, for the fit's key.
    resume : bool
        Reuse a stored model fitted with the same key; one fitted otherwise is an error.
    progress : object with ``stage(text)``, optional
        Told what the fit pass does.
    """
    from icemap.core.adaptive import BackgroundModel, fit_background

    out = Path(out)
    path = out / ".icemap" / MODEL_FILE
    keyframes = getattr(source, "keyframe_indices", None)
    sample = sample_indices(start, stop, stride=stride, n=config.adaptive.sample_frames,
                            keyframes=None if keyframes is None else keyframes())
    key = _fit_key(config, source_desc, sample, mask_digest)
    if resume and path.exists():
        model, stored = _read(path, BackgroundModel)
        if stored != key:
            raise OutputError(f"cannot resume: the background model in {path.parent} was "
                              f"fitted with other settings; repeat them, or use --overwrite to "
                              f"start again")
        _tell(progress, f"{Path(str(getattr(source, 'path', ''))).name}: reusing the stored "
                        f"background model")
        return _finish(out, model, sample, 0.0, reused=True, params=config.adaptive)
    t0 = time.perf_counter()
    name = Path(str(getattr(source, "path", ""))).name
    _tell(progress, f"{name}: fitting the background model on {len(sample)} frames ...")
    frames = [frame for _, _, frame in source.read_frames(sample)]
    if not frames:
        raise OutputError(f"no frame of {source.path} could be decoded for the background "
                          f"model: check the file with ffprobe")
    model = fit_background(frames, mask=mask, params=config.adaptive)
    _write(path, model, key)
    fit_s = time.perf_counter() - t0
    _tell(progress, f"{name}: background model fitted in {fit_s:.1f} s")
    return _finish(out, model, sample, fit_s, reused=False, params=config.adaptive)


def _finish(out: Path, model, sample: list[int], fit_s: float, *, reused: bool,
            params) -> RunModel:
    written = {}
    for name, valid in ((STATIC_MASK_FILE, model.static_mask),
                        (OPTICS_MASK_FILE, model.optics_mask)):
        png = out / name
        if valid is None:
            png.unlink(missing_ok=True)
            written[name] = (None, 0)
        else:
            write_mask_png(valid, png)
            written[name] = (str(png), int(np.count_nonzero(~valid)))
    warnings = []
    masked = written[STATIC_MASK_FILE][1]
    if model.static_mask is not None and masked > params.static_max_share * model.static_mask.size:
        warnings.append(
            f"the static mask leaves out {100.0 * masked / model.static_mask.size:.1f} % of the "
            f"frame (more than adaptive.static_max_share, {100.0 * params.static_max_share:g} "
            f"%): look at {STATIC_MASK_FILE}; if it hides the scene, run with --no-auto-mask "
            f"or give your own --mask")
    few = few_frames_warning(model.kind_frames)
    if few:
        warnings.append(few)
    for text in warnings:
        logger.warning("%s", text)
    return RunModel(path=str(out / ".icemap" / MODEL_FILE), summary=model.describe(),
                    sample=tuple(int(i) for i in sample), fit_s=fit_s, reused=reused,
                    static_mask=written[STATIC_MASK_FILE][0], masked_px=masked,
                    optics_mask=written[OPTICS_MASK_FILE][0],
                    optics_px=written[OPTICS_MASK_FILE][1], warnings=tuple(warnings))


def few_frames_warning(kind_frames) -> str | None:
    """What the run is told when some of its scene kinds hold too few sampled frames to learn
    a background from (``adaptive`` learnt those from the frames' border instead)."""
    from icemap.core.adaptive import FEW_FRAMES

    counts = np.asarray(kind_frames, np.int64)
    few = int(counts[counts < FEW_FRAMES].sum())
    if few == 0:
        return None
    total = int(counts.sum())
    what = (f"{few} of the {total} sampled frames are" if few < total else
            "the sample holds only " + (f"{total} frame" if total == 1 else f"{total} frames")
            + ", all")
    return (f"adaptive: {what} in scene kinds of fewer than {FEW_FRAMES} frames (a still, a "
            f"few frames, or images unlike each other): too few to learn a background from, so "
            f"those kinds' background was learnt from their frames' border instead (an object "
            f"in the middle of the view stays novel)")


def write_mask_png(valid: np.ndarray, path: Path) -> None:
    """A mask as ``--mask`` reads it: white = analysed, black = ignored (written atomically)."""
    import cv2

    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), np.where(valid, 255, 0).astype(np.uint8)):
            raise OutputError(f"cannot write {path}: check that the folder is writable")


def _write(path: Path, model, key: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **model.to_arrays(), **{_KEY: np.array(key)})


def _read(path: Path, model_class):
    with np.load(path, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    key = str(arrays.pop(_KEY, ""))
    return model_class.from_arrays(arrays), key


@functools.lru_cache(maxsize=4)
def _cached(path: str, mtime_ns: int, size: int, auto_mask: str):
    # keyed by mtime and size too: a long-lived Dask worker outlives a run
    from icemap.core.adaptive import BackgroundModel

    model = _read(Path(path), BackgroundModel)[0]
    if auto_mask == "off" and model.analysed is not None:
        model = replace(model, static_mask=None, optics_mask=None)
    return model


def load_model(path: str | None, auto_mask: str = PipelineParams().auto_mask):
    """The model a chunk task names, loaded once per process, or None.

    With ``auto_mask="off"`` it comes without its static and optics masks, so the adaptive
    method does not apply them either.
    """
    if path is None:
        return None
    st = os.stat(path)
    return _cached(str(path), st.st_mtime_ns, st.st_size, auto_mask)


def frame_mask(model, user_mask: np.ndarray | None, auto_mask: str) -> np.ndarray | None:
    """The mask the frames are analysed with, as ``pipeline.auto_mask`` says.

    ``adaptive`` and ``off``: the user's mask (the adaptive method applies the model's static
    and optics masks itself, when the model has them); ``all``: the user's mask and both, for
    every method.
    """
    analysed = None if model is None else model.analysed
    if auto_mask != "all" or analysed is None:
        return user_mask
    if user_mask is None:
        return analysed
    return analysed & (np.asarray(user_mask) != 0)


def _tell(progress, text: str) -> None:
    stage = getattr(progress, "stage", None)
    if stage is not None:
        stage(text)
    else:
        logger.info("%s", text)
