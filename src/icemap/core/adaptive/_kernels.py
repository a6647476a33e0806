"""Numba kernels of the ``adaptive`` method: each grid cell's novelty against the background
modes, by table look-up (the tables are built once per model in :mod:`._model`), and the
passes over a frame's grid and pixels that the model, the scoring and the region rules share."""

from __future__ import annotations

import numba
import numpy as np

# The rows of the novelty array, (N_ROWS, N) float32 for the N cells of a frame's grid
# (flattened), that the kernels fill and the region rules read.
ROW_NOVELTY = 0  # the best mode's distance: the largest of its colour, texture, shading, line
ROW_MODE = 1     # that best mode's index
ROW_COLOUR = 2   # its colour distance (CIELAB)
ROW_CHROMA = 3   # its chroma distance (a*, b*)
ROW_TEXTURE = 4  # its texture distance
ROW_SHADING = 5  # shading steeper than the mode's (shading_novelty)
ROW_LINE = 6     # thin-line contrast beyond the mode's (line_novelty)
N_ROWS = 7


@numba.njit(cache=True, nogil=True)
def cell_novelty(lab, tex, valid, cues, allowed, lab_lut, ab_lut, tex_centre, tex_below,
                 tex_above, light, mode_kind, min_lightness, step, ab_min, out):
    """Fill rows 0-4 of ``out`` (N_ROWS, N) float32 for N cells (flattened grid) of CIELAB
    ``lab`` (N, 3) and texture ``tex`` (N,); the tables are indexed by CIELAB quantised to
    ``step``. ``allowed`` (N,) int64 has bit k set when scene kind k is around the cell;
    ``cues`` (N,) int8 says what of a cell's colour is known: 0 all of it, 1 its lightness
    alone (its colour was lost to clipping; judged against each mode's ``light``, (M, 3):
    centre, spread below, spread above), 2 its chroma alone (the flat field was capped there:
    the lamp's fall-off is not fully corrected, so the cell is darker than its background by
    an unknown amount). Rows:

    ROW_NOVELTY: min over the modes of the allowed kinds of max(colour, texture distance)
    ROW_MODE: that best mode's index
    ROW_COLOUR: its colour distance (CIELAB; L* only for dark and clipped cells, a*, b* only
    for cues 2)
    ROW_CHROMA: its chroma distance (a*, b*; 0 for dark and clipped cells: no colour)
    ROW_TEXTURE: its texture distance
    Invalid cells get 0. (ROW_SHADING is :func:`shading_novelty`'s; ROW_LINE, thin lines,
    :func:`line_novelty`'s.) A cell with no mode of an allowed kind (never: the frame's kind
    is always allowed) gets novelty inf and the last mode's distances.
    """
    n = lab.shape[0]
    n_modes = tex_centre.shape[0]
    n_l, n_ab = lab_lut.shape[1], lab_lut.shape[2]
    for i in range(n):
        if not valid[i]:
            for r in range(ROW_SHADING):  # rows 0-4
                out[r, i] = 0.0
            continue
        lightness = lab[i, 0]
        ql = min(max(int(lightness / step), 0), n_l - 1)
        qa = min(max(int((lab[i, 1] - ab_min) / step), 0), n_ab - 1)
        qb = min(max(int((lab[i, 2] - ab_min) / step), 0), n_ab - 1)
        cue = np.int64(cues[i])
        dark = lightness < min_lightness
        if dark and cue == 2:
            cue = 0  # too dark to have a colour: its lightness is all there is
        dark = dark or cue == 1
        t = tex[i]
        kinds = allowed[i]
        own = np.inf
        own_m = n_modes - 1
        own_dc = 0.0
        own_dt = 0.0
        for m in range(n_modes):
            if not (kinds >> mode_kind[m]) & 1:
                continue
            # The spreads below and above the centre differ: log gradient energy (and
            # lightness) is skewed.
            dt = t - tex_centre[m]
            dt = dt / tex_above[m] if dt > 0.0 else -dt / tex_below[m]
            # cue 1: the colour was clipped, L* alone; 2: the lighting was not fully
            # corrected, a* and b* alone; 0: the full colour (L* alone for dark cells: the
            # table says so).
            if cue == 1:
                dc = lightness - light[m, 0]
                dc = dc / light[m, 2] if dc > 0.0 else -dc / light[m, 1]
            elif cue == 2:
                dc = np.float64(ab_lut[m, qa, qb])
            else:
                dc = np.float64(lab_lut[m, ql, qa, qb])
            d = dc if dc > dt else dt
            if d < own:
                own = d
                own_m = m
                own_dc = dc
                own_dt = dt
        if own == np.inf:  # no allowed mode: the last mode's distances (as its index)
            dt = t - tex_centre[own_m]
            own_dt = dt / tex_above[own_m] if dt > 0.0 else -dt / tex_below[own_m]
            if cue == 1:
                dc = lightness - light[own_m, 0]
                own_dc = dc / light[own_m, 2] if dc > 0.0 else -dc / light[own_m, 1]
            elif cue == 2:
                own_dc = np.float64(ab_lut[own_m, qa, qb])
            else:
                own_dc = np.float64(lab_lut[own_m, ql, qa, qb])
            own_m = -1
        out[ROW_NOVELTY, i] = own
        out[ROW_MODE, i] = own_m
        out[ROW_COLOUR, i] = own_dc
        out[ROW_CHROMA, i] = 0.0 if dark else ab_lut[own_m if own_m >= 0 else n_modes - 1, qa,
                                                     qb]
        out[ROW_TEXTURE, i] = own_dt


@numba.njit(cache=True, nogil=True)
def label_stats(labels, n):
    """(n, 5) int32: each label's bounding box and cell count as OpenCV's
    ``connectedComponentsWithStats`` gives them (left, top, width, height, area), for
    ``labels`` (h, w) int32 in 0..n-1; a label with no cells gets zeros. One pass over the grid
    (OpenCV's own statistics cost several times its labelling)."""
    h, w = labels.shape
    left = np.full(n, w, np.int32)
    top = np.full(n, h, np.int32)
    right = np.full(n, -1, np.int32)
    bottom = np.full(n, -1, np.int32)
    stats = np.zeros((n, 5), np.int32)
    for y in range(h):
        for x in range(w):
            k = labels[y, x]
            stats[k, 4] += 1
            if x < left[k]:
                left[k] = x
            if x > right[k]:
                right[k] = x
            if y < top[k]:
                top[k] = y
            bottom[k] = y
    for k in range(n):
        if stats[k, 4] > 0:
            stats[k, 0], stats[k, 1] = left[k], top[k]
            stats[k, 2], stats[k, 3] = right[k] - left[k] + 1, bottom[k] - top[k] + 1
    return stats


@numba.njit(cache=True, nogil=True)
def regions_with_core(core_labels, n_cores, labels, n, min_cells):
    """(n,) bool: which regions of ``labels`` (0..n-1) hold a core of ``core_labels``
    (0..n_cores-1, 0 = none) of more than ``min_cells`` cells."""
    h, w = labels.shape
    area = np.zeros(n_cores, np.int64)
    for y in range(h):
        for x in range(w):
            area[core_labels[y, x]] += 1
    cored = np.zeros(n, np.bool_)
    for y in range(h):
        for x in range(w):
            j = core_labels[y, x]
            if j > 0 and area[j] > min_cells:
                cored[labels[y, x]] = True
    return cored


@numba.njit(cache=True, nogil=True)
def shading_novelty(shade, valid, mode_shading, out):
    """ROW_SHADING of ``out`` (see :func:`cell_novelty`): each valid cell's shading ``shade``
    (N,) float32 beyond its best mode's (ROW_MODE) centre, in that mode's spread above it
    (``mode_shading`` (M, 2)), 0 elsewhere; ROW_NOVELTY takes the larger of the two. In
    float64, as NumPy computes it."""
    for i in range(shade.shape[0]):
        value = 0.0
        if valid[i]:
            m = max(int(out[ROW_MODE, i]), 0)
            d = np.float64(shade[i]) - mode_shading[m, 0]
            value = (d if d > 0.0 else 0.0) / mode_shading[m, 1]
        out[ROW_SHADING, i] = np.float32(value)
        if out[ROW_SHADING, i] > out[ROW_NOVELTY, i]:
            out[ROW_NOVELTY, i] = out[ROW_SHADING, i]


@numba.njit(cache=True, nogil=True)
def line_novelty(line, valid, mode_line, out):
    """ROW_LINE of ``out`` (see :func:`cell_novelty`): each valid cell's thin-line contrast
    ``line`` (N,) float32, absolute, beyond its best mode's (ROW_MODE) centre, in that mode's
    spread above it (``mode_line`` (M, 2)), 0 elsewhere; ROW_NOVELTY takes the larger. In
    float64, as NumPy computes it."""
    for i in range(line.shape[0]):
        value = 0.0
        if valid[i]:
            m = max(int(out[ROW_MODE, i]), 0)
            d = (np.float64(abs(line[i])) - mode_line[m, 0]) / mode_line[m, 1]
            value = d if d > 0.0 or np.isnan(d) else 0.0
        out[ROW_LINE, i] = np.float32(value)
        if out[ROW_LINE, i] > out[ROW_NOVELTY, i]:
            out[ROW_NOVELTY, i] = out[ROW_LINE, i]


@numba.njit(cache=True, nogil=True)
def near_chroma(lab, valid, labels, min_lightness, y0, y1, x0, x1, centre, icov, r2):
    """(valid, cells, near, unsure), counted over every other cell each way of the grid
    (``lab`` (h, w, 3) float32 CIELAB, ``valid`` (h, w) bool, ``labels`` (h, w) int32): the
    valid cells; those of them outside every region (label 0) and the box [y0, y1) x [x0, x1)
    with a colour (L* >= ``min_lightness``); and how many of those lie within a squared
    Mahalanobis distance ``r2`` of ``centre`` (2,) float32 in a*, b* under ``icov`` (2, 2)
    float64: ``einsum("ni,ij,nj->n", diff, icov, diff) < r2`` with ``diff = ab - centre`` in
    float32. A cell whose distance here is so near ``r2`` that rounding (any order of the four
    products' sums) could put it on the other side is ``unsure``, and not counted as near: the
    caller settles those with NumPy."""
    h, w = labels.shape
    n_valid = 0
    cells = 0
    near = 0
    unsure = 0
    for y in range(0, h, 2):
        for x in range(0, w, 2):
            if not valid[y, x]:
                continue
            n_valid += 1
            if labels[y, x] != 0 or lab[y, x, 0] < min_lightness or (
                    y0 <= y < y1 and x0 <= x < x1):
                continue
            cells += 1
            da = np.float64(lab[y, x, 1] - centre[0])  # float32 difference, as NumPy's
            db = np.float64(lab[y, x, 2] - centre[1])
            t00 = da * icov[0, 0] * da
            t01 = da * icov[0, 1] * db
            t10 = db * icov[1, 0] * da
            t11 = db * icov[1, 1] * db
            d2 = t00 + t01 + t10 + t11
            # Each product and sum rounds by at most 2**-53 of its size: 8 roundings of
            # terms no larger than the sum of their magnitudes, far inside this margin.
            margin = 1e-12 * (abs(t00) + abs(t01) + abs(t10) + abs(t11)) + 1e-300
            if abs(d2 - r2) <= margin:
                unsure += 1
            elif d2 < r2:
                near += 1
    return n_valid, cells, near, unsure


@numba.njit(cache=True, nogil=True)
def area_down(img, k, channels):
    """``cv2.resize(img, (w // k, h // k), interpolation=cv2.INTER_AREA)`` for a uint8 image
    whose sides are multiples of ``k`` (3..16), given as (h, w * channels): the mean of each
    k x k block, as OpenCV's integer-scale path computes it (the block's integer sum times
    the float32 1 / k², rounded half to even). Rows are summed first, then the blocks across
    them; the sums are scaled in a pass of their own (twice as fast as in the same loop)."""
    h, wc = img.shape
    out_h, out_w = h // k, wc // (k * channels)
    row = np.empty(wc, np.uint16)
    sums = np.empty((out_h, out_w * channels), np.uint16)
    for by in range(out_h):
        y0 = by * k
        for x in range(wc):
            row[x] = img[y0, x]
        for dy in range(1, k):
            line = img[y0 + dy]
            for x in range(wc):
                row[x] += line[x]
        for bx in range(out_w):
            base = bx * k * channels
            for c in range(channels):
                total = 0
                for dx in range(k):
                    total += row[base + dx * channels + c]
                sums[by, bx * channels + c] = total
    scale = np.float32(1.0) / np.float32(k * k)
    out = np.empty(sums.shape, np.uint8)
    for i in range(out_h):
        for j in range(out_w * channels):
            out[i, j] = np.uint8(np.rint(np.float32(sums[i, j]) * scale))
    return out


# area_down with its factor and channels known when it is compiled, so that the loops over a
# block are unrolled (2-4x faster): common frame sizes against the default grid of 320 cells -
# 1080p (the frame by 6, its grey plane by 3), 900p (5), 720p (4), 2160p (12 and 6).
@numba.njit(cache=True, nogil=True)
def area_down_3x1(img):
    return area_down(img, 3, 1)


@numba.njit(cache=True, nogil=True)
def area_down_6x1(img):
    return area_down(img, 6, 1)


@numba.njit(cache=True, nogil=True)
def area_down_4x3(img):
    return area_down(img, 4, 3)


@numba.njit(cache=True, nogil=True)
def area_down_5x3(img):
    return area_down(img, 5, 3)


@numba.njit(cache=True, nogil=True)
def area_down_6x3(img):
    return area_down(img, 6, 3)


@numba.njit(cache=True, nogil=True)
def area_down_12x3(img):
    return area_down(img, 12, 3)


AREA_DOWN = {(3, 1): area_down_3x1, (6, 1): area_down_6x1, (4, 3): area_down_4x3,
             (5, 3): area_down_5x3, (6, 3): area_down_6x3, (12, 3): area_down_12x3}


@numba.njit(cache=True, nogil=True)
def line_contrast(light, cells, along, flank, out):
    """For the cells ``cells`` (C,) int64 (flattened indices into ``light`` (gh, gw) float32),
    ``out`` (C,) float32 = the contrast (L*, darker < 0) of the strongest thin line through the
    cell, over the directions k of ``along`` (K, T, 2) int64 (row, column offsets of one half's
    T cells) and ``flank`` (K, 2) int64 (offset to the parallel rows on either side): for each
    half, the mean over its cells of the cell minus the mean of its two flank cells; for the
    cell itself, the same. Where both halves and the cell agree in sign, the weakest of the
    three; 0 where no direction has them agree or every direction would leave the grid."""
    gh, gw = light.shape
    n_dir, n_along = along.shape[0], along.shape[1]
    reach = np.zeros((n_dir, 2), np.int64)  # how far each direction reads, rows and columns
    for k in range(n_dir):
        for t in range(n_along):
            reach[k, 0] = max(reach[k, 0], abs(along[k, t, 0]) + abs(flank[k, 0]))
            reach[k, 1] = max(reach[k, 1], abs(along[k, t, 1]) + abs(flank[k, 1]))
    for c in range(cells.shape[0]):
        i = cells[c] // gw
        j = cells[c] % gw
        best = 0.0
        for k in range(n_dir):
            if (i < reach[k, 0] or i >= gh - reach[k, 0] or j < reach[k, 1]
                    or j >= gw - reach[k, 1]):
                continue
            fy, fx = flank[k, 0], flank[k, 1]
            own = np.float64(light[i, j]) - 0.5 * (np.float64(light[i + fy, j + fx])
                                                   + np.float64(light[i - fy, j - fx]))
            a = 0.0
            b = 0.0
            for t in range(n_along):
                y, x = i + along[k, t, 0], j + along[k, t, 1]
                a += np.float64(light[y, x]) - 0.5 * (np.float64(light[y + fy, x + fx])
                                                      + np.float64(light[y - fy, x - fx]))
                y, x = i - along[k, t, 0], j - along[k, t, 1]
                b += np.float64(light[y, x]) - 0.5 * (np.float64(light[y + fy, x + fx])
                                                      + np.float64(light[y - fy, x - fx]))
            a /= n_along
            b /= n_along
            if a * b > 0.0 and a * own > 0.0:
                weakest = min(abs(a), abs(b), abs(own))
                if weakest > abs(best):
                    best = weakest if a > 0.0 else -weakest
        out[c] = np.float32(best)


@numba.njit(cache=True, nogil=True)
def gradient_energy_down(fine):
    """Gradient energy of a uint8 image ``fine`` (h, w), both even and above 2, averaged over
    2 x 2 blocks: (h / 2, w / 2) float32. The energy of a pixel is gx² + gy² of OpenCV's 3 x 3
    Sobel filters (``cv2.Sobel(fine, cv2.CV_32F, ...)``), the frame's edge rows and columns
    taking their inner neighbours' (where the filters would reach past the edge), and the
    blocks' means are ``cv2.resize(..., interpolation=cv2.INTER_AREA)``'s. Every value is a
    whole number below 2**24 (a quarter of one, for the means), so float32 holds each exactly
    whatever the order of the sums."""
    h, w = fine.shape
    out = np.empty((h // 2, w // 2), np.float32)
    energy = np.empty(w, np.int32)
    blocks = np.empty(w // 2, np.int32)
    for by in range(h // 2):
        blocks[:] = 0
        for dy in range(2):
            y = min(max(2 * by + dy, 1), h - 2)
            up, mid, down = fine[y - 1], fine[y], fine[y + 1]
            for x in range(1, w - 1):
                a = np.int32(up[x - 1])
                c = np.int32(up[x + 1])
                g = np.int32(down[x - 1])
                j = np.int32(down[x + 1])
                gx = (c + 2 * np.int32(mid[x + 1]) + j) - (a + 2 * np.int32(mid[x - 1]) + g)
                gy = (g + 2 * np.int32(down[x]) + j) - (a + 2 * np.int32(up[x]) + c)
                energy[x] = gx * gx + gy * gy
            energy[0] = energy[1]
            energy[w - 1] = energy[w - 2]
            for bx in range(w // 2):
                blocks[bx] += energy[2 * bx] + energy[2 * bx + 1]
        for bx in range(w // 2):
            out[by, bx] = np.float32(blocks[bx]) * np.float32(0.25)
    return out


def warm_up_kernels() -> None:
    """Compile (or load from the cache) the kernels that a frame does not always reach: the
    region kernels run only on frames with novel regions, the averaging down only on frames a
    whole multiple of the grid (3 or more), the gradient energy only on frames at least twice
    the grid. Called directly, so that they are ready whatever the frame shows."""
    labels = np.zeros((2, 2), np.int32)
    label_stats(labels, 1)
    regions_with_core(labels, 1, labels, 1, np.float64(0.0))
    near_chroma(np.zeros((2, 2, 3), np.float32), np.ones((2, 2), bool), labels, 0.0, 0, 0, 0, 0,
                np.zeros(2, np.float32), np.eye(2), 1.0)
    area_down(np.zeros((3, 9), np.uint8), 3, 3)
    for (k, channels), kernel in AREA_DOWN.items():
        kernel(np.zeros((k, k * channels), np.uint8))
    gradient_energy_down(np.zeros((4, 4), np.uint8))
