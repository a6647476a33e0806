"""Detections of the ``adaptive`` method from a frame's grid of novelty: regions that are objects,
not specks, bright outlines or residues of the lighting, with their score and reason."""

from __future__ import annotations

import functools
from typing import NamedTuple

import cv2
import numpy as np

from icemap.config import AdaptiveParams
from icemap.core.adaptive._kernels import (ROW_CHROMA, ROW_COLOUR, ROW_LINE, ROW_MODE,
                                           ROW_NOVELTY, ROW_SHADING, ROW_TEXTURE, label_stats,
                                           near_chroma, regions_with_core)
from icemap.core.adaptive._model import METHOD, BackgroundModel, CellGrid
from icemap.core.results import Detection

_REASONS = ("colour", "brightness", "texture")


def frame_detections(out: np.ndarray, cells: CellGrid, model: BackgroundModel,
                     threshold: float, params: AdaptiveParams, gray: np.ndarray
                     ) -> tuple[Detection, ...]:
    """The detections of one frame from its novelty array ``out`` (the ROW_* rows of
    :mod:`._kernels`, one column per grid cell) and its cells."""
    cells_lab, valid = cells.lab, cells.valid
    gh, gw = model.grid
    h, w = model.shape
    novelty = out[ROW_NOVELTY].reshape(gh, gw)
    strong = novelty > threshold
    if not strong.any():
        return ()
    weak = (novelty > params.hysteresis * threshold).astype(np.uint8)
    n, labels = cv2.connectedComponentsWithAlgorithm(weak, 8, cv2.CV_32S, cv2.CCL_GRANA)
    stats = label_stats(labels, n)
    cell_area = h * w / (gh * gw)
    min_cells = params.min_area_fraction * valid.sum()
    large = stats[:, 4] > min_cells  # smaller regions are noise, whatever they show
    large[0] = False
    if not large.any():
        return ()
    sx, sy = w / gw, h / gh
    lab_d, ab_d, tex_d = (out[r].reshape(gh, gw) for r in (ROW_COLOUR, ROW_CHROMA, ROW_TEXTURE))
    best = out[ROW_MODE].reshape(gh, gw).astype(np.int64)
    shade_d = out[ROW_SHADING].reshape(gh, gw)
    line_d = out[ROW_LINE].reshape(gh, gw)
    # The core is what a region itself shows, not its hysteresis fringe, nor a scatter of specks
    # joined by it (marine snow, sediment grains, bubbles frozen into the ice: each a cell or two).
    # Colour is measured per cell and counts as it is, and so does a thin line (whose two halves and
    # the cell itself must agree: a speck is none). Texture is measured with a 3 x 3 gradient
    # averaged over a cell's neighbourhood, so a speck is texture-novel up to 2 cells beyond itself:
    # texture-novel cells count once that footprint is taken off (eroded by 5 x 5). Shading is the
    # slope of smoothed lightness, steep round any bright speck too: shading-novel cells count only
    # where their slopes point one way (a bump or a dip lit from one side), not out from a middle.
    colour = strong & (lab_d > threshold)
    fine = cv2.erode((strong & (tex_d > threshold)).astype(np.uint8), np.ones((5, 5), np.uint8),
                     borderType=cv2.BORDER_REPLICATE) > 0
    shading = strong & (shade_d > threshold)
    line = strong & (line_d > threshold)
    cored = _cored([colour, fine, line], labels, n, min_cells)
    by_shading = _cored([colour, fine, line, shading], labels, n, min_cells) & ~cored
    tex_d = np.maximum(tex_d, shade_d)  # from here on shading counts as texture
    found = []
    for i in np.flatnonzero(large & (cored | by_shading)).tolist():
        x, y, bw, bh, area = stats[i].tolist()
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
        # A region novel by its colour may be of a colour its own frame shows widely.
        by_colour = 2 * np.count_nonzero(core & (lab_d[box] > threshold)) >= np.count_nonzero(core)
        if by_colour and common_colour(cells_lab, valid, labels, i, box, cells_lab[box][core],
                                 model.scoring.chroma_icov[np.bincount(best[box][core]).argmax()],
                                 0.5 * threshold, params.common_share, model.min_lightness):
            continue
        if max(bw, bh) <= _RING_CELLS and _ring(
                gray, int(np.floor(x * sx)), int(np.floor(y * sy)),
                min(w, int(np.ceil((x + bw) * sx))), min(h, int(np.ceil((y + bh) * sy)))):
            continue
        if _outline(cells_lab, lab_d, threshold, labels, i, box):  # the costliest rule last
            continue
        values = novelty[box][own]
        peak = float(values.max())
        mode = best[box][own]
        greyer = _towards_grey(cells_lab[box][own], mode, model)
        # a thin line is a difference of lightness
        reason = _reason(np.maximum(lab_d[box][own], line_d[box][own]), ab_d[box][own],
                         tex_d[box][own], greyer, threshold)
        found.append(Region((x, y, x + bw, y + bh), mean_index(own, 0, area) + x + 0.5,
                             mean_index(own, 1, area) + y + 0.5, area, peak, reason,
                             bool(by_shading[i])))
    detections = []
    for r in join_flanks(found):
        x0, y0, x1, y1 = r.box
        detections.append(Detection(
            method=METHOD, x0=int(np.floor(x0 * sx)), y0=int(np.floor(y0 * sy)),
            x1=min(w, int(np.ceil(x1 * sx))), y1=min(h, int(np.ceil(y1 * sy))),
            cx=float(round(r.cx * sx, 3)), cy=float(round(r.cy * sy, 3)),
            area_px=int(round(r.area * cell_area)),
            score=float(round(1.0 - threshold / r.peak, 6)), extra=dict(reason=r.reason)))
    detections.sort(key=lambda det: (det.y0, det.x0))
    return tuple(detections)


class Region(NamedTuple):
    """A kept region of the grid: box (x0, y0, x1, y1) in cells, half-open; centroid in
    cells; area in cells; peak novelty; reason; whether its shading alone made it."""

    box: tuple[int, int, int, int]
    cx: float
    cy: float
    area: int
    peak: float
    reason: str
    flank: bool


def join_flanks(regions: list[Region]) -> list[Region]:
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
    groups: dict[int, list[Region]] = {}
    for k in flanks:
        groups.setdefault(root(k), []).append(regions[k])
    joined = [r for r in regions if not r.flank]
    for parts in groups.values():
        area = sum(r.area for r in parts)
        cues = {c for r in parts for c in r.reason.split("+")}
        joined.append(Region(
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
    grown = cv2.dilate(fill_holes(own), np.ones((5, 5), np.uint8))[1:-1, 1:-1]
    around = (grown > 0) & (labels[y0:y1, x0:x1] == 0)
    if not around.any():
        return False
    light = lab[y0:y1, x0:x1, 0]
    ref = float(light[around].mean())
    lighter = float(np.quantile(light[own], 0.9)) - ref
    darker = ref - float(np.quantile(light[own], 0.1))
    return min(lighter, darker) >= max(lighter, darker) / 3.0 > 0.0


def _outline(lab: np.ndarray, colour: np.ndarray, threshold: float, labels: np.ndarray, i: int,
             box: tuple[slice, slice]) -> bool:
    """Is region ``i`` a bright outline round background - the rim of a bubble, lit edge-on -
    rather than an object: its rim is lighter than what surrounds it, its centre is not?

    Centre: the cells of the region (holes filled) farthest from its edge (the deepest
    quarter); rim: its other cells; surround: a band of 2 cells outside it. Lightness is
    compared: a thin bright rim leaves colour fringes inside it (lateral colour, demosaicing),
    but fringes do not fill the centre: a centre of which most cells have a novel colour
    (``colour`` distance above ``threshold``) is an object's own - an orange shrimp among lit
    platelets, an algae patch, are about as light as the ice round them. An object - a hole,
    a sponge, a white patch - differs from its surround at its centre at least as much as at
    its rim; a crack or a thin region has no centre of its own.
    """
    y, x = box[0].start, box[1].start
    gh, gw = labels.shape
    y0, x0 = max(0, y - 3), max(0, x - 3)
    y1, x1 = min(gh, box[0].stop + 3), min(gw, box[1].stop + 3)
    own = labels[y0:y1, x0:x1] == i
    filled = fill_holes(own)
    depth = cv2.distanceTransform(filled, cv2.DIST_L2, 3)[1:-1, 1:-1]
    deepest = float(depth.max())
    if deepest < 3.0:  # too thin to have a centre of its own
        return False
    centre = depth >= 0.75 * deepest
    if np.median(colour[y0:y1, x0:x1][centre]) > threshold:
        return False
    rim = own & ~centre
    grown = cv2.dilate(filled, np.ones((5, 5), np.uint8))[1:-1, 1:-1] > 0
    around = grown & (labels[y0:y1, x0:x1] == 0)
    if not around.any() or not rim.any():
        return False
    light = lab[y0:y1, x0:x1, 0]
    ref = float(light[around].mean())
    lighter = float(light[rim].mean()) - ref
    return lighter > 0.0 and abs(float(light[centre].mean()) - ref) < 0.3 * lighter


def fill_holes(own: np.ndarray) -> np.ndarray:
    """(h + 2, w + 2) uint8: the region ``own`` (h, w bool) with its holes filled (1), in a
    border of one 0. A hole is background that the window's edge cannot reach in steps across
    cell sides (as ``scipy.ndimage.binary_fill_holes``)."""
    h, w = own.shape
    flood = np.zeros((h + 2, w + 2), np.uint8)
    flood[1:-1, 1:-1] = own
    cv2.floodFill(flood, None, (0, 0), 2, flags=4)
    return (flood != 2).view(np.uint8)


def mean_index(own: np.ndarray, axis: int, count: int) -> float:
    """Mean column (``axis`` 0) or row (1) index of the ``count`` cells of ``own``: exact
    integer sums, as ``np.nonzero(own)[1 - axis].mean()``."""
    per = np.count_nonzero(own, axis=axis)
    return int(per @ np.arange(len(per))) / count


# Regions at most this many cells across are checked for a ring at the frame's resolution: a
# bubble's rim (a pixel or two at 720p) and its clear middle are finer than the grid's cells
# there; larger regions have a centre of cells of their own (_outline).
_RING_CELLS = 16


def _ring(gray: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> bool:
    """Is the region in the box (x0, y0, x1, y1) of the frame's grey plane a thin bright ring
    round a middle that is not lit - a bubble under the ice, its rim lit edge-on (total
    reflection), its middle showing the dimmer light through it - seen at the frame's own
    resolution?

    Surround: a margin round the box (a quarter of its size, at least 3 px); rim: the largest
    connected set of pixels in the box brighter than halfway from the surround's median to the
    box's brightest; middle: what the rim encloses (with the frame's edge, where it cuts the
    ring), less a pixel next to the rim. A ring is lighter than its surround by more than 4
    robust standard deviations of the surround (not the lighter half of the ice's own
    texture round a dark thing), and encloses one middle (a connected part holds 80 % of it)
    of at least a tenth of its filled area (a small bubble's rim, blurred, is thick) whose
    median grey rises above the surround's by less than half the rim's contrast: below the
    level that made the rim, so not of the bright thing, only enclosed by it (under a lamp a
    bubble's middle passes the light of the ice above it: a third to a half of the rim's
    contrast on the simulated hard preset). A white patch is bright across its middle; a
    sponge's or a sea star's dark spots are many.
    """
    h, w = gray.shape
    m = max(3, (x1 - x0) // 4, (y1 - y0) // 4)
    X0, Y0, X1, Y1 = max(0, x0 - m), max(0, y0 - m), min(w, x1 + m), min(h, y1 + m)
    crop = gray[Y0:Y1, X0:X1].astype(np.float32)
    inside = np.zeros(crop.shape, bool)
    inside[y0 - Y0:y1 - Y0, x0 - X0:x1 - X0] = True
    if inside.all():
        return False
    if gray.dtype == np.uint8:  # by counts of its 256 grey levels (the same numbers)
        counts_in = np.bincount(gray[y0:y1, x0:x1].ravel(), minlength=256)
        counts_out = np.bincount(gray[Y0:Y1, X0:X1].ravel(), minlength=256) - counts_in
        ref, peak = median_of_counts(counts_out), quantile_of_counts(counts_in, 0.98)
    else:
        ref = float(np.median(crop[~inside]))
        peak = float(np.quantile(crop[inside], 0.98))
    if peak <= ref:
        return False
    bright = ((crop > 0.5 * (ref + peak)) & inside).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(bright, connectivity=8)
    if n < 2:
        return False
    rim = labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    # A ring cut by the frame's edge is closed by it.
    closed = np.zeros((rim.shape[0] + 2, rim.shape[1] + 2), bool)
    closed[1:-1, 1:-1] = rim
    closed[0, :], closed[-1, :] = Y0 == 0, Y1 == h
    closed[:, 0], closed[:, -1] = X0 == 0, X1 == w
    filled = fill_holes(closed)[2:-2, 2:-2] > 0
    middle = filled & ~rim
    size = np.count_nonzero(middle)
    if size < 0.1 * np.count_nonzero(filled):
        return False
    # One middle: a sponge's or a sea star's dark spots are many small holes, not one.
    n, parts, stats, _ = cv2.connectedComponentsWithStats(middle.astype(np.uint8), connectivity=4)
    if stats[1:, cv2.CC_STAT_AREA].max() < 0.8 * size:
        return False
    # The optics (focus, motion, compression) spread the rim's light a pixel into its middle.
    inner = cv2.erode(middle.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    if np.count_nonzero(inner) >= 4:
        middle = inner
    contrast = float(crop[rim].mean()) - ref
    spread = 1.4826 * float(np.median(np.abs(crop[~inside] - ref)))
    return contrast > 4.0 * spread and float(np.median(crop[middle])) - ref < 0.5 * contrast


def median_of_counts(counts: np.ndarray) -> float:
    """``float(np.median(values))`` of float32 ``values`` given as ``counts`` (256,) of each
    whole number 0..255 (at least one): the middle one, or the mean of the middle two."""
    cum = np.cumsum(counts)
    n = int(cum[-1])
    low = int(np.searchsorted(cum, (n - 1) // 2, side="right"))
    high = int(np.searchsorted(cum, n // 2, side="right"))
    return float((np.float32(low) + np.float32(high)) / np.float32(2.0))


def quantile_of_counts(counts: np.ndarray, q: float) -> float:
    """``float(np.quantile(values, q))`` (its default, linear interpolation) of float32
    ``values`` given as ``counts`` (256,) of each whole number 0..255 (at least one), with
    NumPy's own arithmetic: the index (n - 1) q in float64, the two values it falls between
    interpolated in float32 from the nearer one."""
    cum = np.cumsum(counts)
    n = int(cum[-1])
    at = (n - 1) * q
    if at >= n - 1:
        return float(np.searchsorted(cum, n - 1, side="right"))
    k = int(np.floor(at))
    t = at - k
    a = np.float32(np.searchsorted(cum, k, side="right"))
    b = np.float32(np.searchsorted(cum, k + 1, side="right"))
    diff = b - a
    if t >= 0.5:
        return float(b - diff * np.float32(1 - t))
    return float(a + diff * np.float32(t))


def common_colour(lab: np.ndarray, valid: np.ndarray, labels: np.ndarray, i: int,
            box: tuple[slice, slice], core: np.ndarray, icov: np.ndarray, radius: float,
            share: float, min_lightness: float) -> bool:
    """Is region ``i`` a patch of a second stuff common in its frame - its core's chromaticity
    (``core``: (N, 3) CIELAB) unlike its surround's, but within ``radius`` (in the chroma
    spreads of the region's best mode: ``icov`` is the inverse of its a*, b* covariance) of
    the a*, b* of at least ``share`` of the frame's valid cells outside its box and every
    novel region?

    Then the region is of this frame's own background - a bloom of ice algae in patches, a
    stain - seen darker or brighter there (a thicker patch, a lamp's fall-off: lightness
    changes, chromaticity much less), not an object: an object is rare in its frame, however
    large, and the cells of its colour lie in it (its box holds its own paler parts). A
    region of its surround's chromaticity (a hole, a shadow, a lamp's residue: the same ice,
    darker or lighter) is judged by the other rules; a core too dark to have a colour
    (``min_lightness``) never is common. Every other cell each way is counted (as good a
    share), by one numba pass (:func:`near_chroma`; what :func:`common_colour_direct` computes).
    """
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
    n_valid, cells, near, unsure = near_chroma(
        lab, valid, labels, float(min_lightness), box[0].start, box[0].stop, box[1].start,
        box[1].stop, np.ascontiguousarray(centre[1:]), icov, float(radius * radius))
    if unsure:  # a distance at the radius to rounding: NumPy's own sums settle it
        return common_colour_direct(lab, valid, labels, box, centre, icov, radius, share,
                              min_lightness)
    return bool(cells > 0 and near >= share * n_valid)


def common_colour_direct(lab: np.ndarray, valid: np.ndarray, labels: np.ndarray,
                   box: tuple[slice, slice], centre: np.ndarray, icov: np.ndarray,
                   radius: float, share: float, min_lightness: float) -> bool:
    """The last step of :func:`common_colour` computed directly: do at least ``share`` of the valid
    cells (every other one each way) lie outside ``box`` and every novel region, with a colour,
    within ``radius`` of the chromaticity of ``centre``?"""
    outside = labels == 0
    outside[box] = False
    rest = outside[::2, ::2] & valid[::2, ::2] & (lab[::2, ::2, 0] >= min_lightness)
    if not rest.any():
        return False
    diff = lab[::2, ::2, 1:][rest] - centre[1:]
    d2 = np.einsum("ni,ij,nj->n", diff, icov, diff)
    return bool(np.count_nonzero(d2 < radius * radius) >= share * np.count_nonzero(valid[::2, ::2]))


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
