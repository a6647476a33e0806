"""Scoring one frame against the run's background model (the ``adaptive`` method's per-frame
step): each grid cell's novelty, the frame's colour and texture novelty, its scene kind."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from icemap.config import AdaptiveParams
from icemap.core.adaptive._fit import fit_background
from icemap.core.adaptive._kernels import (N_ROWS, ROW_LINE, ROW_NOVELTY, ROW_SHADING,
                                           ROW_TEXTURE, cell_novelty, line_novelty,
                                           shading_novelty)
from icemap.core.adaptive._model import (AB_MIN, KIND_TEXTURE_WEIGHT, LAB_STEP,
                                         BackgroundModel, CellGrid, cell_lines, combined_valid,
                                         frame_cells, frame_descriptor)
from icemap.core.adaptive._regions import frame_detections
from icemap.core.results import Detection
from icemap.core.validate import check_frame, check_mask
from icemap.errors import InputError


@dataclass(frozen=True)
class AdaptiveResult:
    """What the adaptive method says about one frame."""

    detections: tuple[Detection, ...]
    colour_novelty_pct: float
    texture_novelty: float
    scene_kind: int

    def as_record(self) -> dict:
        return dict(colour_novelty_pct=self.colour_novelty_pct,
                    texture_novelty=self.texture_novelty, scene_kind=self.scene_kind)


# --------------------------------------------------------------------------- per frame
def adaptive_anomalies(frame: np.ndarray, /, *, model: BackgroundModel,
                       mask: np.ndarray | None = None,
                       params: AdaptiveParams = AdaptiveParams(),
                       gray: np.ndarray | None = None) -> AdaptiveResult:
    """Regions of one frame that the run's background does not explain.

    Parameters
    ----------
    frame : (H, W, 3) uint8 BGR array
        Of the size the model was fitted on.
    model : BackgroundModel
        From :func:`fit_background`.
    mask : (H, W) array, optional
        The user's valid pixels (non-zero); the model's static mask is applied as well.
    params : AdaptiveParams
    gray : (H, W) uint8 array, optional
        The frame's grey plane when the caller has it already (OpenCV's BGR -> grey).

    Returns
    -------
    AdaptiveResult
        Detections (``method="adaptive"``, ``score`` 0..1, ``extra["reason"]``), the share of
        valid pixels whose colour the run's reference background does not explain (yellower
        than it), the share of valid pixels of novel texture for the frame's scene kind, and
        that kind.
    """
    check_frame(frame)
    if frame.shape[:2] != tuple(model.shape):
        raise InputError(f"frame is {frame.shape[1]}x{frame.shape[0]} but the adaptive model "
                         f"was fitted on {model.shape[1]}x{model.shape[0]} frames: fit it on "
                         "frames of this input")
    valid_px = combined_valid(model, check_mask(mask, frame.shape[:2]))
    return _adaptive(frame, model, valid_px, params, gray)


def _adaptive(frame, model: BackgroundModel, valid_px, params: AdaptiveParams, gray=None
              ) -> AdaptiveResult:
    if gray is None:
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    cells = frame_cells(frame, model.grid, model.flat_field, valid_px, gray, model.exposure)
    desc = frame_descriptor(cells)
    kind = int(np.linalg.norm(model.kind_centres - desc, axis=1).argmin())
    lab = cells.lab.reshape(-1, 3)
    valid = cells.valid.ravel()
    tables = model.scoring
    out = np.empty((N_ROWS, len(lab)), np.float32)  # the shading and line rows: below
    allowed = _kinds_around(cells, model, kind).ravel()
    # What of each cell's colour is known: all (0), its lightness (1: clipped), its chroma
    # (2: where the flat field is capped the lamp's fall-off is corrected only in part).
    cues = np.where(cells.clipped, np.int8(1), tables.dim_cue).ravel()
    dim = (cues == 2) & valid
    if dim.any() and (valid & ~dim).any():
        lab = lab.copy()
        lab[dim, 1:] *= _chroma_at(lab[dim, 0], float(np.median(lab[valid & ~dim, 0])))
    cell_novelty(lab, cells.tex.ravel(), valid, cues, allowed, tables.lab_lut, tables.ab_lut,
                 tables.texture_centre, tables.texture_below, tables.texture_above,
                 tables.light, model.mode_kind, model.min_lightness, LAB_STEP, AB_MIN, out)
    if model.mode_shading is not None:
        _add_shading(out, cells.steepness.ravel(), valid, model.mode_shading)
    else:
        out[ROW_SHADING] = 0.0
    threshold = params.novelty_threshold / params.sensitivity
    if model.mode_line is not None:
        # Measured only where a cell is at least half as novel as the threshold on its own:
        # a thin line's cells are darker or lighter than their background already, only not
        # enough each alone (2-15 % of the cells of the simulated hard preset's frames).
        weak = (out[ROW_NOVELTY] > 0.5 * threshold).reshape(cells.valid.shape)
        _add_lines(out, cell_lines(cells, weak).ravel(), valid, model.mode_line)
    else:
        out[ROW_LINE] = 0.0
    n_valid = int(valid.sum())
    if n_valid == 0:
        return AdaptiveResult((), 0.0, 0.0, kind)
    colour_pct = _colour_novelty(lab if n_valid == len(valid) else lab.compress(valid, axis=0),
                                 model, threshold)
    textured = np.maximum(out[ROW_TEXTURE], out[ROW_SHADING])[valid] > threshold
    texture_pct = float(round(100.0 * np.count_nonzero(textured) / n_valid, 6))
    detections = frame_detections(out, cells, model, threshold, params, gray)
    return AdaptiveResult(detections, colour_pct, texture_pct, kind)


def _chroma_at(lightness: np.ndarray, target: float) -> np.ndarray:
    """(N, 1): the factor that takes the a*, b* of colours of L* ``lightness`` to those of the
    same colours lit to L* ``target``. Dimmer light scales X, Y, Z alike, and CIELAB's cube
    roots turn that into one factor on L* + 16, a* and b*: a dim cell's chroma is smaller by
    as much as its lightness, so compared at the background's lightness it is its own."""
    return ((target + 16.0) / (np.maximum(lightness, 0.0) + 16.0))[:, None].astype(np.float32)


def _colour_novelty(lab: np.ndarray, model: BackgroundModel, threshold: float) -> float:
    """Share (%) of the cells ``lab`` (N, 3) yellower than the run's reference background
    explains: each cell's excess of b* over the nearest reference mode's, in that mode's
    spread of b*, graded from half the threshold (0) to the threshold (1). What colours ice -
    algae, sediment - absorbs blue first and raises b*; a bluer cell than the clean
    ice (open water, a bright patch of clean ice) is no greening. Dark cells have no colour."""
    ref = model.mode_kind == model.reference_kind
    centre = model.mode_mean[ref, 2].astype(np.float32)
    spread = np.sqrt(model.mode_cov[ref, 2, 2]).astype(np.float32)
    # the nearest mode's, one mode at a time (a reduction over so short an axis costs more)
    b = lab[:, 2]
    excess = (b - centre[0]) / spread[0]
    for c, s in zip(centre[1:], spread[1:]):
        np.minimum(excess, (b - c) / s, out=excess)
    graded = np.clip((excess - 0.5 * threshold) / (0.5 * threshold), 0.0, 1.0)
    graded[lab[:, 0] < model.min_lightness] = 0.0
    return float(round(100.0 * graded.sum() / len(lab), 6))


def _add_shading(out: np.ndarray, shade: np.ndarray, valid: np.ndarray,
                 mode_shading: np.ndarray) -> None:
    """Shading as a cue of texture: ROW_SHADING of ``out`` = each cell's slope of lightness
    beyond its best mode's, in that mode's spreads; ROW_NOVELTY takes the larger. A bump or a dip
    in smooth ice has neither colour nor fine texture of its own, only a lit and a shaded
    flank."""
    shading_novelty(shade, valid, mode_shading, out)


def _add_lines(out: np.ndarray, line: np.ndarray, valid: np.ndarray,
               mode_line: np.ndarray) -> None:
    """Thin lines as a cue of brightness: ROW_LINE of ``out`` = each valid cell's line contrast
    (absolute) beyond its best mode's centre, in that mode's spread above it; ROW_NOVELTY
    takes the larger. A crack a cell wide is averaged into its surround by the grid; along
    its length its contrast is its own."""
    line_novelty(line, valid, mode_line, out)


# Blocks of the local scene-kind map: an eighth of the grid's width, so that an anomaly of
# the paper's sizes (a hole, a sponge group) stays a minority of its block.
_BLOCKS_ACROSS = 8


def _kinds_around(cells: CellGrid, model: BackgroundModel, frame_kind: int) -> np.ndarray:
    """(gh, gw) int64 bit sets: the scene kinds a cell is judged against.

    The grid is cut into blocks; each block takes the kind nearest to its median colour and
    texture, and a cell is judged against the frame's kind, its block's and its 8 neighbouring
    blocks'. Where two kinds of ice meet in one frame, each side is judged against its own
    background; a small anomaly does not move its block's median.
    """
    gh, gw = model.grid
    bits = np.full((gh, gw), 1 << frame_kind, np.int64)
    if model.n_kinds == 1:
        return bits
    side = 2 * max(2, -(-gw // (2 * _BLOCKS_ACROSS)))  # even: blocks of whole cell pairs
    ny, nx = -(-gh // side), -(-gw // side)
    # Every other cell of each block (as good a median), blocks padded with NaN at the edges.
    feats = np.concatenate([cells.lab, KIND_TEXTURE_WEIGHT * cells.tex[..., None]], axis=-1)
    feats = np.where(cells.valid[..., None], feats, np.nan)[::2, ::2]
    half = side // 2
    padded = np.full((ny * half, nx * half, 4), np.nan, np.float32)
    padded[:feats.shape[0], :feats.shape[1]] = feats[:ny * half, :nx * half]
    blocks = padded.reshape(ny, half, nx, half, 4).transpose(0, 2, 1, 3, 4).reshape(
        ny, nx, half * half, 4)
    enough = np.count_nonzero(~np.isnan(blocks[..., 0]), axis=-1) >= 8
    block = np.full((ny, nx), -1, np.int64)
    if enough.any():
        med = nan_medians(blocks[enough])
        dist = np.linalg.norm(med[:, None, :] - model.kind_centres[None], axis=-1)
        block[enough] = dist.argmin(axis=1)
    mask = np.where(block >= 0, np.left_shift(1, np.maximum(block, 0)), 0)
    padded = np.pad(mask, 1)
    around = np.zeros_like(mask)
    for dy in range(3):
        for dx in range(3):
            around |= padded[dy:dy + ny, dx:dx + nx]
    bits |= np.repeat(np.repeat(around, side, axis=0), side, axis=1)[:gh, :gw]
    return bits


def nan_medians(blocks: np.ndarray) -> np.ndarray:
    """(B, F) medians over axis 1 of (B, N, F) float32 ``blocks``, NaN cells left out (whole
    cells: a cell's features are all NaN or none); each block holds some. What
    ``np.nanmedian(blocks, axis=1)`` gives - the middle value, or the mean of the middle two
    in float32 - without its masked arrays (several times the cost)."""
    ordered = np.sort(blocks, axis=1)  # NaN last
    count = np.count_nonzero(~np.isnan(ordered[:, :, 0]), axis=1)
    rows = np.arange(len(blocks))
    high = ordered[rows, count // 2]
    low = ordered[rows, (count - 1) // 2]
    return (low + high) / np.float32(2.0)


def adaptive_method(ctx) -> AdaptiveResult:
    """The ``adaptive`` entry of :mod:`icemap.methods`: this frame against ``ctx.model`` (or,
    without one, against a model fitted on the frame alone), reusing its grey plane."""
    model = ctx.model
    if model is None:
        model = fit_background([ctx.frame], mask=ctx.valid, params=ctx.config.adaptive)
    elif tuple(model.shape) != tuple(ctx.shape):
        raise InputError(f"frame is {ctx.shape[1]}x{ctx.shape[0]} but the adaptive model was "
                         f"fitted on {model.shape[1]}x{model.shape[0]} frames: fit it on "
                         "frames of this input")
    return _adaptive(ctx.frame, model, combined_valid(model, ctx.valid), ctx.config.adaptive,
                     ctx.gray)


def colour_novelty_pct(frame: np.ndarray, /, *, model: BackgroundModel,
                       mask: np.ndarray | None = None,
                       params: AdaptiveParams = AdaptiveParams()) -> float:
    """Share (%) of the valid pixels whose colour the run's reference background does not
    explain (see :func:`adaptive_anomalies`)."""
    return adaptive_anomalies(frame, model=model, mask=mask, params=params).colour_novelty_pct


def texture_novelty(frame: np.ndarray, /, *, model: BackgroundModel,
                    mask: np.ndarray | None = None,
                    params: AdaptiveParams = AdaptiveParams()) -> float:
    """Share (%) of the valid pixels whose texture is novel for the frame's scene kind."""
    return adaptive_anomalies(frame, model=model, mask=mask, params=params).texture_novelty


def scene_kind(frame: np.ndarray, /, *, model: BackgroundModel,
               mask: np.ndarray | None = None) -> int:
    """Index of the model's scene kind nearest to the frame (median colour and texture)."""
    check_frame(frame)
    valid_px = combined_valid(model, check_mask(mask, frame.shape[:2]))
    cells = frame_cells(frame, model.grid, model.flat_field, valid_px, exposure=model.exposure)
    return int(np.linalg.norm(model.kind_centres - frame_descriptor(cells), axis=1).argmin())
