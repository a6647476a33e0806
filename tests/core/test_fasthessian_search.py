"""The fast-Hessian search equals a plain search over every layer computed in full.

fast_hessian stores only the middle layers of each octave and works out the outermost two
around candidates (cell by cell, or densely when there are many); this checks that the keypoints
are exactly those of the straightforward search on :func:`hessian_layer`'s full layers.
"""

import cv2
import numpy as np
import pytest

from icemap.core.fasthessian import (QUIET, _TILE_COLS, _TILE_ROWS, _block_ranges, _integral,
                                     _interpolate, _layer_geometry, _mid_geometry,
                                     _octave_dets, _outer_layer, _phased_integral, _quiet_tiles,
                                     _stored_det, fast_hessian, hessian_layer, layer_sizes)


def plain_search(gray, threshold, n_octaves, n_layers):
    rows, cols = gray.shape
    found = []
    for octave, sizes in enumerate(layer_sizes(n_octaves, n_layers)):
        step = 1 << octave
        if sizes[2] > min(rows, cols):
            break
        dets = np.stack([hessian_layer(gray, size=int(s), step=step) for s in sizes])
        thr = np.float32(threshold)
        for layer in range(1, len(sizes) - 1):
            size = int(sizes[layer])
            margin = (int(sizes[layer + 1]) // 2) // step + 1
            for i in range(margin, rows // step - margin):
                for j in range(margin, cols // step - margin):
                    val = dets[layer, i, j]
                    if not val > thr:
                        continue
                    cube = dets[layer - 1:layer + 2, i - 1:i + 2, j - 1:j + 2]
                    if (cube >= val).sum() != 1:  # only itself
                        continue
                    ox, oy, os = _interpolate(cube.astype(np.float64))
                    if (ox == 0 and oy == 0 and os == 0) or max(abs(ox), abs(oy), abs(os)) > 1:
                        continue
                    top = step * (i - (size // 2) // step)
                    left = step * (j - (size // 2) // step)
                    x = np.float32(left + (size - 1) * 0.5) + np.float32(ox * step)
                    y = np.float32(top + (size - 1) * 0.5) + np.float32(oy * step)
                    ds = size - int(sizes[layer - 1])
                    s = np.rint(np.float32(size) + np.float32(os * ds))
                    found.append((float(val), float(s), octave, float(y), float(x)))
    # OpenCV's order: response, size, octave, y descending; x ascending
    found.sort(key=lambda f: (-f[0], -f[1], -f[2], -f[3], f[4]))
    return found


def as_tuples(kps):
    return sorted(((float(r), float(s), float(y), float(x)) for (x, y), s, r in
                   zip(kps.xy, kps.size, kps.response)), key=lambda f: (-f[0], -f[1], -f[2], f[3]))


@pytest.mark.parametrize("threshold", [5.0, 400.0, 5000.0])
def test_search_equals_plain_search_over_full_layers(threshold):
    rng = np.random.default_rng(3)
    noise = rng.normal(0, 1, (150, 190))
    gray = np.clip(120 + 40 * cv2.GaussianBlur(noise, (0, 0), 2.0) / 0.14, 0, 255).astype(np.uint8)
    got = fast_hessian(gray, hessian_threshold=threshold, n_octaves=2, n_octave_layers=3)
    want = plain_search(gray, threshold, 2, 3)
    assert len(got) == len(want) > 0
    assert as_tuples(got) == [(r, s, y, x) for r, s, _, y, x in want]


def test_one_octave_layer_has_both_outer_layers_computed():
    rng = np.random.default_rng(5)
    gray = rng.integers(0, 256, (80, 90), dtype=np.uint8)
    got = fast_hessian(gray, hessian_threshold=50.0, n_octaves=1, n_octave_layers=1)
    want = plain_search(gray, 50.0, 1, 1)
    assert as_tuples(got) == [(r, s, y, x) for r, s, _, y, x in want]


@pytest.mark.parametrize("step", [1, 2])
@pytest.mark.parametrize("n_cand", [5, 3000])  # cell by cell, and densely
def test_outer_layer_cells_equal_the_full_layer(step, n_cand):
    rng = np.random.default_rng(11)
    gray = rng.integers(0, 256, (97, 131), dtype=np.uint8)
    size = 15 * step if step == 1 else 18
    full = hessian_layer(gray, size=size, step=step)
    phased = _phased_integral(_integral(gray), step)
    rows, cols, weights = _layer_geometry(size)
    ci = rng.integers(1, full.shape[0] - 1, n_cand)
    cj = rng.integers(1, full.shape[1] - 1, n_cand)
    keep = np.ones(n_cand, bool)
    keep[::3] = False
    cells = _outer_layer(phased, *gray.shape, size, step, rows, cols, weights, ci, cj, keep)
    for c in range(n_cand):
        want = full[ci[c] - 1:ci[c] + 2, cj[c] - 1:cj[c] + 2] if keep[c] else np.zeros((3, 3))
        np.testing.assert_array_equal(cells[c], want)


@pytest.mark.parametrize("cols", [64, 77, 130, 131])
def test_halved_phases_equal_the_direct_split(cols):
    from icemap.core.fasthessian import _halved_phases

    integral = _integral(np.random.default_rng(2).integers(0, 256, (21, cols), dtype=np.uint8))
    phased = integral[None]
    for step in (2, 4, 8, 16, 32):
        phased = _halved_phases(phased)
        np.testing.assert_array_equal(phased, _phased_integral(integral, step))


def smooth_ice(seed, shape=(190, 300), noise=2):
    """Grey levels 100..100 + noise (smooth ice) with a few blobs and a textured patch."""
    rng = np.random.default_rng(seed)
    gray = 100.0 + rng.integers(0, noise + 1, shape)
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    for _ in range(6):
        cy, cx = rng.uniform(10, shape[0] - 10), rng.uniform(10, shape[1] - 10)
        sigma, amp = rng.uniform(1.5, 6), rng.choice([-1, 1]) * rng.uniform(20, 90)
        gray += amp * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * sigma ** 2))
    y0, x0 = rng.integers(0, shape[0] - 40), rng.integers(0, shape[1] - 60)
    gray[y0:y0 + 40, x0:x0 + 60] = rng.integers(60, 200, (40, 60))
    return np.clip(gray, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("threshold", [5.0, 50.0, 400.0])
@pytest.mark.parametrize("step", [1, 2])
def test_quiet_tiles_hold_no_response_above_the_threshold(threshold, step):
    for seed in range(4):
        gray = smooth_ice(seed, noise=1 if threshold == 5.0 else 2)
        blocks = _block_ranges(gray)
        n_quiet = 0
        for size in layer_sizes(2, 3)[step - 1][1:-1]:
            quiet = _quiet_tiles(*blocks, *gray.shape, step, int(size), np.float32(threshold))
            full = hessian_layer(gray, size=int(size), step=step)
            for a, b in zip(*np.nonzero(quiet)):
                tile = full[a * _TILE_ROWS:(a + 1) * _TILE_ROWS,
                            b * _TILE_COLS:(b + 1) * _TILE_COLS]
                assert tile.max() < threshold
            n_quiet += quiet.sum()
            assert not quiet.all()  # the blobs and the patch are never quiet
        assert n_quiet > 0


@pytest.mark.parametrize("threshold", [5.0, 50.0, 400.0])
def test_search_skipping_quiet_tiles_equals_plain_search(threshold):
    for seed in range(4):
        gray = smooth_ice(seed, noise=1 if threshold == 5.0 else 2)
        assert _quiet_tiles(*_block_ranges(gray), *gray.shape, 1, 15,
                            np.float32(threshold)).any()
        got = fast_hessian(gray, hessian_threshold=threshold, n_octaves=2)
        want = plain_search(gray, threshold, 2, 3)
        assert len(got) == len(want) > 0
        assert as_tuples(got) == [(r, s, y, x) for r, s, _, y, x in want]
        dense = fast_hessian(gray, hessian_threshold=threshold, n_octaves=2, skip_quiet=False)
        assert as_tuples(got) == as_tuples(dense)


@pytest.mark.parametrize("step", [1, 2])
def test_a_quiet_cell_is_worked_out_when_read(step):
    gray = smooth_ice(7)
    sizes = layer_sizes(2, 3)[step - 1]
    phased = _phased_integral(_integral(gray), step)
    dets = _octave_dets(phased, gray.shape, sizes[1:-1], step)
    full = dets.copy()
    rng = np.random.default_rng(1)
    cells = [(int(k), int(rng.integers(0, dets.shape[1])), int(rng.integers(0, dets.shape[2])))
             for k in rng.integers(0, 3, 50)]
    for k, r, c in cells:
        dets[k, r, c] = QUIET
    geo = _mid_geometry(tuple(int(v) for v in sizes[1:-1]))
    for k, r, c in cells:
        got = _stored_det(dets, k, r, c, phased, *gray.shape, sizes, step, geo)
        assert got == full[k, r, c]
