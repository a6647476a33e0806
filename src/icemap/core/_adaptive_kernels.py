"""Numba kernel of the ``adaptive`` method: each grid cell's novelty against the background
modes, by table look-up (the tables are built once per model in
:mod:`icemap.core.adaptive_model`)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, inline="always")
def _texture_distance(t, centre, below, above):
    # The spreads below and above the centre differ: log gradient energy (and lightness) is
    # skewed.
    d = t - centre
    return d / above if d > 0.0 else -d / below


@numba.njit(cache=True, nogil=True, inline="always")
def _colour_distance(cue, lightness, m, ql, qa, qb, lab_lut, ab_lut, light):
    # cue 1: the colour was clipped, L* alone; 2: the lighting was not fully corrected, a* and
    # b* alone; 0: the full colour (L* alone for dark cells: the table says so).
    if cue == 1:
        return _texture_distance(lightness, light[m, 0], light[m, 1], light[m, 2])
    if cue == 2:
        return ab_lut[m, qa, qb]
    return lab_lut[m, ql, qa, qb]


@numba.njit(cache=True, nogil=True)
def cell_novelty(lab, tex, valid, cues, allowed, lab_lut, ab_lut, tex_centre, tex_below,
                 tex_above, light, mode_kind, ref_kind, min_lightness, step, ab_min, out):
    """Fill ``out`` (7, N) float32 for N cells (flattened grid) of CIELAB ``lab`` (N, 3) and
    texture ``tex`` (N,); the tables are indexed by CIELAB quantised to ``step``. ``allowed``
    (N,) int64 has bit k set when scene kind k is around the cell; ``cues`` (N,) int8 says
    what of a cell's colour is known: 0 all of it, 1 its lightness alone (its colour was lost
    to clipping; judged against each mode's ``light``, (M, 3): centre, spread below, spread
    above), 2 its chroma alone (the flat field was capped there: the lamp's fall-off is not
    fully corrected, so the cell is darker than its background by an unknown amount). Rows:

    0 novelty: min over the modes of the allowed kinds of max(colour, texture distance)
    1 that best mode's index
    2 its colour distance (CIELAB; L* only for dark and clipped cells, a*, b* only for cues 2)
    3 its chroma distance (a*, b*; 0 for dark and clipped cells, which have no colour)
    4 its texture distance
    5 chroma distance to the reference kind's nearest mode (NaN for dark and clipped cells)
    6 novelty for every kind: min over all modes of max(colour, texture distance)
    Invalid cells get 0 (row 5: NaN).
    """
    n = lab.shape[0]
    n_modes = tex_centre.shape[0]
    n_l, n_ab = lab_lut.shape[1], lab_lut.shape[2]
    for i in range(n):
        if not valid[i]:
            for r in range(7):
                out[r, i] = 0.0
            out[5, i] = np.nan
            continue
        ql = min(max(int(lab[i, 0] / step), 0), n_l - 1)
        qa = min(max(int((lab[i, 1] - ab_min) / step), 0), n_ab - 1)
        qb = min(max(int((lab[i, 2] - ab_min) / step), 0), n_ab - 1)
        cue = cues[i]
        dark = lab[i, 0] < min_lightness
        if dark and cue == 2:
            cue = 0  # too dark to have a colour: its lightness is all there is
        dark = dark or cue == 1
        own = np.inf
        own_m = -1
        every = np.inf
        dref = np.inf
        for m in range(n_modes):
            dt = _texture_distance(tex[i], tex_centre[m], tex_below[m], tex_above[m])
            dc = _colour_distance(cue, lab[i, 0], m, ql, qa, qb, lab_lut, ab_lut, light)
            d = dc if dc > dt else dt
            if d < every:
                every = d
            if (allowed[i] >> mode_kind[m]) & 1 and d < own:
                own = d
                own_m = m
            if mode_kind[m] == ref_kind:
                dab = ab_lut[m, qa, qb]
                if dab < dref:
                    dref = dab
        out[0, i] = own
        out[1, i] = own_m
        out[2, i] = _colour_distance(cue, lab[i, 0], own_m, ql, qa, qb, lab_lut, ab_lut, light)
        out[3, i] = 0.0 if dark else ab_lut[own_m, qa, qb]
        out[4, i] = _texture_distance(tex[i], tex_centre[own_m], tex_below[own_m],
                                      tex_above[own_m])
        out[5, i] = np.nan if dark else dref
        out[6, i] = every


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
    """Row 7 of ``out`` (see :func:`cell_novelty`): each valid cell's shading ``shade`` (N,)
    float32 beyond its best mode's (row 1) centre, in that mode's spread above it
    (``mode_shading`` (M, 2)), 0 elsewhere; row 0 takes the larger of the two. In float64, as
    NumPy computes it."""
    for i in range(shade.shape[0]):
        value = 0.0
        if valid[i]:
            m = max(int(out[1, i]), 0)
            d = np.float64(shade[i]) - mode_shading[m, 0]
            value = (d if d > 0.0 else 0.0) / mode_shading[m, 1]
        out[7, i] = np.float32(value)
        if out[7, i] > out[0, i]:
            out[0, i] = out[7, i]
