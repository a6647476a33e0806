"""Numba kernel of the ``adaptive`` method: each grid cell's novelty against every background
mode, by table look-up (the tables are built once per model in :mod:`icemap.core.adaptive`)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def cell_novelty(lab, tex, valid, lab_lut, ab_lut, tex_centre, tex_sigma, mode_kind,
                 frame_kind, ref_kind, min_lightness, step, ab_min, out):
    """Fill ``out`` (7, N) float32 for N cells (flattened grid) of CIELAB ``lab`` (N, 3) and
    texture ``tex`` (N,); the tables are indexed by CIELAB quantised to ``step``. Rows:

    0 novelty: min over modes of max(colour distance, texture distance); 0 for invalid cells
    1 the best mode's index
    2 its colour distance (CIELAB; L* only for dark cells: the table says so)
    3 its chroma distance (a*, b*; 0 for dark cells, which have no colour)
    4 its texture distance (one-sided: only more texture than the mode's is novel; smoother
      than the background is either another kind of background or shows in colour)
    5 chroma distance to the reference kind's nearest mode (NaN for dark or invalid cells)
    6 texture distance to the frame kind's nearest mode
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
        dark = lab[i, 0] < min_lightness
        best = np.inf
        best_m = 0
        dref = np.inf
        dtk = np.inf
        for m in range(n_modes):
            dt = max(tex[i] - tex_centre[m], 0.0) / tex_sigma[m]
            dc = lab_lut[m, ql, qa, qb]
            d = dc if dc > dt else dt
            if d < best:
                best = d
                best_m = m
            if mode_kind[m] == ref_kind:
                dab = ab_lut[m, qa, qb]
                if dab < dref:
                    dref = dab
            if mode_kind[m] == frame_kind and dt < dtk:
                dtk = dt
        out[0, i] = best
        out[1, i] = best_m
        out[2, i] = lab_lut[best_m, ql, qa, qb]
        out[3, i] = 0.0 if dark else ab_lut[best_m, qa, qb]
        out[4, i] = max(tex[i] - tex_centre[best_m], 0.0) / tex_sigma[best_m]
        out[5, i] = np.nan if dark else dref
        out[6, i] = dtk
