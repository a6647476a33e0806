"""The adaptive method's fast steps give what the straightforward formulation gives.

Labels are described in one numba pass instead of OpenCV's statistics, holes are filled by a
flood from the window's edge instead of ``scipy.ndimage.binary_fill_holes``, a region's mean
cell comes from integer sums, the blocks' medians of the local scene kinds from one sort
instead of ``np.nanmedian``, the shading cue from a numba loop, and the valid cells of a mask
are kept for the next frame; each is compared here with the direct computation, on hand-made
and on random input.
"""

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from icemap.core._adaptive_kernels import label_stats, regions_with_core, shading_novelty
from icemap.core.adaptive import _nan_medians
from icemap.core.adaptive_model import _valid_cells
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


def test_nan_medians_by_hand():
    nan = np.nan
    blocks = np.array([[[1, 10], [3, 30], [nan, nan], [2, 20]],      # odd: the middle
                       [[4, 1], [nan, nan], [1, 2], [nan, nan]]],    # even: the middle two
                      np.float32)
    assert _nan_medians(blocks).tolist() == [[2.0, 20.0], [2.5, 1.5]]


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.integers(1, 120), st.booleans())
def test_nan_medians_equal_nanmedian(seed, n_blocks, n_cells, whole):
    rng = np.random.default_rng(seed)
    blocks = rng.normal(0, 10, (n_blocks, n_cells, 4)).astype(np.float32)
    if whole:
        blocks = np.round(blocks)  # ties
    invalid = rng.random((n_blocks, n_cells)) < rng.uniform(0, 0.9)
    invalid[:, 0] = False
    blocks[invalid] = np.nan
    expected = np.nanmedian(blocks, axis=1)
    mine = _nan_medians(blocks)
    assert mine.dtype == expected.dtype and np.array_equal(mine, expected)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 4))
def test_shading_novelty_equal_numpy(seed, n_modes):
    rng = np.random.default_rng(seed)
    n = 500
    shade = rng.gamma(1.0, 0.1, n).astype(np.float32)
    valid = rng.random(n) < 0.9
    modes = np.column_stack([rng.uniform(0, 0.2, n_modes), rng.uniform(0.05, 0.3, n_modes)])
    out = np.zeros((8, n), np.float32)
    out[0] = rng.gamma(1.0, 2.0, n)
    out[1] = np.where(valid, rng.integers(0, n_modes, n), -1)
    expected = out.copy()
    best = np.maximum(expected[1].astype(np.int64), 0)
    expected[7] = np.where(valid, np.maximum(shade - modes[best, 0], 0.0) / modes[best, 1], 0.0)
    np.maximum(expected[0], expected[7], out=expected[0])
    shading_novelty(shade, valid, modes, out)
    assert np.array_equal(out, expected)


def test_valid_cells_follow_the_mask():
    grid = (9, 16)
    mask = np.ones((90, 160), np.uint8)
    mask[:30, :40] = 0
    first = _valid_cells(mask, grid)
    assert not first[:3, :4].any() and first[3:].all()
    first[:] = False  # the caller's copy: the kept answer is not changed by it
    assert _valid_cells(mask, grid)[3:].all()
    mask[60:, 100:] = 0  # the same array, changed in place
    second = _valid_cells(mask, grid)
    assert not second[6:, 10:].any() and second[:6, 4:].all()
    assert _valid_cells(None, grid).all()
