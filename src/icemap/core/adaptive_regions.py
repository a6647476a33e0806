"""Detections of the ``adaptive`` method from a frame's grid of novelty: regions that are objects,
not specks, bright outlines or residues of the lighting, with their score and reason."""

from __future__ import annotations

import functools
from typing import NamedTuple

import cv2
import numpy as np

from icemap.config import AdaptiveParams
from icemap.core._adaptive_kernels import label_stats, regions_with_core
from icemap.core.adaptive_model import METHOD, BackgroundModel, _Cells
from icemap.core.results import Detection

_REASONS = ("colour", "brightness", "texture")


def _components(out: np.ndarray, cells: _Cells, model: BackgroundModel, threshold: float,
                params: AdaptiveParams) -> tuple[Detection, ...]:
    cells_lab, valid = cells.lab, cells.valid
    gh, gw = model.grid
    h, w = model.shape
    novelty = out[0].reshape(gh, gw)
    strong = novelty > threshold
    if not strong.any():
        return ()
    weak = (novelty > params.hysteresis * threshold).astype(np.uint8)
    n, labels = cv2.connectedComponentsWithAlgorithm(weak, 8, cv2.CV_32S, cv2.CCL_GRANA)
    stats = label_stats(labels, n)
    cell_area = h * w / (gh * gw)
    min_cells = params.min_area_fraction * valid.sum()
    sx, sy = w / gw, h / gh
    lab_d, ab_d, tex_d = (out[r].reshape(gh, gw) for r in (2, 3, 4))
    best = out[1].reshape(gh, gw).astype(np.int64)
    shade_d = out[7].reshape(gh, gw)
    # The core is what a region itself shows, not its hysteresis fringe, nor a scatter of
    # specks joined by it (marine snow, sediment grains, bubbles frozen into the ice: each a
    # cell or two). Colour is measured per cell and counts as it is. Texture is measured with a
    # 3 x 3 gradient averaged over a cell's neighbourhood, so a speck is texture-novel up to 2
    # cells beyond itself: texture-novel cells count once that footprint is taken off (eroded
    # by 5 x 5). Shading is the slope of smoothed lightness, steep round any bright speck too:
    # shading-novel cells count only where their slopes point one way (a bump or a dip lit
    # from one side), not out from a middle.
    colour = strong & (lab_d > threshold)
    fine = cv2.erode((strong & (tex_d > threshold)).astype(np.uint8), np.ones((5, 5), np.uint8),
                     borderType=cv2.BORDER_REPLICATE) > 0
    shading = strong & (shade_d > threshold)
    cored = _cored([colour, fine], labels, n, min_cells)
    by_shading = _cored([colour, fine, shading], labels, n, min_cells) & ~cored
    tex_d = np.maximum(tex_d, shade_d)  # from here on shading counts as texture
    found = []
    for i in range(1, n):
        x, y, bw, bh, area = (int(v) for v in stats[i])
        if area <= min_cells or not (cored[i] or by_shading[i]):
            continue
        box = (slice(y, y + bh), slice(x, x + bw))
        own = labels[box] == i
        if by_shading[i] and not (_one_slope(cells.shade[box][own & shading[box]])
                                  and _two_flanks(cells_lab, labels, i, box)):
            continue
        # A slow rise of brightness is a residue of the lighting; texture (fine or shading) is
        # itself a measure of steepness, so a region novel mostly in texture is not one.
        core = own & (novelty[box] > threshold)
        by_texture = 2 * np.count_nonzero(core & (tex_d[box] > threshold)) >= np.count_nonzero(core)
        if not by_texture and _gradual(novelty, labels, i, box, threshold, params.fringe_cells):
            continue
        if _outline(cells_lab, labels, i, box):  # the costliest rule last
            continue
        values = novelty[box][own]
        peak = float(values.max())
        mode = best[box][own]
        greyer = _towards_grey(cells_lab[box][own], mode, model)
        reason = _reason(lab_d[box][own], ab_d[box][own], tex_d[box][own], greyer, threshold)
        found.append(_Region((x, y, x + bw, y + bh), _mean_index(own, 0, area) + x + 0.5,
                             _mean_index(own, 1, area) + y + 0.5, area, peak, reason,
                             bool(by_shading[i])))
    detections = []
    for r in _join_flanks(found):
        x0, y0, x1, y1 = r.box
        detections.append(Detection(
            method=METHOD, x0=int(np.floor(x0 * sx)), y0=int(np.floor(y0 * sy)),
            x1=min(w, int(np.ceil(x1 * sx))), y1=min(h, int(np.ceil(y1 * sy))),
            cx=float(round(r.cx * sx, 3)), cy=float(round(r.cy * sy, 3)),
            area_px=int(round(r.area * cell_area)),
            score=float(round(1.0 - threshold / r.peak, 6)), extra=dict(reason=r.reason)))
    detections.sort(key=lambda det: (det.y0, det.x0))
    return tuple(detections)


class _Region(NamedTuple):
    """A kept region of the grid: box (x0, y0, x1, y1) in cells, half-open; centroid in
    cells; area in cells; peak novelty; reason; whether its shading alone made it."""

    box: tuple[int, int, int, int]
    cx: float
    cy: float
    area: int
    peak: float
    reason: str
    flank: bool


def _join_flanks(regions: list[_Region]) -> list[_Region]:
    """One region per relief: regions made by their shading alone that lie within each other's
    width are joined.

    A bump or a dip lit from one side is steep on its flanks and flat on its crest and at its
    foot, so its shading cue comes out as two or more regions round it, each a flank with
    slopes one way. Two such regions with a gap narrower than the smaller one's short side are
    the flanks of one relief (a flank's width is the relief's scale); they are reported as one
    detection: the union of the boxes, the area-weighted centroid, the sum of the areas, the
    highest peak and every reason either gives.
    """
    flanks = [k for k, r in enumerate(regions) if r.flank]
    if len(flanks) < 2:
        return regions
    parent = {k: k for k in flanks}

    def root(k: int) -> int:
        while parent[k] != k:
            k = parent[k]
        return k

    for a, ka in enumerate(flanks):
        for kb in flanks[a + 1:]:
            ra, rb = regions[ka].box, regions[kb].box
            gap = max(ra[0] - rb[2], rb[0] - ra[2], ra[1] - rb[3], rb[1] - ra[3], 0)
            width = min(ra[2] - ra[0], ra[3] - ra[1], rb[2] - rb[0], rb[3] - rb[1])
            if gap < width:
                parent[root(kb)] = root(ka)
    groups: dict[int, list[_Region]] = {}
    for k in flanks:
        groups.setdefault(root(k), []).append(regions[k])
    joined = [r for r in regions if not r.flank]
    for parts in groups.values():
        area = sum(r.area for r in parts)
        cues = {c for r in parts for c in r.reason.split("+")}
        joined.append(_Region(
            (min(r.box[0] for r in parts), min(r.box[1] for r in parts),
             max(r.box[2] for r in parts), max(r.box[3] for r in parts)),
            sum(r.cx * r.area for r in parts) / area, sum(r.cy * r.area for r in parts) / area,
            area, max(r.peak for r in parts), "+".join(c for c in _REASONS if c in cues), True))
    return joined


def _cored(parts: list[np.ndarray], labels: np.ndarray, n: int, min_cells: float
           ) -> np.ndarray:
    """(n,) bool: which regions hold one connected core larger than noise, made of the cells
    of ``parts`` (bool grids, united)."""
    core = functools.reduce(np.logical_or, parts).view(np.uint8)
    m, core_labels = cv2.connectedComponentsWithAlgorithm(core, 8, cv2.CV_32S, cv2.CCL_GRANA)
    return regions_with_core(core_labels, m, labels, n, min_cells)


def _gradual(novelty: np.ndarray, labels: np.ndarray, i: int, box: tuple[slice, slice],
             threshold: float, fringe: int) -> bool:
    """Does region ``i`` rise gradually - most of it farther than ``fringe`` cells from its cells
    above the threshold? An object's novelty rises at its edge within a cell or two, however
    thin it is (a sea whip, a crack); what is left of the illumination after the flat field
    rises slowly, so most of its region is hysteresis fringe far from its peak."""
    gh, gw = labels.shape
    y0, x0 = max(0, box[0].start - fringe), max(0, box[1].start - fringe)
    y1, x1 = min(gh, box[0].stop + fringe), min(gw, box[1].stop + fringe)
    own = labels[y0:y1, x0:x1] == i
    core = (own & (novelty[y0:y1, x0:x1] > threshold)).astype(np.uint8)
    near = cv2.dilate(core, np.ones((2 * fringe + 1, 2 * fringe + 1), np.uint8)) > 0
    return 2 * int(np.count_nonzero(near & own)) < int(np.count_nonzero(own))


def _one_slope(slopes: np.ndarray) -> bool:
    """Do the slopes of lightness (N, 2) of a region novel by its shading alone point one way -
    a bump or a dip lit from one side, lighter on one flank and darker on the other - rather
    than out from (or in to) its middle, as round a small bright or dark thing?"""
    size = np.hypot(slopes[:, 0], slopes[:, 1]).sum()
    return bool(size > 0 and np.hypot(*slopes.sum(axis=0)) >= 0.5 * size)


def _two_flanks(lab: np.ndarray, labels: np.ndarray, i: int, box: tuple[slice, slice]) -> bool:
    """Is region ``i`` lighter than its surround on one flank and darker on the other, each by
    at least a third of the other (a bump or a dip), rather than only lighter or only darker
    (the halo of a small bright or dark thing)?"""
    gh, gw = labels.shape
    y0, x0 = max(0, box[0].start - 3), max(0, box[1].start - 3)
    y1, x1 = min(gh, box[0].stop + 3), min(gw, box[1].stop + 3)
    own = labels[y0:y1, x0:x1] == i
    grown = cv2.dilate(_filled(own), np.ones((5, 5), np.uint8))[1:-1, 1:-1]
    around = (grown > 0) & (labels[y0:y1, x0:x1] == 0)
    if not around.any():
        return False
    light = lab[y0:y1, x0:x1, 0]
    ref = float(light[around].mean())
    lighter = float(np.quantile(light[own], 0.9)) - ref
    darker = ref - float(np.quantile(light[own], 0.1))
    return min(lighter, darker) >= max(lighter, darker) / 3.0 > 0.0


def _outline(lab: np.ndarray, labels: np.ndarray, i: int, box: tuple[slice, slice]) -> bool:
    """Is region ``i`` a bright outline round background - the rim of a bubble, lit edge-on -
    rather than an object: its rim is lighter than what surrounds it, its centre is not?

    Centre: the cells of the region (holes filled) farthest from its edge (the deepest
    quarter); rim: its other cells; surround: a band of 2 cells outside it. Lightness alone is
    compared: a thin bright rim leaves colour fringes inside it (lateral colour, demosaicing).
    An object - a hole, a sponge, a white patch - differs from its surround at its centre at
    least as much as at its rim; a crack or a thin region has no centre of its own.
    """
    y, x = box[0].start, box[1].start
    gh, gw = labels.shape
    y0, x0 = max(0, y - 3), max(0, x - 3)
    y1, x1 = min(gh, box[0].stop + 3), min(gw, box[1].stop + 3)
    own = labels[y0:y1, x0:x1] == i
    filled = _filled(own)
    depth = cv2.distanceTransform(filled, cv2.DIST_L2, 3)[1:-1, 1:-1]
    deepest = float(depth.max())
    if deepest < 3.0:  # too thin to have a centre of its own
        return False
    centre = depth >= 0.75 * deepest
    rim = own & ~centre
    grown = cv2.dilate(filled, np.ones((5, 5), np.uint8))[1:-1, 1:-1] > 0
    around = grown & (labels[y0:y1, x0:x1] == 0)
    if not around.any() or not rim.any():
        return False
    light = lab[y0:y1, x0:x1, 0]
    ref = float(light[around].mean())
    lighter = float(light[rim].mean()) - ref
    return lighter > 0.0 and abs(float(light[centre].mean()) - ref) < 0.3 * lighter


def _filled(own: np.ndarray) -> np.ndarray:
    """(h + 2, w + 2) uint8: the region ``own`` (h, w bool) with its holes filled (1), in a
    border of one 0. A hole is background that the window's edge cannot reach in steps across
    cell sides (as ``scipy.ndimage.binary_fill_holes``)."""
    h, w = own.shape
    flood = np.zeros((h + 2, w + 2), np.uint8)
    flood[1:-1, 1:-1] = own
    cv2.floodFill(flood, None, (0, 0), 2, flags=4)
    return (flood != 2).view(np.uint8)


def _mean_index(own: np.ndarray, axis: int, count: int) -> float:
    """Mean column (``axis`` 0) or row (1) index of the ``count`` cells of ``own``: exact
    integer sums, as ``np.nonzero(own)[1 - axis].mean()``."""
    per = np.count_nonzero(own, axis=axis)
    return int(per @ np.arange(len(per))) / count


def _towards_grey(lab: np.ndarray, mode: np.ndarray, model: BackgroundModel) -> bool:
    """Is a region less colourful than its background, with no other colour of its own (white,
    black, grey: the background's hue washed out), rather than of another colour?"""
    ab = model.mode_mean[mode, 1:].mean(axis=0)
    own = lab[:, 1:].mean(axis=0)
    size, chroma = np.sqrt(ab.dot(ab)), np.sqrt(own.dot(own))  # as np.linalg.norm
    if chroma < 8.0:  # CIELAB chroma of a grey, whatever the background
        return True
    if chroma >= 0.7 * size:
        return False
    return bool(own @ ab > np.cos(np.pi / 4) * chroma * size)


def _reason(lab_d, ab_d, tex_d, greyer: bool, threshold: float) -> str:
    """Why a region is novel: colour (another chroma), brightness (lightness, or only less of
    the background's colour), texture; every cue that a quarter of its cells show, joined with
    '+'."""
    chroma = ab_d > threshold
    light = lab_d > threshold
    cells = (0 if greyer else np.count_nonzero(chroma),
             np.count_nonzero(light | chroma if greyer else light & ~chroma),
             np.count_nonzero(tex_d > threshold))
    picked = [r for r, c in zip(_REASONS, cells) if c / len(ab_d) >= 0.25]
    if not picked:
        strength = np.array([0.0 if greyer else ab_d.max(), lab_d.max(), tex_d.max()])
        picked = [_REASONS[int(strength.argmax())]]
    return "+".join(picked)
