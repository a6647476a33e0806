"""The adaptive method's region steps give what the straightforward formulation gives.

Labels are described in one numba pass instead of OpenCV's statistics, holes are filled by a
flood from the window's edge instead of ``scipy.ndimage.binary_fill_holes``, and a region's
mean cell from integer sums instead of the mean of its cells' indices; each is compared here
with the direct computation, on a hand-made grid and on random ones.
"""

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from icemap.core._adaptive_kernels import label_stats, regions_with_core
from icemap.core.adaptive_regions import _filled, _mean_index


def blobs(seed: int, shape: tuple[int, int], level: float) -> np.ndarray:
    """(h, w) bool: smooth random blobs, some with holes, some touching the edge."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), 1.5)
    return noise > level


grids = st.builds(blobs, st.integers(0, 2**32 - 1),
                  st.tuples(st.integers(1, 40), st.integers(1, 40)), st.floats(0.45, 0.55))


def test_label_stats_by_hand():
    labels = np.array([[0, 1, 1, 0],
                       [0, 0, 1, 0],
                       [2, 0, 0, 0]], np.int32)
    stats = label_stats(labels, 4)
    assert stats[1].tolist() == [1, 0, 2, 2, 3]  # left, top, width, height, cells
    assert stats[2].tolist() == [0, 2, 1, 1, 1]
    assert stats[0, 4] == 8
    assert stats[3].tolist() == [0, 0, 0, 0, 0]  # no cells


@settings(max_examples=200, deadline=None)
@given(grids)
def test_label_stats_equal_opencv(grid):
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
        grid.astype(np.uint8), 8, cv2.CV_32S, cv2.CCL_GRANA)
    mine = label_stats(labels, n)
    assert (mine[1:] == stats[1:]).all()
    assert mine[0, 4] == stats[0, 4]


@settings(max_examples=200, deadline=None)
@given(grids, st.floats(0.0, 30.0))
def test_regions_with_core_equal_a_loop(grid, min_cells):
    weak = cv2.dilate(grid.astype(np.uint8), np.ones((3, 3), np.uint8))
    n, labels = cv2.connectedComponentsWithAlgorithm(weak, 8, cv2.CV_32S, cv2.CCL_GRANA)
    m, cores = cv2.connectedComponentsWithAlgorithm(grid.astype(np.uint8), 8, cv2.CV_32S,
                                                    cv2.CCL_GRANA)
    expected = np.zeros(n, bool)
    for j in range(1, m):
        if np.count_nonzero(cores == j) > min_cells:
            expected[np.unique(labels[cores == j])] = True
    assert (regions_with_core(cores, m, labels, n, np.float64(min_cells)) == expected).all()


def test_filled_by_hand():
    ring = np.array([[1, 1, 1, 0],
                     [1, 0, 1, 0],
                     [1, 1, 1, 0],
                     [0, 0, 0, 0]], bool)
    filled = _filled(ring)
    assert filled.shape == (6, 6)
    assert filled[0].sum() == filled[-1].sum() == filled[:, 0].sum() == filled[:, -1].sum() == 0
    assert filled[2, 2] == 1 and filled[1:-1, 1:-1].sum() == 9  # the hole, nothing else
    # the outside reaches a hole across cell sides only: open at a corner, it stays a hole
    corner_open = ring.copy()
    corner_open[0, 2] = False
    assert _filled(corner_open)[2, 2] == 1
    side_open = ring.copy()
    side_open[0, 1] = False
    assert _filled(side_open)[2, 2] == 0


@settings(max_examples=300, deadline=None)
@given(grids)
def test_filled_equal_scipy(grid):
    assert (_filled(grid)[1:-1, 1:-1].astype(bool) == ndimage.binary_fill_holes(grid)).all()


@settings(max_examples=300, deadline=None)
@given(grids)
def test_mean_index_equal_numpy(grid):
    if not grid.any():
        return
    ys, xs = np.nonzero(grid)
    assert _mean_index(grid, 0, len(xs)) == xs.mean()
    assert _mean_index(grid, 1, len(ys)) == ys.mean()
