"""Point cover: answers counted by hand from the rasterised disk (x^2 + y^2 <= r^2)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from icemap.config import TextureParams
from icemap.core.results import Keypoints
from icemap.core.texture import cover_mask, point_cover

DISK_20 = sum(1 for x in range(-20, 21) for y in range(-20, 21) if x * x + y * y <= 400)


def kps(*xy):
    xy = np.array(xy, np.float32).reshape(-1, 2)
    return Keypoints(xy, np.ones(len(xy), np.float32), np.zeros(len(xy), np.float32))


def test_disk_count_is_gauss_circle_number():
    assert DISK_20 == 1257


def test_single_keypoint_covers_exactly_a_disk():
    cover = cover_mask(np.array([[100, 80]]), (200, 200), 20)
    yy, xx = np.mgrid[:200, :200]
    expected = ((xx - 100) ** 2 + (yy - 80) ** 2 <= 400).astype(np.uint8)
    np.testing.assert_array_equal(cover, expected)
    result = point_cover(kps((100, 80)), kps((100, 80)), shape=(200, 200))
    assert result.texture_px == DISK_20
    assert result.texture_pct == pytest.approx(100 * DISK_20 / 40000)
    assert result.texture_spread == DISK_20


def test_two_distant_keypoints_double_the_cover():
    two = kps((50, 50), (150, 150))
    assert point_cover(two, two, shape=(200, 200)).texture_px == 2 * DISK_20


def test_keypoint_at_corner_is_clipped_to_a_quarter_disk():
    corner = kps((0, 0))
    quarter = sum(1 for x in range(0, 21) for y in range(0, 21) if x * x + y * y <= 400)
    assert point_cover(corner, corner, shape=(100, 100)).texture_px == quarter


def test_subpixel_points_round_to_nearest_pixel():
    cover = cover_mask(np.array([[10.6, 20.4]]), (60, 60), 3)
    ys, xs = np.nonzero(cover)
    assert (xs.mean(), ys.mean()) == (11, 20)


def test_and_of_disjoint_masks_is_zero_or_is_sum():
    gftt, surf = kps((40, 40)), kps((150, 150))
    shape = (200, 200)
    assert point_cover(gftt, surf, shape=shape).texture_px == 0
    both = point_cover(gftt, surf, shape=shape, params=TextureParams(combine="or"))
    assert both.texture_px == 2 * DISK_20
    only_g = point_cover(gftt, kps(), shape=shape, params=TextureParams(combine="gftt"))
    assert only_g.texture_px == DISK_20
    assert np.isnan(only_g.texture_spread)  # no SURF point: spread undefined


def test_mask_reduces_the_image_area_and_the_cover():
    mask = np.ones((100, 200), np.uint8)
    mask[:, 100:] = 0  # right half is vehicle
    one = kps((50, 50))
    result = point_cover(one, one, shape=(100, 200), mask=mask)
    assert result.valid_px == 100 * 100
    assert result.texture_pct == pytest.approx(100 * DISK_20 / 10000)
    edge = kps((100, 50))  # disk centred on the mask edge: only the left half counts
    left = sum(1 for x in range(-20, 0) for y in range(-20, 21) if x * x + y * y <= 400)
    assert point_cover(edge, edge, shape=(100, 200), mask=mask).texture_px == left


def test_keep_cover_returns_the_mask():
    one = kps((30, 30))
    result = point_cover(one, one, shape=(64, 64), keep_cover=True)
    assert result.cover.sum() == result.texture_px


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 79), st.integers(0, 59)), max_size=30),
       st.integers(1, 12))
def test_cover_equals_union_of_disks(points, radius):
    yy, xx = np.mgrid[:60, :80]
    expected = np.zeros((60, 80), bool)
    for x, y in points:
        expected |= (xx - x) ** 2 + (yy - y) ** 2 <= radius * radius
    got = cover_mask(np.array(points, np.float64).reshape(-1, 2), (60, 60 + 20), radius)
    np.testing.assert_array_equal(got.astype(bool), expected)
