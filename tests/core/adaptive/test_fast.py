"""The adaptive method's fast steps give what the straightforward formulation gives.

Labels are described in one numba pass instead of OpenCV's statistics, holes are filled by a
flood from the window's edge instead of ``scipy.ndimage.binary_fill_holes``, a region's mean
cell comes from integer sums, the blocks' medians of the local scene kinds from one sort instead
of ``np.nanmedian``, the shading cue and the thin lines' contrast from numba loops, the valid
cells of a mask are kept for the next frame, a region's share of cells of its chromaticity is
counted by one numba pass, a cell's largest channel comes from two ``np.maximum``, each cell's
novelty from a numba loop over the modes, the median and a quantile of a crop's grey levels from
their counts, a frame is averaged down by a whole factor and its gradient energy to the grid in
numba; each is compared here with the direct computation, on hand-made and on random input.
"""

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from icemap.core.adaptive._kernels import (AREA_DOWN, N_ROWS, ROW_LINE, ROW_MODE,
                                           ROW_NOVELTY, ROW_SHADING, area_down, cell_novelty,
                                           gradient_energy_down, label_stats, line_contrast,
                                           line_novelty, near_chroma, regions_with_core,
                                           shading_novelty)
from icemap.core.adaptive._model import (LINE_ALONG, LINE_FLANKS, channel_max, resize_area,
                                         valid_cells)
from icemap.core.adaptive._regions import (common_colour, common_colour_direct, fill_holes,
                                           mean_index, median_of_counts, quantile_of_counts)
from icemap.core.adaptive._score import nan_medians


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
    filled = fill_holes(ring)
    assert filled.shape == (6, 6)
    assert filled[0].sum() == filled[-1].sum() == filled[:, 0].sum() == filled[:, -1].sum() == 0
    assert filled[2, 2] == 1 and filled[1:-1, 1:-1].sum() == 9  # the hole, nothing else
    # the outside reaches a hole across cell sides only: open at a corner, it stays a hole
    corner_open = ring.copy()
    corner_open[0, 2] = False
    assert fill_holes(corner_open)[2, 2] == 1
    side_open = ring.copy()
    side_open[0, 1] = False
    assert fill_holes(side_open)[2, 2] == 0


@settings(max_examples=300, deadline=None)
@given(grids)
def test_filled_equal_scipy(grid):
    assert (fill_holes(grid)[1:-1, 1:-1].astype(bool) == ndimage.binary_fill_holes(grid)).all()


@settings(max_examples=300, deadline=None)
@given(grids)
def test_mean_index_equal_numpy(grid):
    if not grid.any():
        return
    ys, xs = np.nonzero(grid)
    assert mean_index(grid, 0, len(xs)) == xs.mean()
    assert mean_index(grid, 1, len(ys)) == ys.mean()


def test_nan_medians_by_hand():
    nan = np.nan
    blocks = np.array([[[1, 10], [3, 30], [nan, nan], [2, 20]],      # odd: the middle
                       [[4, 1], [nan, nan], [1, 2], [nan, nan]]],    # even: the middle two
                      np.float32)
    assert nan_medians(blocks).tolist() == [[2.0, 20.0], [2.5, 1.5]]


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
    mine = nan_medians(blocks)
    assert mine.dtype == expected.dtype and np.array_equal(mine, expected)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 4))
def test_shading_novelty_equal_numpy(seed, n_modes):
    rng = np.random.default_rng(seed)
    n = 500
    shade = rng.gamma(1.0, 0.1, n).astype(np.float32)
    valid = rng.random(n) < 0.9
    modes = np.column_stack([rng.uniform(0, 0.2, n_modes), rng.uniform(0.05, 0.3, n_modes)])
    out = np.zeros((N_ROWS, n), np.float32)
    out[ROW_NOVELTY] = rng.gamma(1.0, 2.0, n)
    out[ROW_MODE] = np.where(valid, rng.integers(0, n_modes, n), -1)
    expected = out.copy()
    best = np.maximum(expected[ROW_MODE].astype(np.int64), 0)
    expected[ROW_SHADING] = np.where(valid, np.maximum(shade - modes[best, 0], 0.0)
                                     / modes[best, 1], 0.0)
    np.maximum(expected[ROW_NOVELTY], expected[ROW_SHADING], out=expected[ROW_NOVELTY])
    shading_novelty(shade, valid, modes, out)
    assert np.array_equal(out, expected)


def test_valid_cells_follow_the_mask():
    grid = (9, 16)
    mask = np.ones((90, 160), np.uint8)
    mask[:30, :40] = 0
    first = valid_cells(mask, grid)
    assert not first[:3, :4].any() and first[3:].all()
    first[:] = False  # the caller's copy: the kept answer is not changed by it
    assert valid_cells(mask, grid)[3:].all()
    mask[60:, 100:] = 0  # the same array, changed in place
    second = valid_cells(mask, grid)
    assert not second[6:, 10:].any() and second[:6, 4:].all()
    assert valid_cells(None, grid).all()


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.tuples(st.integers(1, 30), st.integers(1, 30)))
def test_channel_max_equal_numpy(seed, shape):
    rng = np.random.default_rng(seed)
    values = rng.normal(0.5, 0.3, (*shape, 3)).astype(np.float32)
    tie = rng.random(shape) < 0.2
    values[tie] = np.round(values[tie] * 4) / 4
    assert np.array_equal(channel_max(values), values.max(axis=-1))


def _common_case(seed: int, shape: tuple[int, int], level: float):
    """A grid of cells (CIELAB of a bluish ice with a second, greener stuff in patches, some
    dark, some masked) labelled into novel regions, as :func:`common_colour` sees it."""
    rng = np.random.default_rng(seed)
    h, w = shape
    lab = np.empty((h, w, 3), np.float32)
    lab[..., 0] = rng.uniform(5, 80, shape)
    second = blobs(seed + 1, shape, 0.5)
    lab[..., 1] = np.where(second, -12.0, -2.0) + rng.normal(0, 3, shape)
    lab[..., 2] = np.where(second, 8.0, -20.0) + rng.normal(0, 3, shape)
    if rng.random() < 0.3:  # whole numbers: distances exactly at the radius
        lab = np.round(lab)
    valid = rng.random(shape) > rng.uniform(0, 0.3)
    weak = blobs(seed, shape, level).astype(np.uint8)
    n, labels = cv2.connectedComponentsWithAlgorithm(weak, 8, cv2.CV_32S, cv2.CCL_GRANA)
    cov = np.diag([25.0, 9.0, 9.0])
    cov[1, 2] = cov[2, 1] = rng.uniform(-4, 4)
    return lab, valid, n, labels, np.linalg.inv(cov[1:, 1:])


def _common_by_numpy(lab, valid, labels, i, box, core, icov, radius, share, min_lightness):
    """:func:`common_colour` as it was written before :func:`near_chroma`, on NumPy arrays (its last
    step is :func:`common_colour_direct`)."""
    centre = np.median(core, axis=0)
    if centre[0] < min_lightness:
        return False
    gh, gw = labels.shape
    y0, x0 = max(0, box[0].start - 3), max(0, box[1].start - 3)
    y1, x1 = min(gh, box[0].stop + 3), min(gw, box[1].stop + 3)
    grown = cv2.dilate((labels[y0:y1, x0:x1] == i).astype(np.uint8), np.ones((5, 5), np.uint8))
    around = (grown > 0) & (labels[y0:y1, x0:x1] == 0) & valid[y0:y1, x0:x1]
    if around.any():
        step = np.median(lab[y0:y1, x0:x1, 1:][around], axis=0) - centre[1:]
        if step @ icov @ step < radius * radius:
            return False
    return common_colour_direct(lab, valid, labels, box, centre, icov, radius, share, min_lightness)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.tuples(st.integers(2, 40), st.integers(2, 40)),
       st.floats(0.5, 0.6), st.floats(0.5, 4.0), st.floats(0.0, 0.5))
def test_common_equal_numpy(seed, shape, level, radius, share):
    lab, valid, n, labels, icov = _common_case(seed, shape, level)
    for i in range(1, n):
        ys, xs = np.nonzero(labels == i)
        box = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1))
        core = lab[labels == i]
        args = (lab, valid, labels, i, box, core, icov, radius, share, 20.0)
        assert common_colour(*args) == _common_by_numpy(*args)
        # the count alone (the surround's test aside), and NumPy's direct count of it
        centre = np.median(core, axis=0)
        n_valid, cells, near, unsure = near_chroma(
            lab, valid, labels, 20.0, box[0].start, box[0].stop, box[1].start, box[1].stop,
            np.ascontiguousarray(centre[1:]), icov, float(radius * radius))
        assert n_valid == np.count_nonzero(valid[::2, ::2])
        if not unsure:
            assert (bool(cells > 0 and near >= share * n_valid)
                    == common_colour_direct(lab, valid, labels, box, centre, icov, radius,
                                            share, 20.0))


def test_near_chroma_by_hand():
    # a 1 x 10 grid: every other cell counted (columns 0, 2, 4, 6, 8)
    lab = np.zeros((1, 10, 3), np.float32)
    lab[0, ::2, 0] = 50.0
    lab[0, ::2, 1] = [0, 1, 0, 3, 0.5]
    lab[0, ::2, 2] = [0, 0, 2, 0, 0]
    lab[0, 1::2] = 99.0                      # never read
    valid = np.ones((1, 10), bool)
    labels = np.zeros((1, 10), np.int32)
    icov, centre = np.eye(2), np.float32([0, 0])
    # radius 1.5: columns 0, 2, 8 are within; 4 (distance 2) and 6 (3) are not
    assert near_chroma(lab, valid, labels, 20.0, 0, 0, 0, 0, centre, icov, 2.25) == (5, 5, 3, 0)
    # the box of columns 0-2 leaves out two cells, a region's cell (label 1) one more, a dark
    # cell another; an invalid cell is not counted at all
    labels[0, 8] = 1
    lab[0, 6, 0] = 10.0
    valid[0, 4] = False
    assert near_chroma(lab, valid, labels, 20.0, 0, 1, 0, 3, centre, icov, 2.25) == (4, 0, 0, 0)
    # a cell exactly at the radius is left to NumPy
    labels[:], lab[0, 6, 0], valid[0, 4] = 0, 50.0, True
    assert near_chroma(lab, valid, labels, 20.0, 0, 0, 0, 0, centre, icov, 4.0) == (5, 5, 3, 1)


def _novelty_by_numpy(lab, tex, valid, cues, allowed, lab_lut, ab_lut, tex_centre, tex_below,
                      tex_above, light, mode_kind, min_lightness, step, ab_min):
    """Rows ROW_NOVELTY..ROW_TEXTURE (0-4) of :func:`cell_novelty` for every cell and mode at
    once, in NumPy."""
    n_l, n_ab = lab_lut.shape[1], lab_lut.shape[2]
    # the kernel bins in float64 (its step and ab_min are float64): in float32 a value a hair
    # below a bin's edge rounds onto it (a* = -20.000002 + 64 -> 44.0, bin 22 instead of 21)
    lab64 = lab.astype(np.float64)
    ql = np.clip((lab64[:, 0] / step).astype(np.int64), 0, n_l - 1)
    qa = np.clip(((lab64[:, 1] - ab_min) / step).astype(np.int64), 0, n_ab - 1)
    qb = np.clip(((lab64[:, 2] - ab_min) / step).astype(np.int64), 0, n_ab - 1)
    dark = lab[:, 0] < min_lightness
    cue = np.where(dark & (cues == 2), 0, cues)
    no_colour = dark | (cue == 1)

    def skewed(value, centre, below, above):  # (N, M)
        d = value[:, None] - centre[None]
        return np.where(d > 0, d / above[None], -d / below[None])

    dt = skewed(tex, tex_centre, tex_below, tex_above)
    dc = np.where(cue[:, None] == 1, skewed(lab[:, 0], light[:, 0], light[:, 1], light[:, 2]),
                  np.where(cue[:, None] == 2, ab_lut[:, qa, qb].T.astype(np.float64),
                           lab_lut[:, ql, qa, qb].T.astype(np.float64)))
    d = np.maximum(dc, dt)
    d[((allowed[:, None] >> mode_kind[None]) & 1) == 0] = np.inf
    best = d.argmin(axis=1)
    own = d[np.arange(len(d)), best]
    best[own == np.inf] = len(mode_kind) - 1       # no allowed mode: the last one's distances
    rows = np.arange(len(d))
    out = np.stack([own, np.where(own == np.inf, -1, best), dc[rows, best],
                    np.where(no_colour, 0.0, ab_lut[best, qa, qb]), dt[rows, best]])
    out[:, ~valid] = 0.0
    return out.astype(np.float32)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 5), st.integers(1, 3))
def test_cell_novelty_equal_numpy(seed, n_modes, n_kinds):
    rng = np.random.default_rng(seed)
    n, n_l, n_ab, step, ab_min = 400, 51, 64, 2.0, -64.0
    lab = np.column_stack([rng.uniform(-5, 110, n), rng.uniform(-80, 80, n),
                           rng.uniform(-80, 80, n)]).astype(np.float32)
    if rng.random() < 0.3:
        lab = np.round(lab / 2) * 2  # on the tables' bin edges
    tex = rng.normal(2.0, 1.0, n).astype(np.float32)
    valid = rng.random(n) < 0.9
    cues = rng.choice(np.array([0, 1, 2], np.int8), n, p=[0.6, 0.2, 0.2])
    mode_kind = rng.integers(0, n_kinds, n_modes)
    allowed = rng.integers(0, 2 ** n_kinds, n).astype(np.int64)  # some cells: no allowed mode
    lab_lut = rng.gamma(2.0, 2.0, (n_modes, n_l, n_ab, n_ab)).astype(np.float32)
    ab_lut = rng.gamma(2.0, 2.0, (n_modes, n_ab, n_ab)).astype(np.float32)
    if rng.random() < 0.3:
        lab_lut, ab_lut = np.round(lab_lut), np.round(ab_lut)  # ties between modes
    tex_centre = rng.normal(2.0, 0.5, n_modes)
    tex_below, tex_above = rng.uniform(0.1, 1.0, n_modes), rng.uniform(0.1, 1.0, n_modes)
    light = np.column_stack([rng.uniform(20, 80, n_modes), rng.uniform(1, 10, n_modes),
                             rng.uniform(1, 10, n_modes)])
    args = (lab, tex, valid, cues, allowed, lab_lut, ab_lut, tex_centre, tex_below, tex_above,
            light, mode_kind, 30.0, step, ab_min)
    out = np.full((N_ROWS, n), 7.0, np.float32)
    cell_novelty(*args, out)
    assert np.array_equal(out[:ROW_SHADING], _novelty_by_numpy(*args))
    assert (out[ROW_SHADING:] == 7.0).all()  # the shading's and lines' rows are left alone


def test_order_statistics_of_counts_by_hand():
    counts = np.zeros(256, np.int64)
    counts[[3, 10]] = 1          # values 3, 10
    assert median_of_counts(counts) == 6.5
    counts[200] = 1              # 3, 10, 200
    assert median_of_counts(counts) == 10.0
    assert quantile_of_counts(counts, 0.5) == 10.0
    assert quantile_of_counts(counts, 0.75) == 105.0
    assert quantile_of_counts(counts, 1.0) == 200.0


@settings(max_examples=500, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 3000),
       st.one_of(st.sampled_from([0.98, 0.5, 0.0, 1.0]), st.floats(0.0, 1.0)),
       st.integers(1, 256))
def test_order_statistics_of_counts_equal_numpy(seed, n, q, levels):
    rng = np.random.default_rng(seed)
    values = rng.integers(0, levels, n).astype(np.uint8) + rng.integers(0, 256 - levels + 1)
    counts = np.bincount(values, minlength=256)
    as_float = values.astype(np.float32)
    assert median_of_counts(counts) == float(np.median(as_float))
    assert quantile_of_counts(counts, q) == float(np.quantile(as_float, q))


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 18), st.integers(1, 12), st.integers(1, 12),
       st.sampled_from([1, 3]), st.booleans())
def test_area_equal_opencv(seed, k, gw, gh, channels, smooth):
    rng = np.random.default_rng(seed)
    shape = (gh * k, gw * k) + ((channels,) if channels > 1 else ())
    image = rng.integers(0, 256, shape).astype(np.uint8)
    if smooth:  # neighbours alike: block sums near the halves
        image = cv2.GaussianBlur(image, (0, 0), 2.0)
    expected = cv2.resize(image, (gw, gh), interpolation=cv2.INTER_AREA)
    mine = resize_area(image, (gw, gh))
    assert mine.shape == expected.shape and mine.dtype == expected.dtype
    assert np.array_equal(mine, expected)


def test_area_down_every_block_sum():
    # every sum a k x k block can have, one block each, against OpenCV
    for k in range(3, 17):
        n = k * k * 255 + 1
        base, extra = np.divmod(np.arange(n), k * k)
        blocks = base[:, None] + (np.arange(k * k)[None] < extra[:, None])
        image = blocks.reshape(n, k, k).transpose(1, 0, 2).reshape(k, n * k).astype(np.uint8)
        expected = cv2.resize(image, (n, 1), interpolation=cv2.INTER_AREA)
        assert np.array_equal(area_down(image, k, 1), expected), k


def _line_direct(light: np.ndarray) -> np.ndarray:
    """The strongest thin line through every cell, straight from its definition."""
    gh, gw = light.shape
    out = np.zeros((gh, gw))

    def at(y, x):
        return float(light[y, x]) if 0 <= y < gh and 0 <= x < gw else None

    for i in range(gh):
        for j in range(gw):
            best = 0.0
            for along, (fy, fx) in zip(LINE_ALONG, LINE_FLANKS):
                def contrast(y, x):
                    c, f1, f2 = at(y, x), at(y + fy, x + fx), at(y - fy, x - fx)
                    return None if None in (c, f1, f2) else c - 0.5 * (f1 + f2)
                own = contrast(i, j)
                a = [contrast(i + dy, j + dx) for dy, dx in along]
                b = [contrast(i - dy, j - dx) for dy, dx in along]
                if own is None or None in a or None in b:
                    continue  # the direction leaves the grid
                a, b = np.mean(a), np.mean(b)
                if a * b > 0 and a * own > 0:
                    weakest = min(abs(a), abs(b), abs(own))
                    if weakest > abs(best):
                        best = np.copysign(weakest, a)
            out[i, j] = best
    return out


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 24), st.integers(1, 24))
def test_line_contrast_equal_its_definition(seed, gh, gw):
    rng = np.random.default_rng(seed)
    light = (40 + 8 * rng.standard_normal((gh, gw))).astype(np.float32)
    if gw > 12:
        light[:, gw // 2] -= 15  # a line, so that some cells have one
    values = np.zeros(gh * gw, np.float32)
    line_contrast(light, np.arange(gh * gw, dtype=np.int64), LINE_ALONG, LINE_FLANKS, values)
    assert np.allclose(values.reshape(gh, gw), _line_direct(light), atol=1e-4)
def _gradient_energy_by_opencv(fine: np.ndarray) -> np.ndarray:
    """What :func:`icemap.core.adaptive._model.frame_cells` computes without the kernel."""
    gx = cv2.Sobel(fine, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(fine, cv2.CV_32F, 0, 1, ksize=3)
    energy = gx * gx + gy * gy
    energy[0], energy[-1] = energy[1], energy[-2]
    energy[:, 0], energy[:, -1] = energy[:, 1], energy[:, -2]
    h, w = fine.shape
    return cv2.resize(energy, (w // 2, h // 2), interpolation=cv2.INTER_AREA)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 30), st.integers(2, 30),
       st.sampled_from(["noise", "smooth", "extremes"]))
def test_gradient_energy_down_equal_opencv(seed, half_h, half_w, kind):
    rng = np.random.default_rng(seed)
    fine = rng.integers(0, 256, (2 * half_h, 2 * half_w)).astype(np.uint8)
    if kind == "smooth":
        fine = cv2.GaussianBlur(fine, (0, 0), 1.5)
    elif kind == "extremes":  # the largest gradients: 0 beside 255
        fine = np.where(rng.random(fine.shape) < 0.5, 0, 255).astype(np.uint8)
    expected = _gradient_energy_by_opencv(fine)
    mine = gradient_energy_down(fine)
    assert mine.dtype == expected.dtype and np.array_equal(mine, expected)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 12), st.integers(1, 12))
def test_area_down_compiled_for_one_factor_equal_opencv(seed, gw, gh):
    rng = np.random.default_rng(seed)
    for (k, channels), kernel in AREA_DOWN.items():
        image = rng.integers(0, 256, (gh * k, gw * k * channels)).astype(np.uint8)
        expected = cv2.resize(image.reshape(gh * k, gw * k, channels), (gw, gh),
                              interpolation=cv2.INTER_AREA).reshape(gh, gw * channels)
        assert np.array_equal(kernel(image), expected), (k, channels)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 4))
def test_line_novelty_equal_numpy(seed, n_modes):
    rng = np.random.default_rng(seed)
    n = 500
    line = rng.normal(0, 4, n).astype(np.float32)
    line[rng.random(n) < 0.3] = 0.0
    valid = rng.random(n) < 0.9
    modes = np.column_stack([rng.uniform(0, 3, n_modes), rng.uniform(0.5, 3, n_modes)])
    out = np.zeros((N_ROWS, n), np.float32)
    out[ROW_NOVELTY] = rng.gamma(1.0, 2.0, n)
    out[ROW_MODE] = np.where(valid, rng.integers(0, n_modes, n), -1)
    expected = out.copy()
    best = np.maximum(expected[ROW_MODE], 0).astype(np.intp)
    d = (np.abs(line) - modes[best, 0]) / modes[best, 1]
    expected[ROW_LINE] = np.where(valid, np.maximum(d, 0.0), 0.0)
    np.maximum(expected[ROW_NOVELTY], expected[ROW_LINE], out=expected[ROW_NOVELTY])
    line_novelty(line, valid, modes, out)
    assert np.array_equal(out, expected)
