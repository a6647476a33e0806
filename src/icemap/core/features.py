"""Point features of a frame: Shi-Tomasi GFTT and the SURF detector (paper III.A-B)."""

from __future__ import annotations

import cv2
import numpy as np

from icemap.config import GFTTParams, SURFParams
from icemap.core.results import Keypoints
from icemap.core.validate import check_gray, check_mask
from icemap.errors import ConfigError

__all__ = ["all_points", "detect_gftt", "detect_surf", "drop_touching_invalid", "erode_valid",
           "gftt_keypoints", "gftt_support_radius", "surf_keypoints", "to_gray"]


def to_gray(frame: np.ndarray) -> np.ndarray:
    """Grey frame on which both detectors run (OpenCV's BGR -> grey weights)."""
    return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)


def gftt_support_radius(params: GFTTParams) -> int:
    """Half-width of the pixels a GFTT corner response depends on.

    The min-eigenvalue of a ``block_size`` window of 3x3 Sobel derivatives reads
    ``block_size // 2 + 1`` pixels on each side of the corner.
    """
    return params.block_size // 2 + 1


def detect_gftt(gray: np.ndarray, /, *, mask: np.ndarray | None = None,
                params: GFTTParams = GFTTParams()) -> Keypoints:
    """Shi-Tomasi corners of a grey frame.

    Parameters
    ----------
    gray : (H, W) uint8 array
    mask : (H, W) array, optional
        Valid pixels (non-zero). Corners whose support window touches an invalid pixel are not
        reported (icemap's choice: a mask outline makes no corners).
    params : GFTTParams

    Returns
    -------
    Keypoints
        ``size`` is the support window's side, ``response`` is 0 (OpenCV does not return it).

    Examples
    --------
    >>> img = np.zeros((64, 64), np.uint8); img[20:40, 20:40] = 255
    >>> len(detect_gftt(img))
    4
    """
    check_gray(gray, "gray")
    valid = check_mask(mask, gray.shape)
    return gftt_keypoints(gray, valid, params)


def gftt_keypoints(gray: np.ndarray, valid: np.ndarray | None, params: GFTTParams
                   ) -> Keypoints:
    """:func:`detect_gftt` on inputs already checked (``valid``: a boolean mask or None), as
    :func:`~icemap.core.frame.analyze_frame` calls it."""
    radius = gftt_support_radius(params)
    search = None if valid is None else erode_valid(valid, radius)
    if params.block_size == 3:
        # OpenCV's arithmetic in one numba pass, bit-identical and about twice as fast
        from icemap.core.gftt import good_features

        xy = good_features(gray, max_corners=params.max_corners,
                           quality_level=params.quality_level,
                           min_distance=params.min_distance, mask=search)
    else:
        corners = cv2.goodFeaturesToTrack(
            gray, maxCorners=params.max_corners, qualityLevel=params.quality_level,
            minDistance=params.min_distance, mask=search, blockSize=params.block_size)
        xy = np.empty((0, 2), np.float32) if corners is None else corners.reshape(-1, 2)
    if not len(xy):
        return Keypoints.empty()
    xy = xy.astype(np.float32)
    n = len(xy)
    return Keypoints(xy, np.full(n, 2 * radius + 1, np.float32), np.zeros(n, np.float32))


def erode_valid(valid: np.ndarray, radius: int) -> np.ndarray:
    """Pixels whose whole ``(2 radius + 1)`` square neighbourhood is valid (outside = valid)."""
    kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    return cv2.erode(valid, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=1)


def detect_surf(gray: np.ndarray, /, *, mask: np.ndarray | None = None,
                params: SURFParams = SURFParams()) -> Keypoints:
    """SURF (fast-Hessian) keypoint locations of a grey frame; no descriptors.

    Parameters
    ----------
    gray : (H, W) uint8 array
    mask : (H, W) array, optional
        Valid pixels (non-zero). Keypoints whose filter support touches an invalid pixel are
        dropped (icemap's choice: a mask outline makes no keypoints).
    params : SURFParams
        ``hessian_threshold`` means what OpenCV's ``hessianThreshold`` means.
    """
    check_gray(gray, "gray")
    valid = check_mask(mask, gray.shape)
    return surf_keypoints(gray, valid, params)


def surf_keypoints(gray: np.ndarray, valid: np.ndarray | None, params: SURFParams
                   ) -> Keypoints:
    """:func:`detect_surf` on inputs already checked (``valid``: a boolean mask or None)."""
    if params.backend == "opencv":
        return _surf_opencv(gray, valid, params)
    from icemap.core.fasthessian import fast_hessian

    return fast_hessian(gray, hessian_threshold=params.hessian_threshold,
                        n_octaves=params.n_octaves, n_octave_layers=params.n_octave_layers,
                        mask=valid)


def _surf_opencv(gray, valid, params: SURFParams) -> Keypoints:
    try:
        surf = cv2.xfeatures2d.SURF_create(
            hessianThreshold=params.hessian_threshold, nOctaves=params.n_octaves,
            nOctaveLayers=params.n_octave_layers)
        found = surf.detect(gray, None)
    except (AttributeError, cv2.error):
        raise ConfigError(
            "surf.backend = 'opencv' needs an OpenCV build with the non-free xfeatures2d SURF; "
            "this one has none: use surf.backend = 'icemap'") from None
    if not found:
        return Keypoints.empty()
    kps = Keypoints(np.array([k.pt for k in found], np.float32),
                    np.array([k.size for k in found], np.float32),
                    np.array([k.response for k in found], np.float32))
    if valid is None:
        return kps
    # OpenCV's SURF KeyPoint.size is the (interpolated) filter side: the filter is the support.
    return drop_touching_invalid(kps, valid, np.ceil(kps.size / 2))


def drop_touching_invalid(kps: Keypoints, valid: np.ndarray, half: np.ndarray) -> Keypoints:
    """Keep keypoints whose square support of half-width ``half`` holds no invalid pixel."""
    if len(kps) == 0:
        return kps
    h, w = valid.shape
    invalid = cv2.integral((valid == 0).astype(np.uint8))
    cx = np.rint(kps.xy[:, 0]).astype(np.int64)
    cy = np.rint(kps.xy[:, 1]).astype(np.int64)
    half = np.asarray(half, np.int64)
    x0, x1 = np.clip(cx - half, 0, w), np.clip(cx + half + 1, 0, w)
    y0, y1 = np.clip(cy - half, 0, h), np.clip(cy + half + 1, 0, h)
    bad = invalid[y1, x1] - invalid[y0, x1] - invalid[y1, x0] + invalid[y0, x0]
    return kps.select(bad == 0)


def all_points(gftt: Keypoints, surf: Keypoints, detectors=("gftt", "surf")) -> np.ndarray:
    """The (N, 2) float32 locations of the chosen detectors' keypoints, GFTT first."""
    parts = [kp.xy for name, kp in (("gftt", gftt), ("surf", surf)) if name in detectors]
    return np.concatenate(parts).astype(np.float32) if parts else np.empty((0, 2), np.float32)
