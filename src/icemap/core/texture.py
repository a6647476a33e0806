"""Texture by point cover: the share of the frame within r px of a keypoint (paper III.A)."""

from __future__ import annotations

import numba
import numpy as np

from icemap.config import TextureParams
from icemap.core.results import Keypoints, TextureResult
from icemap.core.validate import check_mask, valid_area
from icemap.errors import InputError

__all__ = ["cover_mask", "cover_of_keypoints", "disk_half_widths", "point_cover"]


def disk_half_widths(radius: int) -> np.ndarray:
    """``w[dy]`` = largest ``dx`` with ``dx^2 + dy^2 <= r^2``, for ``dy = -r..r``.

    This defines the rasterised disk: pixel ``(x, y)`` is covered by a keypoint at integer
    ``(px, py)`` when ``(x - px)^2 + (y - py)^2 <= r^2``.
    """
    dy = np.arange(-radius, radius + 1)
    return np.floor(np.sqrt(radius * radius - dy * dy) + 1e-9).astype(np.int64)


@numba.njit(cache=True, nogil=True)
def _stamp_disks(cover, xs, ys, half_widths):
    # Each disk is a set of row spans: far cheaper than a distance transform or a dilation.
    # The rows are clipped before the loop and each span is a slice of a row view: no index
    # can be negative, so numba adds no wrap-around tests and the span becomes a memset.
    h, w = cover.shape
    r = (len(half_widths) - 1) // 2
    for i in range(len(xs)):
        px, py = xs[i], ys[i]
        for k in range(max(0, r - py), min(len(half_widths), h + r - py)):
            row = cover[py - r + k]
            x0 = max(px - half_widths[k], 0)
            x1 = min(px + half_widths[k] + 1, w)
            row[x0:x1] = 1


def cover_mask(points_xy: np.ndarray, shape: tuple[int, int], radius: int) -> np.ndarray:
    """(H, W) uint8 0/1 mask of the disks of ``radius`` px around the points (rounded to pixels)."""
    cover = np.zeros(shape, np.uint8)
    if len(points_xy):
        # Round half up, the same for every detector (SURF points go to the nearest pixel).
        xy = np.floor(np.asarray(points_xy, np.float64) + 0.5).astype(np.int64)
        _stamp_disks(cover, xy[:, 0].copy(), xy[:, 1].copy(), disk_half_widths(radius))
    return cover


def point_cover(gftt: Keypoints, surf: Keypoints, /, *, shape: tuple[int, int],
                mask: np.ndarray | None = None, params: TextureParams = TextureParams(),
                keep_cover: bool = False) -> TextureResult:
    """Point-cover texture estimate from the two detectors' keypoints.

    Parameters
    ----------
    gftt, surf : Keypoints
        Keypoints of the Shi-Tomasi and SURF detectors on the same frame.
    shape : (H, W)
        Frame size in pixels.
    mask : (H, W) array, optional
        Valid pixels (non-zero). Covered pixels and the image area both count valid pixels only.
    params : TextureParams
        ``radius_px`` (paper: 20) and ``combine`` (paper: ``and`` of the two masks).
    keep_cover : bool
        Return the combined cover mask in ``TextureResult.cover`` (for Fig. 7-style pictures).

    Returns
    -------
    TextureResult
        ``texture_px`` covered valid pixels; ``texture_pct`` their share of the valid area, %;
        ``texture_spread`` covered pixels per SURF keypoint (NaN without SURF keypoints).

    Examples
    --------
    >>> one = Keypoints(np.array([[50, 50]], np.float32), np.ones(1, np.float32),
    ...                 np.zeros(1, np.float32))
    >>> point_cover(one, one, shape=(100, 100)).texture_px   # a rasterised r = 20 disk
    1257
    """
    if len(shape) != 2 or min(shape) <= 0:
        raise InputError(f"shape must be (H, W) with H, W > 0, got {shape}")
    valid = check_mask(mask, shape)
    return cover_of_keypoints(gftt, surf, tuple(shape), valid, params, keep_cover)


def cover_of_keypoints(gftt, surf, shape, valid, params: TextureParams, keep_cover: bool):
    """:func:`point_cover` on inputs already checked (``valid``: a boolean mask or None)."""
    r = params.radius_px
    if params.combine == "gftt":
        cover = cover_mask(gftt.xy, shape, r)
    elif params.combine == "surf":
        cover = cover_mask(surf.xy, shape, r)
    elif params.combine == "or":
        cover = cover_mask(np.concatenate([gftt.xy, surf.xy]), shape, r)
    else:  # "and", the paper's Fig. 1
        cover = cover_mask(gftt.xy, shape, r)
        cover &= cover_mask(surf.xy, shape, r)
    if valid is not None:
        cover &= valid
    covered = int(np.count_nonzero(cover))
    area = valid_area(valid, shape)
    spread = covered / len(surf) if len(surf) else float("nan")
    return TextureResult(texture_px=covered, texture_pct=100.0 * covered / area,
                         texture_spread=spread, valid_px=area,
                         cover=cover if keep_cover else None)
