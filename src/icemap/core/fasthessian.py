"""The SURF keypoint detector (fast-Hessian), laid out as OpenCV's ``SURF_create``.

pip builds of OpenCV lack SURF, and the paper only uses keypoint locations, so this module
re-implements the detector of opencv_contrib ``xfeatures2d/src/surf.cpp``: box-filter Hessians on
an integral image, 3x3x3 non-maximum suppression and Brown-Lowe interpolation. No descriptors.
See ``docs/surf.md`` for the layout and where it departs from surf.cpp.
"""

from __future__ import annotations

import functools

import cv2
import numba
import numpy as np

from icemap.core.results import Keypoints
from icemap.core.validate import check_gray, check_mask
from icemap.errors import ConfigError

__all__ = ["DXX_PATTERN", "DXY_PATTERN", "DYY_PATTERN", "HAAR_SIZE_INC", "fast_hessian",
           "hessian_layer", "layer_sizes", "resize_haar_pattern"]

# Filter side of the first layer of the first octave, and its growth per layer (surf.cpp).
HAAR_SIZE0 = 9
HAAR_SIZE_INC = 6

# The 9x9 box patterns of surf.cpp: (x1, y1, x2, y2, weight), half-open boxes relative to the
# filter's top-left corner.
DXX_PATTERN = ((0, 2, 3, 7, 1), (3, 2, 6, 7, -2), (6, 2, 9, 7, 1))
DYY_PATTERN = ((2, 0, 7, 3, 1), (2, 3, 7, 6, -2), (2, 6, 7, 9, 1))
DXY_PATTERN = ((1, 1, 4, 4, 1), (5, 1, 8, 4, -1), (1, 5, 4, 8, -1), (5, 5, 8, 8, 1))

# Quiet tiles (see _quiet_tiles): cells of a middle layer in tiles of this many rows and columns
# are skipped together where the grey range bounds every det(H) below the threshold; they hold
# QUIET instead, which is below every candidate, so the search sees the same maxima.
_TILE_ROWS, _TILE_COLS = 8, 32
QUIET = np.float32(-np.inf)
_NO_TILES = np.zeros((0, 0), np.uint8)
_NO_LAYER_TILES = np.zeros((0, 0, 0), np.uint8)

# Columns of the table the search kernel returns.
_X, _Y, _SIZE, _RESPONSE, _OCTAVE, _LAYER_SIZE, _LEFT, _TOP = range(8)
_N_COLS = 8


def layer_sizes(n_octaves: int, n_octave_layers: int) -> np.ndarray:
    """Filter sides of every layer, ``(9 + 6 l) << octave``, as an (octaves, layers + 2) array."""
    layer = np.arange(n_octave_layers + 2)
    return np.array([(HAAR_SIZE0 + HAAR_SIZE_INC * layer) << o for o in range(n_octaves)],
                    np.int64)


def resize_haar_pattern(pattern, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Scale a 9x9 box pattern to a filter of side ``size``, as surf.cpp's ``resizeHaarPattern``.

    Returns
    -------
    boxes : (n, 4) int64 array
        ``x1, y1, x2, y2`` of each half-open box, rounded as OpenCV's ``cvRound`` of a float
        ratio does.
    weights : (n,) float32 array
        Pattern weight divided by the box area, so every response is in grey levels whatever
        the scale: this is what makes ``hessian_threshold`` scale-free, as in OpenCV.
    """
    ratio = np.float32(size) / np.float32(HAAR_SIZE0)
    src = np.asarray(pattern, np.int64)
    boxes = np.rint(ratio * src[:, :4].astype(np.float32)).astype(np.int64)
    area = ((boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])).astype(np.float32)
    return boxes, (src[:, 4].astype(np.float32) / area).astype(np.float32)


@functools.lru_cache(maxsize=256)
def _layer_geometry(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # Cached (read-only arrays): the same few sizes come back every frame.
    # The three patterns reduced to the box edges they use. The Dxx (Dyy) lobes share their
    # rows (columns) and abut, so 4 column (row) edges and 2 row (column) edges describe them,
    # and the 4 Dxy boxes sit on a 4x4 grid of corners: 32 integral look-ups instead of 40.
    dxx, wxx = resize_haar_pattern(DXX_PATTERN, size)
    dyy, wyy = resize_haar_pattern(DYY_PATTERN, size)
    dxy, wxy = resize_haar_pattern(DXY_PATTERN, size)
    quad = [dxy[0, 0], dxy[0, 2], dxy[1, 0], dxy[1, 2]]
    rows = np.array([dxx[0, 1], dxx[0, 3], dyy[0, 1], dyy[1, 1], dyy[2, 1], dyy[2, 3], *quad],
                    np.int64)
    cols = np.array([dxx[0, 0], dxx[1, 0], dxx[2, 0], dxx[2, 2], dyy[0, 0], dyy[0, 2], *quad],
                    np.int64)
    weights = np.concatenate([wxx, wyy, wxy]).astype(np.float32)
    for a in (rows, cols, weights):
        a.flags.writeable = False
    return rows, cols, weights


def _integral(gray: np.ndarray) -> np.ndarray:
    # int32 as in OpenCV; a frame above 2**31 / 255 pixels (larger than 4K UHD) would overflow
    # it, so such frames get an int64 integral instead.
    if gray.size * 255 < 2**31:
        return cv2.integral(np.ascontiguousarray(gray), sdepth=cv2.CV_32S)
    integral = np.zeros((gray.shape[0] + 1, gray.shape[1] + 1), np.int64)
    np.cumsum(np.cumsum(gray, axis=0, dtype=np.int64), axis=1, out=integral[1:, 1:])
    return integral


def _phased_integral(integral: np.ndarray, step: int) -> np.ndarray:
    # The integral image split by column phase: phased[p, r, k] = integral[r, k * step + p].
    # With it the samples of an octave read consecutive memory, which the compiler
    # vectorises; read at stride ``step`` the same loop runs several times slower.
    if step == 1:
        return integral[None]
    width = -(-integral.shape[1] // step)
    phased = np.zeros((step, integral.shape[0], width), integral.dtype)
    _split_phases(integral, phased)
    return phased


def _halved_phases(phased: np.ndarray) -> np.ndarray:
    """The phase split for twice the step of ``phased`` (a split for ``step``), from it.

    Phase ``p + step * q`` of the doubled step holds phase ``p`` at even (q = 0) or odd (q = 1)
    positions, so each doubling is one pass over contiguous memory with a fixed stride of 2.
    """
    step, rows, width = phased.shape
    out = np.empty((2 * step, rows, -(-width // 2)), phased.dtype)
    _halve(phased, out)
    return out


@numba.njit(cache=True, nogil=True)
def _halve(phased, out):
    step, rows, width = phased.shape
    full = width // 2
    for p in range(step):
        for r in range(rows):
            src = phased[p, r]
            even = out[p, r]
            odd = out[p + step, r]
            for k in range(full):
                even[k] = src[2 * k]
                odd[k] = src[2 * k + 1]
            if width % 2:
                # past the last column: the padding the phase split leaves at 0
                even[full] = src[width - 1]
                odd[full] = 0


@numba.njit(cache=True, nogil=True)
def _split_phases(integral, phased):
    step = phased.shape[0]
    cols = integral.shape[1]
    for r in range(integral.shape[0]):
        src = integral[r]
        for p in range(step):
            dst = phased[p, r]
            for k in range((cols - p + step - 1) // step):
                dst[k] = src[k * step + p]


@numba.njit(cache=True, nogil=True)
def _copy_rows(src, dst, n):
    # dst[:n] = src[:n] as loops: an array-to-array slice assignment makes numba compile its
    # shape-mismatch error message (string formatting, about 5 s on the first run) into the
    # kernel, so kernels copy element by element.
    for i in range(n):
        for k in range(src.shape[1]):
            dst[i, k] = src[i, k]


# Grey minimum and maximum are first taken over blocks of this many rows and columns.
_BLOCK_ROWS, _BLOCK_COLS = 8, 4


@numba.njit(cache=True, nogil=True)
def _block_ranges(gray):
    """Minimum and maximum grey level of every ``_BLOCK_ROWS x _BLOCK_COLS`` block."""
    rows, cols = gray.shape
    n_br = -(-rows // _BLOCK_ROWS)
    n_bc = -(-cols // _BLOCK_COLS)
    block_min = np.empty((n_br, n_bc), np.uint8)
    block_max = np.empty((n_br, n_bc), np.uint8)
    col_min = np.empty(cols, np.uint8)
    col_max = np.empty(cols, np.uint8)
    for br in range(n_br):
        y0 = br * _BLOCK_ROWS
        first = gray[y0]
        for x in range(cols):  # element loops, not slice copies: see _copy_rows
            col_min[x] = first[x]
            col_max[x] = first[x]
        for y in range(y0 + 1, min(y0 + _BLOCK_ROWS, rows)):
            g = gray[y]
            for x in range(cols):  # vectorised: a select per byte
                v = g[x]
                col_min[x] = v if v < col_min[x] else col_min[x]
                col_max[x] = v if v > col_max[x] else col_max[x]
        out_min = block_min[br]
        out_max = block_max[br]
        for bc in range(n_bc):
            out_min[bc] = col_min[bc * _BLOCK_COLS]
            out_max[bc] = col_max[bc * _BLOCK_COLS]
        for k in range(1, _BLOCK_COLS):
            part_min = col_min[k::_BLOCK_COLS]
            part_max = col_max[k::_BLOCK_COLS]
            for bc in range(len(part_min)):  # the last block may be short of column k
                v = part_min[bc]
                out_min[bc] = v if v < out_min[bc] else out_min[bc]
                v = part_max[bc]
                out_max[bc] = v if v > out_max[bc] else out_max[bc]
    return block_min, block_max


@numba.njit(cache=True, nogil=True)
def _quiet_tiles(block_min, block_max, rows, cols, step, size, threshold):
    """Which tiles of ``_TILE_ROWS x _TILE_COLS`` cells of a layer (filter side ``size``,
    sampling ``step``, image ``rows x cols``) cannot hold a det(H) above ``threshold``, as a
    uint8 array (1 = quiet); ``block_min, block_max`` from :func:`_block_ranges`.

    Every Haar response is a weighted sum of box means with weights (1, -2, 1) for Dxx and Dyy
    and (1, -1, -1, 1) for Dxy, so with R the grey range (max - min) over the filter,
    |Dxx|, |Dyy|, |Dxy| <= 2R and det = Dxx Dyy - 0.81 Dxy^2 <= 4 R^2. A tile is quiet when that
    bound, taken over the blocks that hold the filters of all its cells, with room for the
    float rounding, is below the threshold: smooth ice, most of a first-year ice frame.
    """
    n_cr, n_cc = rows // step, cols // step
    n_tr = -(-n_cr // _TILE_ROWS)
    n_tc = -(-n_cc // _TILE_COLS)
    quiet = np.zeros((n_tr, n_tc), np.uint8)
    if not threshold > 0:
        return quiet
    # The filter of cell c (along either axis) covers pixels (c - m) * step .. + size - 1.
    m = (size // 2) // step
    band_min = np.empty(block_min.shape[1], np.uint8)
    band_max = np.empty(block_min.shape[1], np.uint8)
    for a in range(n_tr):
        y0 = max((a * _TILE_ROWS - m) * step, 0)
        y1 = min((min((a + 1) * _TILE_ROWS, n_cr) - 1 - m) * step + size, rows)
        if y0 >= y1:
            continue
        br0, br1 = y0 // _BLOCK_ROWS, (y1 - 1) // _BLOCK_ROWS
        for bc in range(len(band_min)):
            band_min[bc] = block_min[br0, bc]
            band_max[bc] = block_max[br0, bc]
        for br in range(br0 + 1, br1 + 1):
            for bc in range(len(band_min)):
                v = block_min[br, bc]
                band_min[bc] = v if v < band_min[bc] else band_min[bc]
                v = block_max[br, bc]
                band_max[bc] = v if v > band_max[bc] else band_max[bc]
        for b in range(n_tc):
            x0 = max((b * _TILE_COLS - m) * step, 0)
            x1 = min((min((b + 1) * _TILE_COLS, n_cc) - 1 - m) * step + size, cols)
            if x0 >= x1:
                continue
            lo = np.int64(255)
            hi = np.int64(0)
            for bc in range(x0 // _BLOCK_COLS, (x1 - 1) // _BLOCK_COLS + 1):
                lo = min(lo, np.int64(band_min[bc]))
                hi = max(hi, np.int64(band_max[bc]))
            # 2R plus far more than the rounding of weights, products and sums can add
            bound = 2.0 * (hi - lo) + 0.01
            quiet[a, b] = bound * bound * 1.001 < threshold
    return quiet


@numba.njit(cache=True, nogil=True)
def _tile_run(quiet, row, start, stop, offset):
    # The samples start .. end (< stop) of a row of cells, sample k being cell k + offset,
    # that lie in a run of tiles all quiet or all not: returns (end, quiet).
    if not quiet.shape[0]:
        return stop, False
    tile_row = row // _TILE_ROWS
    tile_col = (start + offset) // _TILE_COLS
    is_quiet = quiet[tile_row, tile_col] != 0
    tile_col += 1
    while tile_col < quiet.shape[1] and (quiet[tile_row, tile_col] != 0) == is_quiet:
        tile_col += 1
    return min(stop, tile_col * _TILE_COLS - offset), is_quiet


@numba.njit(cache=True, nogil=True)
def _layer_det(phased, rows, cols, size, step, edge_rows, edge_cols, w, quiet, det):
    # surf.cpp calcLayerDetAndTrace: the sample whose filter starts at integral row i*step,
    # column j*step is stored at det[i + margin, j + margin]; every other cell is set to 0.
    # ``rows, cols`` is the image shape; see _layer_geometry for the edges. Cells in tiles
    # marked in ``quiet`` (_quiet_tiles; an empty array for none) are set to QUIET instead.
    if size > rows or size > cols:
        det[:, :] = 0
        return
    n_i = 1 + (rows - size) // step
    n_j = 1 + (cols - size) // step
    margin = (size // 2) // step
    det[:margin, :] = 0
    det[margin + n_i:, :] = 0
    det[margin:margin + n_i, :margin] = 0
    det[margin:margin + n_i, margin + n_j:] = 0
    # Flat, unsigned offsets into the phased integral instead of one view per edge: numba adds
    # no wrap-around test for an unsigned index, and 32 offsets cost less to keep than 26
    # views (about 8 % faster). ``phased`` and ``det`` are C-contiguous.
    flat = phased.ravel()
    plane = phased.shape[1] * phased.shape[2]
    width = phased.shape[2]
    col = np.empty(10, np.uint64)  # phase plane and column shift of each edge column
    for k in range(10):
        col[k] = np.uint64((edge_cols[k] % step) * plane + edge_cols[k] // step)
    out_flat = det.ravel()
    out_width = det.shape[1]
    k081 = np.float32(0.81)
    w0, w1, w2, w3, w4 = w[0], w[1], w[2], w[3], w[4]
    w5, w6, w7, w8, w9 = w[5], w[6], w[7], w[8], w[9]
    for i in range(n_i):
        y = i * step
        ra = np.uint64((y + edge_rows[0]) * width)
        rb = np.uint64((y + edge_rows[1]) * width)
        a0, a1, a2, a3 = ra + col[0], ra + col[1], ra + col[2], ra + col[3]
        b0, b1, b2, b3 = rb + col[0], rb + col[1], rb + col[2], rb + col[3]
        # Dyy's lobes share two column edges: one (left, right) pair per row edge
        r0 = np.uint64((y + edge_rows[2]) * width)
        r1 = np.uint64((y + edge_rows[3]) * width)
        r2 = np.uint64((y + edge_rows[4]) * width)
        r3 = np.uint64((y + edge_rows[5]) * width)
        y0a, y0b, y1a, y1b = r0 + col[4], r0 + col[5], r1 + col[4], r1 + col[5]
        y2a, y2b, y3a, y3b = r2 + col[4], r2 + col[5], r3 + col[4], r3 + col[5]
        # the Dxy boxes' 4x4 grid of corners
        e0 = np.uint64((y + edge_rows[6]) * width)
        e1 = np.uint64((y + edge_rows[7]) * width)
        e2 = np.uint64((y + edge_rows[8]) * width)
        e3 = np.uint64((y + edge_rows[9]) * width)
        q00, q01, q02, q03 = e0 + col[6], e0 + col[7], e0 + col[8], e0 + col[9]
        q10, q11, q12, q13 = e1 + col[6], e1 + col[7], e1 + col[8], e1 + col[9]
        q20, q21, q22, q23 = e2 + col[6], e2 + col[7], e2 + col[8], e2 + col[9]
        q30, q31, q32, q33 = e3 + col[6], e3 + col[7], e3 + col[8], e3 + col[9]
        o = np.uint64((i + margin) * out_width + margin)
        seg = 0
        while seg < n_j:
            seg_end, is_quiet = _tile_run(quiet, i + margin, seg, n_j, margin)
            if is_quiet:
                for jj in range(seg, seg_end):
                    out_flat[o + np.uint64(jj)] = QUIET
            else:
                for jj in range(seg, seg_end):
                    j = np.uint64(jj)
                    # Column sums between the two Dxx rows at the four lobe edges; lobe k is
                    # the difference of neighbours. OpenCV multiplies each integer box sum by a
                    # float weight in float and accumulates in double: keep both precisions.
                    s0 = np.int32(flat[b0 + j] - flat[a0 + j])
                    s1 = np.int32(flat[b1 + j] - flat[a1 + j])
                    s2 = np.int32(flat[b2 + j] - flat[a2 + j])
                    s3 = np.int32(flat[b3 + j] - flat[a3 + j])
                    d = np.float64(np.float32(np.int32(s1 - s0)) * w0)
                    d += np.float64(np.float32(np.int32(s2 - s1)) * w1)
                    d += np.float64(np.float32(np.int32(s3 - s2)) * w2)
                    dxx = np.float32(d)
                    t0 = np.int32(flat[y0b + j] - flat[y0a + j])
                    t1 = np.int32(flat[y1b + j] - flat[y1a + j])
                    t2 = np.int32(flat[y2b + j] - flat[y2a + j])
                    t3 = np.int32(flat[y3b + j] - flat[y3a + j])
                    d = np.float64(np.float32(np.int32(t1 - t0)) * w3)
                    d += np.float64(np.float32(np.int32(t2 - t1)) * w4)
                    d += np.float64(np.float32(np.int32(t3 - t2)) * w5)
                    dyy = np.float32(d)
                    c00 = np.int32(flat[q00 + j] + flat[q11 + j]
                                    - flat[q10 + j] - flat[q01 + j])
                    c10 = np.int32(flat[q02 + j] + flat[q13 + j]
                                    - flat[q12 + j] - flat[q03 + j])
                    c01 = np.int32(flat[q20 + j] + flat[q31 + j]
                                    - flat[q30 + j] - flat[q21 + j])
                    c11 = np.int32(flat[q22 + j] + flat[q33 + j]
                                    - flat[q32 + j] - flat[q23 + j])
                    d = np.float64(np.float32(c00) * w6)
                    d += np.float64(np.float32(c10) * w7)
                    d += np.float64(np.float32(c01) * w8)
                    d += np.float64(np.float32(c11) * w9)
                    dxy = np.float32(d)
                    out_flat[o + j] = dxx * dyy - k081 * dxy * dxy
            seg = seg_end


def _octave_dets(phased, shape, sizes, step, quiet=_NO_LAYER_TILES) -> np.ndarray:
    # ``quiet``: each layer's quiet tiles (_quiet_tiles), or an empty array for none
    dets = np.empty((len(sizes), shape[0] // step, shape[1] // step), np.float32)
    for layer, size in enumerate(sizes):
        edge_rows, edge_cols, weights = _layer_geometry(int(size))
        _layer_det(phased, shape[0], shape[1], int(size), step, edge_rows, edge_cols, weights,
                   quiet[layer] if len(quiet) else _NO_TILES, dets[layer])
    return dets


@numba.njit(cache=True, nogil=True)
def _det_at(phased, rows, cols, size, step, edge_rows, ph, sh, w, r, c):
    # One cell det[r, c] of the layer _layer_det would compute, by the same arithmetic: the
    # outermost layers of an octave are only read around candidates, so only those cells are
    # worked out (OpenCV computes them all). ``ph, sh``: phase and shift of the edge columns.
    if size > rows or size > cols:
        return np.float32(0.0)
    margin = (size // 2) // step
    i = r - margin
    j = c - margin
    if i < 0 or j < 0 or i > (rows - size) // step or j > (cols - size) // step:
        return np.float32(0.0)
    y = i * step
    k081 = np.float32(0.81)
    ra = y + edge_rows[0]
    rb = y + edge_rows[1]
    s0 = np.int32(phased[ph[0], rb, sh[0] + j] - phased[ph[0], ra, sh[0] + j])
    s1 = np.int32(phased[ph[1], rb, sh[1] + j] - phased[ph[1], ra, sh[1] + j])
    s2 = np.int32(phased[ph[2], rb, sh[2] + j] - phased[ph[2], ra, sh[2] + j])
    s3 = np.int32(phased[ph[3], rb, sh[3] + j] - phased[ph[3], ra, sh[3] + j])
    d = np.float64(np.float32(np.int32(s1 - s0)) * w[0])
    d += np.float64(np.float32(np.int32(s2 - s1)) * w[1])
    d += np.float64(np.float32(np.int32(s3 - s2)) * w[2])
    dxx = np.float32(d)
    r0, r1, r2, r3 = y + edge_rows[2], y + edge_rows[3], y + edge_rows[4], y + edge_rows[5]
    t0 = np.int32(phased[ph[5], r0, sh[5] + j] - phased[ph[4], r0, sh[4] + j])
    t1 = np.int32(phased[ph[5], r1, sh[5] + j] - phased[ph[4], r1, sh[4] + j])
    t2 = np.int32(phased[ph[5], r2, sh[5] + j] - phased[ph[4], r2, sh[4] + j])
    t3 = np.int32(phased[ph[5], r3, sh[5] + j] - phased[ph[4], r3, sh[4] + j])
    d = np.float64(np.float32(np.int32(t1 - t0)) * w[3])
    d += np.float64(np.float32(np.int32(t2 - t1)) * w[4])
    d += np.float64(np.float32(np.int32(t3 - t2)) * w[5])
    dyy = np.float32(d)
    e0, e1, e2, e3 = y + edge_rows[6], y + edge_rows[7], y + edge_rows[8], y + edge_rows[9]
    c00 = np.int32(phased[ph[6], e0, sh[6] + j] + phased[ph[7], e1, sh[7] + j]
                   - phased[ph[6], e1, sh[6] + j] - phased[ph[7], e0, sh[7] + j])
    c10 = np.int32(phased[ph[8], e0, sh[8] + j] + phased[ph[9], e1, sh[9] + j]
                   - phased[ph[8], e1, sh[8] + j] - phased[ph[9], e0, sh[9] + j])
    c01 = np.int32(phased[ph[6], e2, sh[6] + j] + phased[ph[7], e3, sh[7] + j]
                   - phased[ph[6], e3, sh[6] + j] - phased[ph[7], e2, sh[7] + j])
    c11 = np.int32(phased[ph[8], e2, sh[8] + j] + phased[ph[9], e3, sh[9] + j]
                   - phased[ph[8], e3, sh[8] + j] - phased[ph[9], e2, sh[9] + j])
    d = np.float64(np.float32(c00) * w[6])
    d += np.float64(np.float32(c10) * w[7])
    d += np.float64(np.float32(c01) * w[8])
    d += np.float64(np.float32(c11) * w[9])
    dxy = np.float32(d)
    return dxx * dyy - k081 * dxy * dxy


@numba.njit(cache=True, nogil=True)
def _interpolate(n9):
    # surf.cpp interpolateKeypoint: one Newton step on a quadratic fitted to the 3x3x3
    # neighbourhood (Brown & Lowe). n9[s, r, c] with s = layer below/at/above. Cramer's rule
    # is what OpenCV's Matx33f::solve does for a 3x3 system; a singular system gives no offset.
    b0 = -(n9[1, 1, 2] - n9[1, 1, 0]) / 2.0
    b1 = -(n9[1, 2, 1] - n9[1, 0, 1]) / 2.0
    b2 = -(n9[2, 1, 1] - n9[0, 1, 1]) / 2.0
    axx = n9[1, 1, 0] - 2.0 * n9[1, 1, 1] + n9[1, 1, 2]
    axy = (n9[1, 2, 2] - n9[1, 2, 0] - n9[1, 0, 2] + n9[1, 0, 0]) / 4.0
    axs = (n9[2, 1, 2] - n9[2, 1, 0] - n9[0, 1, 2] + n9[0, 1, 0]) / 4.0
    ayy = n9[1, 0, 1] - 2.0 * n9[1, 1, 1] + n9[1, 2, 1]
    ays = (n9[2, 2, 1] - n9[2, 0, 1] - n9[0, 2, 1] + n9[0, 0, 1]) / 4.0
    ass = n9[0, 1, 1] - 2.0 * n9[1, 1, 1] + n9[2, 1, 1]
    det = (axx * (ayy * ass - ays * ays) - axy * (axy * ass - ays * axs)
           + axs * (axy * ays - ayy * axs))
    if det == 0.0:
        return 0.0, 0.0, 0.0
    x0 = (b0 * (ayy * ass - ays * ays) - axy * (b1 * ass - ays * b2)
          + axs * (b1 * ays - ayy * b2)) / det
    x1 = (axx * (b1 * ass - ays * b2) - b0 * (axy * ass - ays * axs)
          + axs * (axy * b2 - b1 * axs)) / det
    x2 = (axx * (ayy * b2 - b1 * ays) - axy * (axy * b2 - b1 * axs)
          + b0 * (axy * ays - ayy * axs)) / det
    return x0, x1, x2


@numba.njit(cache=True, nogil=True)
def _candidates(here, margin, threshold, quiet):
    # Samples of a layer above the threshold and strictly above their 8 neighbours in the
    # layer, in row-major order, as (row, column) arrays. Cells in ``quiet`` tiles (or an
    # empty array) are below the threshold and not looked at.
    n_rows, n_cols = here.shape
    cap = 1024
    ci = np.empty(cap, np.int64)
    cj = np.empty(cap, np.int64)
    n = 0
    # One flag byte per sample, tested 8 at a time: the test below is branch-free, so it
    # vectorises, and candidates are rare, so most words of flags are 0.
    flags = np.zeros((n_cols + 15) // 8 * 8, np.uint8)
    words = flags.view(np.uint64)
    end = n_cols - margin
    out = flags[margin:end]
    for i in range(margin, n_rows - margin):
        seg = 0
        while seg < end - margin:
            seg_end, is_quiet = _tile_run(quiet, i, seg, end - margin, margin)
            if is_quiet:
                out[seg:seg_end] = 0
                seg = seg_end
                continue
            # views that start at the first sample's neighbours, indexed from 0: no negative
            # index is possible, so numba adds no wrap-around test and the loop vectorises
            a = margin + seg
            u0, u1, u2 = here[i - 1, a - 1:], here[i - 1, a:], here[i - 1, a + 1:]
            r0, r1, r2 = here[i, a - 1:], here[i, a:], here[i, a + 1:]
            d0, d1, d2 = here[i + 1, a - 1:], here[i + 1, a:], here[i + 1, a + 1:]
            flag = out[seg:]
            for j in range(seg_end - seg):
                v = r1[j]
                flag[j] = ((v > threshold) & (v > r0[j]) & (v > r2[j]) & (v > u0[j])
                           & (v > u1[j]) & (v > u2[j]) & (v > d0[j]) & (v > d1[j])
                           & (v > d2[j]))
            seg = seg_end
        if cap - n < n_cols:  # room for a whole row, so the loop below needs no test
            cap = 2 * cap + n_cols
            ci2 = np.empty(cap, np.int64)
            cj2 = np.empty(cap, np.int64)
            for k in range(n):
                ci2[k] = ci[k]
                cj2[k] = cj[k]
            ci, cj = ci2, cj2
        for w in range(len(words)):
            if words[w] == 0:
                continue
            for j in range(8 * w, 8 * w + 8):
                if flags[j]:
                    ci[n] = i
                    cj[n] = j
                    n += 1
    return ci[:n], cj[:n]


@numba.njit(cache=True, nogil=True)
def _above_all(val, plane, i, j):
    for di in range(-1, 2):
        for dj in range(-1, 2):
            if not val > plane[i + di, j + dj]:
                return False
    return True


@numba.njit(cache=True, nogil=True)
def _outer_layer(phased, rows, cols, size, step, edge_rows, edge_cols, w, ci, cj, keep):
    # An outer layer of the octave (the first or the last), needed only around the candidates
    # that are still kept: worked out cell by cell when they are few, densely when they are many
    # (one cell alone costs about as much as 30 in the vectorised loop). Either way the cells
    # are the same numbers. Returns the cells around each candidate as an (n, 3, 3) array
    # (zeros for candidates no longer kept).
    n = len(ci)
    n_keep = 0
    for c in range(n):
        n_keep += keep[c]
    cells = np.zeros((n, 3, 3), np.float32)
    n_samples = max(1, (rows // step) * (cols // step))
    if 9 * 32 * n_keep > n_samples:
        plane = np.empty((rows // step, cols // step), np.float32)
        # an empty local array, not the global _NO_TILES: numba freezes a global array as a
        # read-only constant, which would compile _layer_det a second time (for read-only)
        _layer_det(phased, rows, cols, size, step, edge_rows, edge_cols, w,
                   np.zeros((0, 0), np.uint8), plane)
        for c in range(n):
            if keep[c]:
                for di in range(3):
                    for dj in range(3):
                        cells[c, di, dj] = plane[ci[c] + di - 1, cj[c] + dj - 1]
        return cells
    ph = edge_cols % step
    sh = edge_cols // step
    for c in range(n):
        if keep[c]:
            for di in range(3):
                for dj in range(3):
                    cells[c, di, dj] = _det_at(phased, rows, cols, size, step, edge_rows, ph, sh,
                                               w, ci[c] + di - 1, cj[c] + dj - 1)
    return cells


@numba.njit(cache=True, nogil=True)
def _stored_det(dets, k, r, c, phased, rows, cols, sizes, step, mid_geo):
    # Cell (r, c) of stored middle layer k (layer k + 1 of the octave); a QUIET cell is worked
    # out, for the interpolation, which needs the real numbers around a keypoint.
    val = dets[k, r, c]
    if val != QUIET:
        return val
    mid_rows, mid_cols, mid_w = mid_geo
    return _det_at(phased, rows, cols, sizes[k + 1], step, mid_rows[k], mid_cols[k] % step,
                   mid_cols[k] // step, mid_w[k], r, c)


@numba.njit(cache=True, nogil=True)
def _find_maxima(dets, quiet, phased, sizes, step, octave, rows, cols, threshold, geo, mid_geo,
                 found, n_found):
    # surf.cpp findMaximaInLayer over the middle layers of one octave. ``dets`` holds the
    # middle layers 1 .. n_mid; layers 0 and n_mid + 1 are only read around candidates (see
    # _outer_layer; ``geo`` = edge rows, edge columns and weights of both, see _layer_geometry;
    # ``mid_geo`` those of the middle layers, stacked, for their QUIET cells; ``quiet`` their
    # quiet tiles, or an empty array).
    # ``found`` is a growing table (see _X ... _TOP); returns it and the number of rows used.
    n9 = np.empty((3, 3, 3), np.float64)
    n_mid = dets.shape[0]
    lo_rows, lo_cols, lo_w, hi_rows, hi_cols, hi_w = geo
    for layer in range(1, n_mid + 1):
        size = sizes[layer]
        # Samples need a full 3x3x3 neighbourhood in the (larger) layer above.
        margin = (sizes[layer + 1] // 2) // step + 1
        ds = size - sizes[layer - 1]
        here = dets[layer - 1]
        ci, cj = _candidates(here, margin, threshold,
                             quiet[layer - 1] if len(quiet) else np.zeros((0, 0), np.uint8))
        n = len(ci)
        keep = np.ones(n, np.bool_)
        # The stored neighbour layers first: they are cheap to read.
        for c in range(n):
            val = here[ci[c], cj[c]]
            if layer > 1 and not _above_all(val, dets[layer - 2], ci[c], cj[c]):
                keep[c] = False
            elif layer < n_mid and not _above_all(val, dets[layer], ci[c], cj[c]):
                keep[c] = False
        below = np.empty((0, 3, 3), np.float32)
        above = np.empty((0, 3, 3), np.float32)
        if layer == 1:
            below = _outer_layer(phased, rows, cols, sizes[0], step, lo_rows, lo_cols, lo_w,
                                 ci, cj, keep)
            for c in range(n):
                if keep[c] and not _above_all(here[ci[c], cj[c]], below[c], 1, 1):
                    keep[c] = False
        if layer == n_mid:
            above = _outer_layer(phased, rows, cols, sizes[n_mid + 1], step, hi_rows, hi_cols,
                                 hi_w, ci, cj, keep)
            for c in range(n):
                if keep[c] and not _above_all(here[ci[c], cj[c]], above[c], 1, 1):
                    keep[c] = False
        for c in range(n):
            if not keep[c]:
                continue
            i, j = ci[c], cj[c]
            val = here[i, j]
            for di in range(3):
                for dj in range(3):
                    n9[0, di, dj] = below[c, di, dj] if layer == 1 else dets[layer - 2][
                        i + di - 1, j + dj - 1]
                    n9[1, di, dj] = here[i + di - 1, j + dj - 1]
                    n9[2, di, dj] = above[c, di, dj] if layer == n_mid else dets[layer][
                        i + di - 1, j + dj - 1]
            # QUIET cells next to the keypoint: the interpolation needs their real numbers
            for s in range(3):
                for di in range(3):
                    for dj in range(3):
                        if n9[s, di, dj] == QUIET:
                            n9[s, di, dj] = _stored_det(dets, layer - 2 + s, i + di - 1,
                                                        j + dj - 1, phased, rows, cols, sizes,
                                                        step, mid_geo)
            ox, oy, os = _interpolate(n9)
            # OpenCV drops points whose offset leaves the neighbourhood (or is exactly 0).
            if (ox == 0.0 and oy == 0.0 and os == 0.0) or (
                    abs(ox) > 1.0 or abs(oy) > 1.0 or abs(os) > 1.0):
                continue
            # Top-left pixel of the filter; integer division kept as in surf.cpp.
            top = step * (i - (size // 2) // step)
            left = step * (j - (size // 2) // step)
            if n_found == found.shape[0]:
                grown = np.empty((2 * found.shape[0], found.shape[1]), found.dtype)
                _copy_rows(found, grown, n_found)
                found = grown
            out = found[n_found]
            out[_X] = np.float32(left + (size - 1) * 0.5) + np.float32(ox * step)
            out[_Y] = np.float32(top + (size - 1) * 0.5) + np.float32(oy * step)
            out[_SIZE] = np.rint(np.float32(size) + np.float32(os * ds))
            out[_RESPONSE] = val
            out[_OCTAVE] = octave
            out[_LAYER_SIZE] = size
            out[_LEFT] = left
            out[_TOP] = top
            n_found += 1
    return found, n_found


def hessian_layer(gray: np.ndarray, /, *, size: int, step: int = 1) -> np.ndarray:
    """det(H) of one layer, laid out as surf.cpp's ``dets`` matrix.

    Parameters
    ----------
    gray : (H, W) uint8 array
    size : int
        Filter side in pixels (9, 15, 21, ... at octave 0).
    step : int
        Sampling step in pixels (``1 << octave``).

    Returns
    -------
    (H // step, W // step) float32 array
        ``det[i + m, j + m]`` with ``m = (size // 2) // step`` is the response of the filter
        whose top-left pixel is ``(row, col) = (i * step, j * step)``; cells whose filter would
        leave the image are 0.
    """
    gray = check_gray(gray, "gray")
    phased = _phased_integral(_integral(gray), int(step))
    return _octave_dets(phased, gray.shape, [int(size)], int(step))[0]


@functools.lru_cache(maxsize=64)
def _mid_geometry(sizes: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # _layer_geometry of each middle layer, stacked (for _find_maxima)
    geo = [_layer_geometry(size) for size in sizes]
    stacked = tuple(np.stack([g[k] for g in geo]) for k in range(3))
    for a in stacked:
        a.flags.writeable = False
    return stacked


def fast_hessian(gray, /, *, hessian_threshold: float = 400.0, n_octaves: int = 4,
                 n_octave_layers: int = 3, mask=None, skip_quiet: bool = True) -> Keypoints:
    """SURF keypoints (fast-Hessian detector) of a grey image, as OpenCV's ``SURF::detect``.

    Parameters
    ----------
    gray : (H, W) uint8 array
        Grey image. The Hessian is computed on all of it, masked pixels included.
    hessian_threshold : float
        A keypoint's det(H) must exceed this; same meaning and units as OpenCV's
        ``hessianThreshold`` (grey levels squared, box responses normalised by area).
    n_octaves : int
        Octaves; octave ``o`` samples every ``1 << o`` pixels with filters ``(9 + 6 l) << o``.
    n_octave_layers : int
        Layers per octave searched for maxima; two more are computed to bound them.
    mask : (H, W) array or None
        Non-zero = valid pixel. Keypoints whose support (see Notes) holds an invalid pixel are
        dropped, so the mask outline creates no keypoints (icemap's choice).
    skip_quiet : bool
        Skip the cells whose grey range proves det(H) below the threshold (``_quiet_tiles``).
        The keypoints are the same either way; ``False`` is for tests and benchmarks.

    Returns
    -------
    Keypoints
        ``xy`` interpolated centres (x, y), ``size`` OpenCV's ``KeyPoint.size`` (the
        interpolated filter side, px), ``response`` det(H) at the sample. Ordered as OpenCV
        sorts them: response, then size, descending; ties by octave descending, y descending,
        x ascending.

    Notes
    -----
    The support of a keypoint is the smallest pixel rectangle holding both the box filter
    that gave its response and the square of side ``size`` centred on ``xy``.

    Examples
    --------
    >>> import numpy as np
    >>> yy, xx = np.mgrid[:64, :64]
    >>> blob = 60 + 150 * np.exp(-((xx - 32) ** 2 + (yy - 30) ** 2) / (2 * 3.0 ** 2))
    >>> kps = fast_hessian(blob.astype(np.uint8), n_octaves=1)
    >>> [round(float(v)) for v in kps.xy[0]]
    [32, 30]
    """
    gray = check_gray(gray, "gray")
    valid = check_mask(mask, gray.shape)
    if not hessian_threshold >= 0:
        raise ConfigError(f"hessian_threshold must be >= 0, got {hessian_threshold}")
    for name, value in (("n_octaves", n_octaves), ("n_octave_layers", n_octave_layers)):
        if int(value) != value or value < 1:
            raise ConfigError(f"{name} must be an integer >= 1, got {value}")

    rows, cols = gray.shape
    integral = _integral(gray)
    # OpenCV compares float responses with the threshold cast to float.
    threshold = np.float32(hessian_threshold)
    found = np.empty((256, _N_COLS), np.float64)
    n_found = 0
    blocks = _block_ranges(gray) if skip_quiet else None
    for octave, sizes in enumerate(layer_sizes(int(n_octaves), int(n_octave_layers))):
        step = 1 << octave
        if sizes[2] > min(rows, cols):
            # Not even the first middle layer has a neighbourhood above it, here or higher up.
            break
        phased = integral[None] if octave == 0 else _halved_phases(phased)
        # Only the middle layers are needed everywhere (and not in quiet tiles); the outer two
        # only around candidates.
        quiet = _NO_LAYER_TILES
        if blocks is not None:
            # A larger filter's tile holds a smaller one's pixels: when the first middle layer
            # has no quiet tile, no later layer or octave has one either (or hardly).
            first = _quiet_tiles(*blocks, rows, cols, step, int(sizes[1]), threshold)
            if first.any():
                quiet = np.stack([first] + [_quiet_tiles(*blocks, rows, cols, step, int(size),
                                                         threshold) for size in sizes[2:-1]])
            else:
                blocks = None
        dets = _octave_dets(phased, gray.shape, sizes[1:-1], step, quiet)
        geo = _layer_geometry(int(sizes[0])) + _layer_geometry(int(sizes[-1]))
        mid_geo = _mid_geometry(tuple(int(v) for v in sizes[1:-1]))
        found, n_found = _find_maxima(dets, quiet, phased, sizes, step, octave, rows, cols,
                                      threshold, geo, mid_geo, found, n_found)
    found = found[:n_found]
    if valid is not None and n_found:
        found = found[_support_is_valid(found, valid)]
    if not len(found):
        return Keypoints.empty()
    order = np.lexsort((found[:, _X], -found[:, _Y], -found[:, _OCTAVE], -found[:, _SIZE],
                        -found[:, _RESPONSE]))
    found = found[order]
    return Keypoints(found[:, [_X, _Y]].astype(np.float32), found[:, _SIZE].astype(np.float32),
                     found[:, _RESPONSE].astype(np.float32))


def _support_is_valid(found: np.ndarray, valid: np.ndarray) -> np.ndarray:
    # One box sum per keypoint on the integral image of the invalid pixels.
    rows, cols = valid.shape
    invalid = cv2.integral((valid == 0).astype(np.uint8), sdepth=cv2.CV_32S)
    half = (found[:, _SIZE] - 1) / 2
    filt_x0 = found[:, _LEFT]
    filt_y0 = found[:, _TOP]
    x0 = np.minimum(np.floor(found[:, _X] - half), filt_x0)
    y0 = np.minimum(np.floor(found[:, _Y] - half), filt_y0)
    x1 = np.maximum(np.ceil(found[:, _X] + half) + 1, filt_x0 + found[:, _LAYER_SIZE])
    y1 = np.maximum(np.ceil(found[:, _Y] + half) + 1, filt_y0 + found[:, _LAYER_SIZE])
    x0, x1 = (np.clip(v, 0, cols).astype(np.int64) for v in (x0, x1))
    y0, y1 = (np.clip(v, 0, rows).astype(np.int64) for v in (y0, y1))
    bad = invalid[y1, x1] - invalid[y0, x1] - invalid[y1, x0] + invalid[y0, x0]
    return bad == 0
