"""The paper rule's shortcut: frames whose densest box cannot pass Eq. 2 skip k-means, and the
answer is the same as with k-means."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import icemap.core.points as points
from icemap.config import PointAnomalyParams
from icemap.core.points import densest_box_bound, point_anomalies


def brute_densest_box(pts, box):
    # The densest half-open box can be slid until its left and top edges touch points.
    best = 0
    for x0 in pts[:, 0]:
        for y0 in pts[:, 1]:
            inside = ((pts[:, 0] >= x0) & (pts[:, 0] < x0 + box)
                      & (pts[:, 1] >= y0) & (pts[:, 1] < y0 + box))
            best = max(best, int(inside.sum()))
    return best


clouds = st.builds(
    lambda seed, n, spread, groups: _cloud(seed, n, spread, groups),
    st.integers(0, 2**31 - 1), st.integers(1, 120), st.sampled_from([40.0, 200.0, 1000.0]),
    st.integers(0, 3))


def _cloud(seed, n, spread, groups):
    rng = np.random.default_rng(seed)
    parts = [rng.uniform(-5, spread, (n, 2))]
    for _ in range(groups):
        centre = rng.uniform(0, spread, 2)
        parts.append(centre + rng.uniform(-8, 8, (int(rng.integers(5, 40)), 2)))
    return np.concatenate(parts).astype(np.float32)


@settings(max_examples=60, deadline=None)
@given(clouds, st.sampled_from([10, 30, 45]))
@pytest.mark.slow
def test_bound_is_never_below_the_densest_box(pts, box):
    assert densest_box_bound(pts, box) >= brute_densest_box(pts, box)


def test_bound_examples():
    assert densest_box_bound(np.empty((0, 2), np.float32), 30) == 0
    # four points in the corners of a 30 px square: a 31 px box holds them all, a 30 px one not
    corners = np.array([[0, 0], [29.9, 0], [0, 29.9], [29.9, 29.9], [500, 500]], np.float32)
    assert densest_box_bound(corners, 30) == 4


@settings(max_examples=40, deadline=None)
@given(clouds)
def test_shortcut_gives_the_same_detections_as_clustering(pts):
    params = PointAnomalyParams()
    shape = (1200, 1200)
    fast = point_anomalies(pts, shape=shape, params=params)
    original = points.densest_box_bound
    try:
        points.densest_box_bound = lambda *_: np.inf  # always cluster
        slow = point_anomalies(pts, shape=shape, params=params)
    finally:
        points.densest_box_bound = original
    assert fast == slow


def test_textured_frame_skips_clustering(monkeypatch):
    # 10 px spacing as GFTT's minimum distance: k = 180, Eq. 2 asks for 144 points in a box
    ys, xs = np.mgrid[5:600:10, 5:600:10]
    pts = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float32)

    def fail(*_):
        raise AssertionError("k-means must not run")

    monkeypatch.setattr(points, "cluster_points", fail)
    assert point_anomalies(pts, shape=(600, 600)) == ()
