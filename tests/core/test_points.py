"""Point-feature anomalies: dense groups among spread points, under both decision rules."""

import numpy as np
import pytest

from icemap.config import PointAnomalyParams
from icemap.core.points import point_anomalies

SHAPE = (720, 1280)


def grid(step=60, shape=SHAPE):
    ys, xs = np.mgrid[step // 2:shape[0]:step, step // 2:shape[1]:step]
    return np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float32)


def tight_group(cx, cy, n=40, spread=6, seed=1):
    rng = np.random.default_rng(seed)
    return (np.array([cx, cy]) + rng.uniform(-spread, spread, (n, 2))).astype(np.float32)


@pytest.mark.parametrize("rule", ["paper", "ratio"])
def test_tight_group_among_spread_points_is_found(rule):
    # 264 evenly spread points and 60 in a 12 px square: k = 16 clusters of ~20 points, and
    # the group dominates its own cluster (a smaller group shares a cluster with spread points
    # and fails the ratio rule: that is the algorithm, not the test).
    points = np.concatenate([grid(60), tight_group(640, 300, n=60)])
    found = point_anomalies(points, shape=SHAPE, params=PointAnomalyParams(rule=rule))
    assert found, "the group must be detected"
    best = max(found, key=lambda d: d.extra["n_box_points"])
    assert abs(best.cx - 640) < 10 and abs(best.cy - 300) < 10
    assert best.x0 <= 640 < best.x1 and best.y0 <= 300 < best.y1
    assert best.x1 - best.x0 == 30 and best.y1 - best.y0 == 30
    assert best.method == "points" and 0 < best.score <= 1


@pytest.mark.parametrize("rule", ["paper", "ratio"])
def test_evenly_spread_points_alone_give_none(rule):
    assert point_anomalies(grid(40), shape=SHAPE, params=PointAnomalyParams(rule=rule)) == ()


def test_fewer_than_twenty_points_give_none():
    points = tight_group(100, 100, n=19)
    assert point_anomalies(points, shape=SHAPE) == ()


def test_paper_rule_with_k_equal_one_needs_one_point_in_the_box():
    # k = 1: the threshold is 1 * 0.8, so one point at the mean suffices (a documented edge).
    angle = np.arange(19) * 2 * np.pi / 19
    ring = np.stack([640 + 300 * np.cos(angle), 360 + 300 * np.sin(angle)], 1)
    points = np.concatenate([ring, [[640.0, 360.0]]]).astype(np.float32)
    found = point_anomalies(points, shape=SHAPE)
    assert len(found) == 1
    assert found[0].extra == {"n_box_points": 1, "cluster_size": 20}
    assert point_anomalies(points, shape=SHAPE, params=PointAnomalyParams(rule="ratio")) == ()


def test_same_input_same_output():
    points = np.concatenate([grid(90), tight_group(300, 500), tight_group(900, 200, seed=5)])
    first = point_anomalies(points, shape=SHAPE)
    np.random.seed(123)  # global generators must not matter
    assert point_anomalies(points, shape=SHAPE) == first


def test_box_is_clipped_to_the_frame():
    points = np.concatenate([grid(60), tight_group(3, 3, n=60, spread=2)])
    found = point_anomalies(points, shape=SHAPE)
    corner = min(found, key=lambda d: d.cx + d.cy)
    assert (corner.x0, corner.y0) == (0, 0)
    assert corner.area_px == (corner.x1 - corner.x0) * (corner.y1 - corner.y0)


def test_bad_points_shape():
    from icemap.errors import InputError

    with pytest.raises(InputError, match=r"\(N, 2\)"):
        point_anomalies(np.zeros((5, 3)), shape=SHAPE)
