"""Point-feature anomaly detection: dense k-means groups of keypoints (paper III.B, Eq. 1-2)."""

from __future__ import annotations

import zlib
from typing import TYPE_CHECKING

import cv2
import numpy as np

from icemap.config import PointAnomalyParams
from icemap.core.features import all_points
from icemap.core.results import Detection
from icemap.errors import InputError

if TYPE_CHECKING:
    from icemap.core.frame import FrameContext

__all__ = ["cluster_points", "densest_box_bound", "point_anomalies", "points_method"]


def cluster_points(points_xy: np.ndarray, k: int, params: PointAnomalyParams
                   ) -> tuple[np.ndarray, np.ndarray]:
    """k-means++ of the points, seeded from the points themselves: same frame, same clusters.

    Returns the label of each point and the mean of each cluster, ``(k, 2)``.
    """
    pts = np.ascontiguousarray(points_xy, np.float32)
    # OpenCV's k-means draws from its global RNG; reseeding it from the data makes the result a
    # function of the frame alone (not of what ran before in the process).
    cv2.setRNGSeed(zlib.crc32(pts.tobytes()) & 0x7FFFFFFF)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, params.kmeans_max_iter,
                params.kmeans_epsilon)
    _, labels, _ = cv2.kmeans(pts, k, None, criteria, 1, cv2.KMEANS_PP_CENTERS)
    labels = labels.ravel().astype(np.int64)
    sizes = np.bincount(labels, minlength=k)
    sums = np.stack([np.bincount(labels, weights=pts[:, i], minlength=k) for i in (0, 1)], 1)
    means = sums / np.maximum(sizes, 1)[:, None]
    return labels, means


def densest_box_bound(points_xy: np.ndarray, box_px: float) -> int:
    """An upper bound on the points inside any ``box_px`` square of the plane.

    The points are binned into square cells of side ``box_px + 1``: a box of side ``box_px``
    (even with the rounding of the inside test) meets at most 2 x 2 such cells, so the largest
    count of a 2 x 2 block of cells bounds what any box can hold.

    Examples
    --------
    >>> densest_box_bound(np.array([[0, 0], [5, 5], [100, 100]], np.float32), 30)
    2
    """
    pts = np.asarray(points_xy, np.float64)
    if len(pts) == 0:
        return 0
    cell = float(box_px) + 1.0
    ij = np.floor((pts - pts.min(axis=0)) / cell).astype(np.int64)
    width = int(ij[:, 0].max()) + 2  # a column of empty cells on the right and at the bottom
    height = int(ij[:, 1].max()) + 2
    counts = np.bincount(ij[:, 1] * width + ij[:, 0], minlength=width * height)
    counts = counts.reshape(height, width)
    blocks = counts[:-1, :-1] + counts[1:, :-1] + counts[:-1, 1:] + counts[1:, 1:]
    return int(blocks.max())


def point_anomalies(points_xy: np.ndarray, /, *, shape: tuple[int, int],
                    params: PointAnomalyParams = PointAnomalyParams()) -> tuple[Detection, ...]:
    """Clusters of keypoints dense enough to be an anomaly candidate.

    Parameters
    ----------
    points_xy : (N, 2) array
        Keypoint locations (x, y) of the frame: GFTT and SURF together by default.
    shape : (H, W)
        Frame size; boxes are clipped to it.
    params : PointAnomalyParams
        ``k = floor(N / corners_per_cluster)``; each cluster's points inside the ``box_px``
        square centred on its mean are counted. Rule ``paper`` (Eq. 2): anomaly when
        count > k * pct_per_cluster. Rule ``ratio``: count / cluster size >= pct_per_cluster and
        cluster size >= min_cluster_points.

    Returns
    -------
    tuple of Detection
        Method ``points``; the box is the cluster's square (clipped), ``score`` the share of the
        cluster's points inside it; ``extra`` holds ``n_box_points`` and ``cluster_size``.
    """
    pts = np.asarray(points_xy, np.float32)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputError(f"points_xy must be an (N, 2) array, got shape {pts.shape}")
    n = len(pts)
    k = n // params.corners_per_cluster
    if k < 1:
        return ()
    if (params.rule == "paper"
            and densest_box_bound(pts, params.box_px) <= k * params.pct_per_cluster):
        # No box of the frame holds more than k * pct points, so no cluster can pass Eq. 2:
        # the answer is known without clustering (textured frames, where k-means costs most).
        return ()
    labels, means = cluster_points(pts, k, params)
    half = params.box_px / 2.0
    # Half-open box [c - half, c + half) around each mean, as for every box in icemap.
    d = pts - means[labels]
    inside = (d[:, 0] >= -half) & (d[:, 0] < half) & (d[:, 1] >= -half) & (d[:, 1] < half)
    in_box = np.bincount(labels[inside], minlength=k)
    sizes = np.bincount(labels, minlength=k)
    if params.rule == "paper":
        hit = in_box > k * params.pct_per_cluster
    else:
        share = in_box / np.maximum(sizes, 1)
        hit = (share >= params.pct_per_cluster) & (sizes >= params.min_cluster_points)
    h, w = shape
    found = []
    for i in np.flatnonzero(hit):
        cx, cy = means[i]
        x0 = int(np.clip(np.floor(cx - half), 0, w))
        y0 = int(np.clip(np.floor(cy - half), 0, h))
        x1 = int(np.clip(np.floor(cx - half) + params.box_px, 0, w))
        y1 = int(np.clip(np.floor(cy - half) + params.box_px, 0, h))
        found.append(Detection(
            method="points", x0=x0, y0=y0, x1=x1, y1=y1, cx=float(cx), cy=float(cy),
            area_px=(x1 - x0) * (y1 - y0), score=float(in_box[i] / sizes[i]),
            extra=dict(n_box_points=int(in_box[i]), cluster_size=int(sizes[i]))))
    found.sort(key=lambda det: (det.y0, det.x0))
    return tuple(found)


def points_method(ctx: FrameContext) -> tuple[Detection, ...]:
    """The ``points`` method on one frame: :func:`point_anomalies` of its keypoints."""
    pts = all_points(ctx.gftt, ctx.surf, ctx.config.points.detectors)
    return point_anomalies(pts, shape=ctx.shape, params=ctx.config.points)
