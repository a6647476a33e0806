"""A plain, simplified implementation of the per-frame work, as a yardstick for icemap's speed.

What a straightforward implementation of the paper's pipeline would do per frame, written the
obvious way (issue 13's "plain" row): OpenCV's GFTT capped at 2000 corners; a fast-Hessian in
numba that computes every layer of every octave in full with the box filters of Bay et al.
(each box weighted by its area, as OpenCV does, so the threshold of 400 means the same) and keeps 3x3x3 maxima above the threshold (no interpolation, no skipping); the point cover of
the SURF points' disks only; k-means on all points (k = points / 20, 10 iterations, one
attempt); the non-blue mask with a closing and connected-component labelling (no hue-peaks).
It does a little less work than icemap (fewer corners, no hue-peaks, no AND of two covers),
and gives other numbers; only its speed is of interest.
"""

from __future__ import annotations

import numba
import numpy as np

_LAYERS = [[(9 + 6 * k) << o for k in range(5)] for o in range(4)]  # filter sides per octave


@numba.njit(cache=True, nogil=True)
def _box(ii, y, x, h, w):
    # sum of the h x w box with top-left pixel (y, x), from an (H+1, W+1) integral image
    return ii[y + h, x + w] - ii[y, x + w] - ii[y + h, x] + ii[y, x]


@numba.njit(cache=True, nogil=True)
def _hessian(ii, size, step, out):
    rows, cols = ii.shape[0] - 1, ii.shape[1] - 1
    lobe = size // 3
    half = size // 2
    norm = 1.0 / (lobe * (2 * lobe - 1))  # box means, as SURF weights each box by its area
    norm_xy = 1.0 / (lobe * lobe)
    for i in range(out.shape[0]):
        y = i * step
        for j in range(out.shape[1]):
            x = j * step
            if y - half < 0 or x - half < 0 or y + half >= rows or x + half >= cols:
                out[i, j] = 0.0
                continue
            dxx = (_box(ii, y - lobe + 1, x - half, 2 * lobe - 1, size)
                   - 3 * _box(ii, y - lobe + 1, x - lobe // 2, 2 * lobe - 1, lobe)) * norm
            dyy = (_box(ii, y - half, x - lobe + 1, size, 2 * lobe - 1)
                   - 3 * _box(ii, y - lobe // 2, x - lobe + 1, lobe, 2 * lobe - 1)) * norm
            dxy = (_box(ii, y - lobe, x + 1, lobe, lobe) + _box(ii, y + 1, x - lobe, lobe, lobe)
                   - _box(ii, y - lobe, x - lobe, lobe, lobe)
                   - _box(ii, y + 1, x + 1, lobe, lobe)) * norm_xy
            out[i, j] = dxx * dyy - 0.81 * dxy * dxy


@numba.njit(cache=True, nogil=True)
def _maxima(dets, threshold, step, out, n):
    layers, rows, cols = dets.shape
    for s in range(1, layers - 1):
        for i in range(1, rows - 1):
            for j in range(1, cols - 1):
                v = dets[s, i, j]
                if v <= threshold:
                    continue
                best = True
                for ds in range(-1, 2):
                    for di in range(-1, 2):
                        for dj in range(-1, 2):
                            if (ds or di or dj) and dets[s + ds, i + di, j + dj] >= v:
                                best = False
                if best and n < out.shape[0]:
                    out[n, 0] = j * step
                    out[n, 1] = i * step
                    n += 1
    return n


def fast_hessian(gray: np.ndarray, threshold: float = 400.0) -> np.ndarray:
    import cv2

    ii = cv2.integral(gray, sdepth=cv2.CV_64F)
    rows, cols = gray.shape
    found = np.empty((100_000, 2), np.float32)
    n = 0
    for octave, sizes in enumerate(_LAYERS):
        step = 1 << octave
        if sizes[-1] > min(rows, cols):
            break
        dets = np.empty((len(sizes), rows // step, cols // step), np.float64)
        for k, size in enumerate(sizes):
            _hessian(ii, size, step, dets[k])
        n = _maxima(dets, threshold, step, found, n)
    return found[:n]


def analyse(frame: np.ndarray) -> dict:
    """The plain per-frame work; returns its counts (so nothing is optimised away)."""
    import cv2

    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    corners = cv2.goodFeaturesToTrack(gray, maxCorners=2000, qualityLevel=0.01, minDistance=10)
    corners = np.empty((0, 2), np.float32) if corners is None else corners.reshape(-1, 2)
    surf = fast_hessian(gray)
    cover = np.zeros(gray.shape, np.uint8)
    for x, y in surf:
        cv2.circle(cover, (int(x), int(y)), 20, 1, -1)
    texture = int(cover.sum())
    points = np.concatenate([corners, surf]).astype(np.float32)
    k = len(points) // 20
    clusters = 0
    if k >= 1:
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 10, 1.0)
        cv2.setRNGSeed(0)
        _, labels, _ = cv2.kmeans(points, k, None, criteria, 1, cv2.KMEANS_PP_CENTERS)
        clusters = int(len(np.unique(labels)))
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    blue = cv2.inRange(hsv, (82, 0, 0), (151, 255, 255))
    lit = cv2.inRange(hsv, (0, 40, 40), (179, 255, 255))
    nonice = cv2.bitwise_and(cv2.bitwise_not(blue), lit)
    closed = cv2.morphologyEx(nonice, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8), iterations=4)
    n_labels, _, stats, _ = cv2.connectedComponentsWithStats(closed, connectivity=8)
    boxes = int(np.count_nonzero(stats[1:, cv2.CC_STAT_AREA] > 0.0003 * gray.size))
    return {"gftt": len(corners), "surf": len(surf), "texture": texture,
            "clusters": clusters, "boxes": boxes}


def warm() -> None:
    """Compile (or load) the numba kernels."""
    frame = np.zeros((120, 160, 3), np.uint8)
    frame[:] = (200, 110, 30)
    frame[20:60, 20:60] = np.random.default_rng(0).integers(0, 256, (40, 40, 3))
    analyse(frame)
