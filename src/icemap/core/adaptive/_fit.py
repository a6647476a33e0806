"""Fitting the ``adaptive`` method's background model on a sample of a run's frames: flat field,
exposure level, static mask, scene kinds and each kind's background modes (docs/algorithms.md)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from icemap.config import AdaptiveParams
from icemap.core.adaptive._model import (GREY, KIND_TEXTURE_WEIGHT, LINE_HALF, MAX_GAIN,
                                         BackgroundModel, CellGrid, cell_lines, channel_max,
                                         exposure_level, frame_cells, frame_descriptor,
                                         grid_size, lightness_factor, valid_cells)
from icemap.core.validate import check_frame, check_mask
from icemap.errors import InputError

# A scene kind can be the run's reference (clean-ice) background when it holds at least this
# share of the sampled frames: fewer is a passing scene (a patch of algae the camera crossed).
_REFERENCE_MIN_SHARE = 0.1
# The flat field is fitted on cells brighter than 4 DN (of 255) in the channel: below it the
# log of the median is sensor noise and quantisation, not illumination (black water).
_FLAT_MIN_LEVEL = 4.0 / 255.0
# Its robust fit: 4 rounds of least squares, each leaving out the cells beyond 3 robust
# standard deviations of the last fit's residual (scene content that did not average out);
# the spread is the residual's median absolute deviation taken to a Gaussian's standard
# deviation (x 1.4826), plus 0.02 in log gain (2 %: the cells' own noise and compression, so
# that a sample of very even cells does not reject half of them).
_FLAT_ROUNDS, _FLAT_OUTLIER_SD, _MAD_TO_SD, _FLAT_SPREAD_FLOOR = 4, 3.0, 1.4826, 0.02
# At least this many fitted cells per polynomial term, else no flat field (too few to fit).
_FLAT_CELLS_PER_TERM = 4
# Phase correlation's peak below this: the two frames share no shifted view (the scene
# changed beyond recognition); OpenCV's response is about 1 for a pure shift, near 0 for noise.
_MIN_CORRELATION = 0.2
# k-means of the background modes: stops after 50 rounds or when centres move by 0.01 (CIELAB
# units: far below the colour floor).
_KMEANS_ROUNDS, _KMEANS_EPS = 50, 0.01
# More modes are fitted while more than 5 % of a kind's cells lie beyond 3 standard deviations
# of every mode's core: a Gaussian leaves 0.3-3 % of its cells beyond 3 sd (in 1-4 dimensions),
# so more than 5 % is a second cloud, not a tail.
_MODE_OUTLIER_SD, _MODE_OUTLIER_SHARE = 3.0, 0.05
# A scene kind of fewer sampled frames than this is too few to learn from: an object in all of
# them (a still, a handful of stills of one view) is as common in the sample as the background
# and would be fitted as background. Its modes are learnt from its frames' border instead.
FEW_FRAMES = 5
# The border: the cells within this share of the grid's height (top, bottom) or width (left,
# right) of the frame's edge. A quarter of the image, centred, leaves a quarter of each side
# free; an eighth is 44 % of the frame's cells.
_BORDER_SHARE = 0.125


def fit_background(frames: Sequence[np.ndarray], /, *, mask: np.ndarray | None = None,
                   params: AdaptiveParams = AdaptiveParams()) -> BackgroundModel:
    """Fit a run's background model on a sample of its frames.

    Parameters
    ----------
    frames : sequence of (H, W, 3) uint8 BGR arrays
        A sample spread over the input, in time order, all of one size.
    mask : (H, W) array, optional
        The user's valid pixels (non-zero = analysed).
    params : AdaptiveParams

    Returns
    -------
    BackgroundModel
        One frame gives no static mask and a single scene kind whose modes are the frame's own
        dominant colours. The same sample always gives the same model.

    Examples
    --------
    >>> frame = np.zeros((90, 160, 3), np.uint8); frame[:] = (200, 80, 20)
    >>> model = fit_background([frame])
    >>> model.n_kinds, model.static_mask is None
    (1, True)
    """
    frames = list(frames)
    if not frames:
        raise InputError("fit_background needs at least one frame, got none")
    for i, f in enumerate(frames):
        check_frame(f, f"frames[{i}]")
        if f.shape != frames[0].shape:
            raise InputError(f"frames[{i}] has shape {f.shape} but frames[0] has "
                             f"{frames[0].shape}: the sample must be of one frame size")
    shape = frames[0].shape[:2]
    user = check_mask(mask, shape)
    grid = grid_size(shape, params.grid_width)
    smalls = np.stack([cv2.resize(f, (grid[1], grid[0]), interpolation=cv2.INTER_AREA)
                       for f in frames]).astype(np.float32) / 255.0
    user_grid = (np.ones(grid, bool) if user is None else
                 cv2.resize(user.astype(np.float32), (grid[1], grid[0]),
                            interpolation=cv2.INTER_AREA) > 0.999)
    median = np.median(smalls, axis=0) if len(frames) > 1 else smalls[0]
    if len(frames) < FEW_FRAMES:
        # Nothing averages out over a few frames: an object in the middle of them is in their
        # median, and the illumination is fitted on their border alone.
        user_grid = user_grid & (_border_sides(grid) >= 0)
    flat = _flat_field(median, user_grid, params.flat_degree)
    static_mask = optics_mask = None
    if len(frames) > 1:
        static, optics = _static_pixels(frames, user, flat, params)
        static_mask, optics_mask = ~static, ~optics
        hidden = static | optics
        if hidden.any():
            # Refit the illumination without the static and the optics' pixels.
            hidden_grid = cv2.resize(hidden.astype(np.float32), (grid[1], grid[0]),
                                     interpolation=cv2.INTER_AREA) > 0.0
            flat = _flat_field(median, user_grid & ~hidden_grid, params.flat_degree)
    model_valid = user if static_mask is None else (
        (static_mask & optics_mask).astype(np.uint8) if user is None
        else (static_mask & optics_mask).astype(np.uint8) & user)
    exposure = None
    if params.exposure_gain_max > 1.0:
        # The run's exposure level: the median of the sampled frames' levels.
        cell_valid = valid_cells(model_valid, grid)
        levels = [exposure_level(s if flat is None else s / flat, cell_valid) for s in smalls]
        exposure = (float(np.median(levels)), params.exposure_gain_max)
    cells = [frame_cells(f, grid, flat, model_valid, exposure=exposure) for f in frames]
    desc = np.stack([frame_descriptor(c) for c in cells])
    centres, labels = _scene_kinds(desc, params.kind_radius, params.max_kinds)
    modes = []
    for k in range(len(centres)):
        members = [c for c, lab in zip(cells, labels) if lab == k]
        for mode in _background_modes(members, params, border=len(members) < FEW_FRAMES):
            modes.append((k, *mode))
    counts = np.bincount(labels, minlength=len(centres)).astype(np.int64)
    return BackgroundModel(
        shape=shape, static_mask=static_mask, optics_mask=optics_mask, flat_field=flat,
        n_sample=len(frames), grid=grid,
        kind_centres=centres, kind_frames=counts,
        reference_kind=_reference_kind(centres, counts, params.min_lightness),
        mode_kind=np.array([m[0] for m in modes], np.int64),
        mode_mean=np.array([m[1] for m in modes], np.float64).reshape(-1, 3),
        mode_cov=np.array([m[2] for m in modes], np.float64).reshape(-1, 3, 3),
        mode_texture=np.array([m[3] for m in modes], np.float64).reshape(-1, 3),
        mode_share=np.array([m[4] for m in modes], np.float64),
        min_lightness=params.min_lightness, exposure=exposure,
        mode_shading=np.array([m[5] for m in modes], np.float64).reshape(-1, 2),
        mode_lightness=np.array([m[6] for m in modes], np.float64).reshape(-1, 2),
        mode_line=np.array([m[7] for m in modes], np.float64).reshape(-1, 2))


def _reference_kind(centres: np.ndarray, counts: np.ndarray, min_lightness: float) -> int:
    """The run's clean-ice background: of the kinds holding at least a tenth of the sample and
    light enough to have a colour, the least yellow (lowest b*). What colours ice - algae,
    sediment - absorbs blue first, so it raises b*; the water and clean ice are blue."""
    common = [k for k in range(len(centres))
              if counts[k] >= _REFERENCE_MIN_SHARE * counts.sum()
              and centres[k, 0] >= min_lightness]
    if not common:
        return int(np.argmax(counts))
    return min(common, key=lambda k: (centres[k, 2], k))


def _poly_terms(x: np.ndarray, y: np.ndarray, degree: int) -> np.ndarray:
    return np.stack([x ** i * y ** j for i in range(degree + 1) for j in range(degree + 1 - i)],
                    axis=-1)


def _flat_field(median: np.ndarray, valid: np.ndarray, degree: int) -> np.ndarray | None:
    """Illumination gain (gh, gw, 3), mean 1 over valid cells: a robust polynomial fit to the
    log of the sample's per-cell median. Scene content averages out over a moving sample; what
    stays is the lamp and the lens. No gain is below 1 / ``MAX_GAIN`` (all channels of a cell
    raised alike)."""
    if degree == 0 or not valid.any():
        return None
    gh, gw = median.shape[:2]
    y, x = np.mgrid[0:gh, 0:gw]
    x = (x + 0.5) / gw * 2 - 1
    y = (y + 0.5) / gh * 2 - 1
    terms = _poly_terms(x, y, degree)
    # Every other cell each way is plenty for a smooth surface of a few terms.
    sub = np.zeros((gh, gw), bool)
    sub[::2, ::2] = True
    valid = valid & sub if (valid & sub).sum() >= 100 else valid
    flat = np.empty(median.shape, np.float32)
    for ch in range(3):
        value = np.log(np.maximum(median[..., ch], 1.0 / 255.0))
        use = valid & (median[..., ch] > _FLAT_MIN_LEVEL)
        if use.sum() < terms.shape[-1] * _FLAT_CELLS_PER_TERM:
            return None
        for _ in range(_FLAT_ROUNDS):
            coef, *_ = np.linalg.lstsq(terms[use], value[use], rcond=None)
            fit = terms @ coef
            resid = value - fit
            spread = _MAD_TO_SD * np.median(np.abs(resid[use])) + _FLAT_SPREAD_FLOOR
            use = (valid & (np.abs(resid) < _FLAT_OUTLIER_SD * spread)
                   & (median[..., ch] > _FLAT_MIN_LEVEL))
        # A cell's median lies between 1 and 255 DN: beyond that the polynomial is extrapolated
        # past anything the sensor recorded (a dark clip lit only at one edge: exp() overflowed
        # to inf there, and the whole model to NaN).
        gain = np.exp(np.clip(fit, np.log(1.0 / 255.0), 0.0))
        flat[..., ch] = gain / gain[valid].mean()
    # Capped where the weakest channel's gain falls below 1 / MAX_GAIN, all channels alike:
    # the lamp's colour stays corrected (a channel capped alone would tint the dim edge), only
    # its brightness is corrected in part there.
    weakest = flat.min(axis=-1, keepdims=True)
    return flat * np.maximum(1.0, (1.0 / MAX_GAIN) / weakest)


def _static_pixels(frames: list[np.ndarray], user: np.ndarray | None,
                   flat: np.ndarray | None, params: AdaptiveParams
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) bool twice: the static pixels (in view and fixed: text, a vehicle part, a
    tether) and the optics' (too dark or saturated to analyse in every sampled frame: a
    vignetted corner, the black outside of a fisheye's circle, a blown-out lamp glare).

    Between two sampled frames in which the scene changed (a tenth of the pixels changed by
    more than ``static_scene_change``) a pixel is *steady* when it changed by at most
    ``static_tolerance`` and differs from both frames' median colour by more than
    ``static_contrast`` (after the flat field): smooth ice is steady too, but looks like the
    scene. A pixel steady in at least ``static_min_share`` of those pairs, or in a stretch of
    them (:func:`_steady_share`: a caption in view for part of the run), is static - but only
    where the scene moved behind it: each object is kept only when the scene round it changed
    while it held still (:func:`_moved_behind`), so a still animal under a still camera,
    whatever else changes in the frame, is no overlay. A moving animal is never steady for
    long at one place. A static mask larger than ``static_max_share`` of the frame must be
    steady in twice ``static_min_share`` of its pairs, or in a stretch twice as long (more
    evidence before that much of the scene is left out). The optics' pixels are
    found first (:func:`_optics_pixels`) and are never static.
    """
    h, w = frames[0].shape[:2]
    sh, sw = grid_size((h, w), params.static_width)
    stack = np.stack([cv2.resize(f, (sw, sh), interpolation=cv2.INTER_AREA) for f in frames])
    stack = stack.astype(np.float32)
    valid = (np.ones((sh, sw), bool) if user is None else
             cv2.resize(user, (sw, sh), interpolation=cv2.INTER_NEAREST) != 0)
    gray = stack @ GREY
    optics = _optics_pixels(gray, valid, params)
    analysed = valid & ~optics
    corrected = stack
    if flat is not None:
        corrected = stack / cv2.resize(flat, (sw, sh), interpolation=cv2.INTER_LINEAR)
    modes = np.stack([np.median(c[analysed if analysed.any() else valid], axis=0)
                      for c in corrected])
    distinct = channel_max(np.abs(corrected - modes[:, None, None, :])) > params.static_contrast
    change = channel_max(np.abs(np.diff(stack, axis=0)))
    # How much the scene changed between two sampled frames, smoothed first: sensor and
    # compression noise and a pixel of jitter are no change of the scene.
    smooth = np.stack([cv2.GaussianBlur(g, (0, 0), 2.0) for g in gray])
    moved = np.abs(np.diff(smooth, axis=0))
    scene = np.array([np.quantile(m[analysed if analysed.any() else valid], 0.9)
                      for m in moved])
    informative = scene > params.static_scene_change
    steady = (change <= params.static_tolerance) & distinct[1:] & distinct[:-1]
    static = _steady_share(steady, informative, params.static_min_share, params.static_min_run)
    if informative.sum() >= 2:
        # A fixed offset from the neighbourhood is its own evidence in every pair (such a
        # pixel follows the scene's brightness, so it is never steady itself).
        offset = _fixed_offset(corrected, params)
        static |= offset
        steady |= offset[None]
    static &= analysed
    edges = None
    if static.any() and informative.sum() >= 2:
        # A blurred edge is a mix of the object and the scene behind it: it changes when the
        # scene moves (in two informative pairs at least), if only a little where the object
        # is nearly opaque; a still scene's own slopes do not change at all.
        mixed = analysed & ((moved[informative] > _MIXED_CHANGE).sum(axis=0) >= 2)
        edges = _fixed_edges(static, corrected, mixed, params)
        static = _moved_behind(static, edges, steady, informative, moved, analysed, params)
        if static.mean() > params.static_max_share:  # more evidence before that much is lost
            static &= _steady_share(steady, informative, min(1.0, 2.0 * params.static_min_share),
                                    2 * params.static_min_run)
        edges = _fixed_edges(static, corrected, mixed, params) if static.any() else None
    else:
        static[:] = False
    if static.any():
        # Did the scene change at all during the sample (the view moved by 2 % of its width,
        # or the scene itself changed)? While the camera only jitters over a still scene, its
        # objects keep still too and nothing tells them from an overlay (a 1-s ROV clip).
        hidden = static | ~analysed if edges is None else static | edges | ~analysed
        hidden = cv2.dilate(hidden.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        rng = np.random.default_rng(0)
        if not any(_view_changed(gray[0], gray[i], hidden, rng, 0.02 * sw,
                                 params.static_scene_change) for i in range(1, len(gray))):
            static[:] = False
    optics_full = (cv2.resize(optics.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
                   .astype(bool))
    if not static.any():
        return np.zeros((h, w), bool), optics_full
    if edges is not None:
        static |= edges
    # A margin of 2 px: a sharp edge's antialiasing, a blurred edge's faint outer part (its
    # slope below static_edge_slope, but still the object blended into the scene). A sharp
    # edge's slope reaches a pixel beyond it, so its margin is 3 px.
    static = cv2.dilate(static.astype(np.uint8), np.ones((5, 5), np.uint8)) & ~optics
    return cv2.resize(static, (w, h), interpolation=cv2.INTER_NEAREST).astype(bool), optics_full


def _optics_pixels(gray: np.ndarray, valid: np.ndarray, params: AdaptiveParams) -> np.ndarray:
    """(h, w) bool: the camera's own pixels with nothing to analyse, whatever the scene does -
    dark (grey below ``optics_dark`` DN) in all but one in fifty sampled frames, in regions
    that hold a corner of the frame, when three or four corners are dark (a vignette is
    symmetric about the lens's axis: its corners, the outside of a fisheye's circle) and the
    region stays out of the middle of the frame, or saturated (grey at least
    ``optics_saturated``) in nine of ten, in a blob at least 5 px across (a lamp's glare blown
    out; white text is strokes). A dark region in the middle of the frame is of the scene (a
    hole in the ice, a shadow); one from an edge, or in one or two corners, is an object in
    view (a rod, a vehicle part: the static mask's, when the scene moves behind it). Grown by
    2 px only over pixels whose median grey is itself dim (below twice
    ``optics_dark``) or bright (above ``optics_saturated`` less its distance from 255): the
    soft edge of a vignette, never the lit scene beside it. Needs two sampled frames."""
    if len(gray) < 2:
        return np.zeros(gray.shape[1:], bool)
    dark = (np.quantile(gray, 0.98, axis=0) < params.optics_dark) & valid
    if dark.any():
        n, labels = cv2.connectedComponents(dark.astype(np.uint8), connectivity=8)
        corners = np.array([labels[0, 0], labels[0, -1], labels[-1, 0], labels[-1, -1]])
        corner = np.zeros(n, bool)
        if np.count_nonzero(corners) >= 3:
            corner[corners] = True
            # Vignetting falls off from the lens's axis: it never reaches the middle of the
            # frame (the ellipse of half its width and height), black water or a shadow may.
            h, w = dark.shape
            yy, xx = np.ogrid[0:h, 0:w]
            middle = ((xx + 0.5 - w / 2) / (w / 4)) ** 2 + ((yy + 0.5 - h / 2) / (h / 4)) ** 2 < 1
            corner[labels[middle]] = False
            corner[0] = False
        dark = corner[labels]
    saturated = (np.quantile(gray, 0.1, axis=0) >= params.optics_saturated) & valid
    if saturated.any():
        # A glare is a blob; burned-in white text is strokes (a few px wide at static_width),
        # in view and fixed: the static mask's.
        n, labels = cv2.connectedComponents(saturated.astype(np.uint8), connectivity=8)
        blob = np.zeros(n, bool)
        blob[labels[cv2.erode(saturated.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0]] = True
        blob[0] = False
        saturated = blob[labels]
    optics = dark | saturated
    if not optics.any():
        return optics
    median = np.median(gray, axis=0)
    near = (median < 2.0 * params.optics_dark) | (
        median > params.optics_saturated - (255.0 - params.optics_saturated))
    grown = cv2.dilate(optics.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    return optics | (grown & near & valid)


# A stretch of 2 x static_min_run informative pairs in a row shows a pixel static when it is
# steady in this share of them (a moving animal is steady in one or two pairs at one place).
_STRETCH_SHARE = 0.6
# A pixel changed between two sampled frames when its grey, smoothed over 2 px, changed by more
# than this, DN: smoothed, compression and sensor noise stay well below it; the blurred edge of
# an object the scene moves behind changes by its transparency times the scene's change.
_MIXED_CHANGE = 2.0
# The scene moved round a static object when a tenth of its ring changed (as the whole frame
# is judged), by half static_scene_change: a ring is a few hundred pixels, and smooth water
# moving past changes little at most of them.
_RING_QUANTILE = 0.9


def _moved_behind(static: np.ndarray, edges: np.ndarray, steady: np.ndarray,
                  informative: np.ndarray, moved: np.ndarray, analysed: np.ndarray,
                  params: AdaptiveParams) -> np.ndarray:
    """The pixels of ``static`` whose object - a connected region of ``static`` and its
    blurred ``edges`` - was steady while the scene round it moved: in at least half of the
    informative pairs in which most of the object was steady, and in two or more, its ring
    (the analysed pixels within 4 px, neither static nor edge) changed, smoothed, by more than
    half ``static_scene_change`` at a tenth of its pixels (``moved``: each pair's smoothed
    absolute change). Something that
    stays at one place because the camera and it are both still has a still ring, so nothing
    tells it from the scene; text over a moving scene has a moving one."""
    objects = static | edges
    n, labels, stats, _ = cv2.connectedComponentsWithStats(objects.astype(np.uint8), 8)
    h, w = static.shape
    kept = np.zeros_like(static)
    reach = 4
    kernel = np.ones((2 * reach + 1, 2 * reach + 1), np.uint8)
    for i in range(1, n):
        x, y, bw, bh, _ = stats[i]
        y0, x0 = max(0, y - reach), max(0, x - reach)
        y1, x1 = min(h, y + bh + reach), min(w, x + bw + reach)
        own = labels[y0:y1, x0:x1] == i
        mine = own & static[y0:y1, x0:x1]
        ring = ((cv2.dilate(own.astype(np.uint8), kernel) > 0) & ~objects[y0:y1, x0:x1]
                & analysed[y0:y1, x0:x1])
        if not ring.any() or not mine.any():
            continue
        around = moved[:, y0:y1, x0:x1][:, ring]
        ring_moved = np.quantile(around, _RING_QUANTILE, axis=1) > 0.5 * params.static_scene_change
        held = informative & (steady[:, y0:y1, x0:x1][:, mine].mean(axis=1) >= 0.5)
        behind = np.count_nonzero(held & ring_moved)
        if behind >= 2 and 2 * behind >= np.count_nonzero(held):
            kept[y0:y1, x0:x1] |= mine
    return kept


def _fixed_offset(corrected: np.ndarray, params: AdaptiveParams) -> np.ndarray:
    """(h, w) bool: pixels whose colour keeps one offset from their neighbourhood in most
    sampled frames while the scene changes - a defective sensor row or column, a tinted
    margin the encoder adds. Such a pixel follows the scene's brightness, so it is not steady
    itself, but its difference from the pixels around it (a 3 x 3 median) is the same frame
    after frame: its median over the sample is beyond ``static_contrast`` in some channel and
    beyond 3 robust spreads of itself. Scene content (a moving animal, texture) has no fixed
    offset at one place."""
    # Mirrored at the frame's edge (not replicated): an edge row's neighbours are the rows
    # inside, so a defective edge row is not its own neighbourhood.
    around = np.stack([cv2.medianBlur(cv2.copyMakeBorder(c, 1, 1, 1, 1, cv2.BORDER_REFLECT_101),
                                      3)[1:-1, 1:-1] for c in corrected])
    offset = corrected - around
    median = np.median(offset, axis=0)
    spread = _MAD_TO_SD * np.median(np.abs(offset - median), axis=0)
    return ((np.abs(median) > params.static_contrast) & (np.abs(median) > 3.0 * spread)).any(
        axis=-1)


def _fixed_edges(static: np.ndarray, corrected: np.ndarray, valid: np.ndarray,
                 params: AdaptiveParams) -> np.ndarray:
    """(h, w) bool: the static regions' own edges, not static themselves: the valid pixels
    joined to a static region (8-connected) through pixels whose grey slope keeps one direction
    and steepness over the sample - its median gradient (per component, over the sampled
    frames) is steeper than ``static_edge_slope`` DN per pixel. An out-of-focus object (a
    buoy's instrument string) has a dark core that is steady and a blurred edge that is a mix
    of the object and the scene, so it follows the scene's brightness and is never steady
    itself - but its slope is there in every frame; so is a thin end fainter than
    ``static_contrast``. Scene texture moving past has no fixed slope at one place, and only
    what is joined to a region already static grows."""
    grey = corrected @ GREY
    gx = np.median(np.stack([cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3) for g in grey]), axis=0)
    gy = np.median(np.stack([cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3) for g in grey]), axis=0)
    # Sobel's 3 x 3 kernel weighs a slope of 1 DN per pixel as 8
    edge = (np.hypot(gx, gy) > 8.0 * params.static_edge_slope) & valid
    edge &= ~static
    if not edge.any():
        return edge
    _, labels = cv2.connectedComponents((edge | static).astype(np.uint8), connectivity=8)
    joined = np.zeros(labels.max() + 1, bool)
    joined[labels[static]] = True
    return joined[labels] & edge


def _steady_share(steady: np.ndarray, informative: np.ndarray, min_share: float,
                  min_run: int) -> np.ndarray:
    """(h, w) bool: pixels steady in at least ``min_share`` of the ``informative`` pairs, or
    in a stretch of them: in ``_STRETCH_SHARE`` of some 2 x ``min_run`` informative pairs in a
    row (a caption shown for part of the run, in view for several sampled pairs on end while
    the scene moves behind it; its anti-aliased strokes blend with the scene, so they are not
    steady in every pair); needs two such pairs."""
    if informative.sum() < 2:
        return np.zeros(steady.shape[1:], bool)
    used = steady[informative]
    enough = used.mean(axis=0) >= min_share
    window = 2 * min_run
    if len(used) > window:
        counts = np.cumsum(used, axis=0, dtype=np.int16)
        counts = np.concatenate([np.zeros((1, *used.shape[1:]), np.int16), counts])
        best = (counts[window:] - counts[:-window]).max(axis=0)
        enough |= best >= np.ceil(_STRETCH_SHARE * window)
    return enough


def _view_changed(a: np.ndarray, b: np.ndarray, hidden: np.ndarray,
                  rng: np.random.Generator, shift_px: float, min_change: float) -> bool:
    """Did the scene change between two grey frames, leaving out their ``hidden`` (static or
    invalid) pixels: did the view shift by ``shift_px`` or more, change beyond recognition, or
    still differ by more than ``min_change`` DN on average once aligned (a fixed camera over
    ice that changes)? Jitter of a pixel or two, sensor noise and marine snow are no change.
    Hidden pixels are filled with noise drawn anew for each frame: they favour no shift."""
    if hidden.all():
        return False  # nothing left to compare
    frames = []
    for g in (a, b):
        g = g.copy()
        shown = g[~hidden]
        g[hidden] = rng.normal(shown.mean(), shown.std() + 1.0, int(hidden.sum()))
        frames.append(g.astype(np.float32))
    window = cv2.createHanningWindow(a.shape[::-1], cv2.CV_32F)
    (dx, dy), response = cv2.phaseCorrelate(frames[0], frames[1], window)
    if response < _MIN_CORRELATION or np.hypot(dx, dy) >= shift_px:
        return True
    shift = np.float32([[1, 0, -dx], [0, 1, -dy]])
    aligned = cv2.warpAffine(b.astype(np.float32), shift, a.shape[::-1],
                             flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    # Compared smoothed: fine texture differs after any sub-pixel shift and compression.
    diff = cv2.GaussianBlur(a.astype(np.float32) - aligned, (0, 0), 2.0)
    m = int(np.ceil(max(abs(dx), abs(dy)))) + 6
    keep = ~hidden[m:-m, m:-m]
    return float(np.abs(diff[m:-m, m:-m])[keep].mean()) > min_change


def _scene_kinds(desc: np.ndarray, radius: float, max_kinds: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """k-means on the frames' descriptors, adding the farthest frame as a new kind until every
    frame lies within ``radius`` of its kind's centre (or ``max_kinds`` is reached)."""
    centres = np.median(desc, axis=0)[None]
    while True:
        for _ in range(20):
            dist = np.linalg.norm(desc[:, None] - centres[None], axis=-1)
            labels = dist.argmin(axis=1)
            new = np.stack([np.median(desc[labels == k], axis=0) if (labels == k).any()
                            else centres[k] for k in range(len(centres))])
            if np.allclose(new, centres):
                break
            centres = new
        dist = np.linalg.norm(desc - centres[labels], axis=-1)
        if dist.max() <= radius or len(centres) >= max_kinds:
            break
        centres = np.vstack([centres, desc[dist.argmax()]])
    # Drop kinds left without frames; number kinds by first appearance in the sample.
    order = list(dict.fromkeys(labels.tolist()))
    remap = {old: new for new, old in enumerate(order)}
    return centres[order], np.array([remap[v] for v in labels.tolist()], np.int64)


def _border_sides(grid: tuple[int, int]) -> np.ndarray:
    """(gh, gw) int: the side of the frame (0 top, 1 bottom, 2 left, 3 right) whose border a
    cell is in (the nearest edge, relative to the grid's height or width), -1 inside."""
    gh, gw = grid
    y, x = np.mgrid[0:gh, 0:gw]
    rel = np.stack([(y + 0.5) / gh, (gh - y - 0.5) / gh, (x + 0.5) / gw, (gw - x - 0.5) / gw])
    side = rel.argmin(axis=0)
    return np.where(rel.min(axis=0) < _BORDER_SHARE, side, -1)


def _background_modes(cells: list[CellGrid], params: AdaptiveParams, *, border: bool = False):
    """The background modes of one scene kind: (mean, cov, texture (centre, below, above),
    share, shading (centre, above), lightness spreads (below, above), thin lines' contrast
    (centre, above)).

    As few modes as explain the kind's sampled cells: one robust Gaussian first, more (k-means
    in colour and texture) only while over 5 % of the cells lie beyond 3 standard deviations of
    every mode's core (its trimmed Gaussian, before the tails are widened: a second cloud of
    fewer cells than ``min_mode_share`` - a coral the camera stays on for the whole clip - is
    no tail of the background). Splitting a unimodal cloud would leave its tails to narrow
    modes, and make the ordinary extremes of the background novel.

    ``border``: too few frames to learn from (fewer than ``FEW_FRAMES``); the modes are fitted
    on the cells of the frames' border (:func:`_border_sides`), each side of each frame taken
    as a frame of its own - a salient object (up to a quarter of the view) is mostly inside,
    and one that reaches an edge fills one or two sides' tails, not the typical side's - and a
    mode must hold ``min_mode_share`` of two sides or more.
    """
    use = [c.valid for c in cells]
    group = [np.zeros(c.valid.shape, np.int64) for c in cells]
    if border:
        edge = _border_sides(cells[0].valid.shape)
        if all(np.count_nonzero(c.valid & (edge >= 0)) >= 200 for c in cells):
            use = [c.valid & (edge >= 0) for c in cells]
            group = [edge] * len(cells)
        else:
            border = False  # too little of the border is analysed: the whole frames
    lab = np.concatenate([c.lab[u] for c, u in zip(cells, use)]).astype(np.float64)
    tex = np.concatenate([c.tex[u] for c, u in zip(cells, use)]).astype(np.float64)
    shade = np.concatenate([c.steepness[u] for c, u in zip(cells, use)]).astype(np.float64)
    line = np.concatenate([np.abs(cell_lines(c)[u]) for c, u in zip(cells, use)]
                          ).astype(np.float64)
    frame = np.concatenate([4 * i + g[u] for i, (g, u) in enumerate(zip(group, use))])
    if len(lab) > 60000:  # an even subsample: deterministic, and enough for a few modes
        keep = np.linspace(0, len(lab) - 1, 60000).astype(np.int64)
        lab, tex, shade, line, frame = lab[keep], tex[keep], shade[keep], line[keep], frame[keep]
    feats = np.column_stack([lab, KIND_TEXTURE_WEIGHT * tex]).astype(np.float32)
    best = None
    for k in range(1, max(1, min(params.max_modes, len(feats) // 50)) + 1):
        if k > 1:
            cv2.setRNGSeed(0)
            criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, _KMEANS_ROUNDS,
                        _KMEANS_EPS)
            _, labels, _ = cv2.kmeans(feats, k, None, criteria, 1, cv2.KMEANS_PP_CENTERS)
            labels = labels.ravel()
        else:
            labels = np.zeros(len(feats), np.int64)
        modes, dist = _fit_modes(lab, tex, shade, line, frame, labels, k, params,
                                 sides=border)
        best = modes
        if np.mean(dist > _MODE_OUTLIER_SD) < _MODE_OUTLIER_SHARE:
            break
    return best


# Consistency factor of a covariance estimated from the cells within 3 standard deviations in
# 3-D (chi-square: P(chi2_3 <= 9) / P(chi2_5 <= 9)): the trimmed cloud is narrower than the mode.
_TRIM_D2, _TRIM_FACTOR = 9.0, 0.9707 / 0.8909
_Z99 = 2.3263  # standard normal quantile of 0.99
# Tails are compared with a Gaussian's at these quantiles (chi-square, 3 degrees of freedom).
_TAIL_Q, _TAIL_CHI2 = [0.95], np.array([7.8147])


def _typical_quantiles(values: np.ndarray, frame: np.ndarray, q: list[float]) -> np.ndarray:
    """The median over sampled frames (those holding at least 50 of the values) of each
    frame's quantiles ``q`` of ``values``; the pooled quantiles when no frame holds that many."""
    ids, counts = np.unique(frame, return_counts=True)
    per = [np.quantile(values[frame == f], q) for f in ids[counts >= 50]]
    return np.median(per, axis=0) if per else np.quantile(values, q)


def _sides_held(frame: np.ndarray, member: np.ndarray, min_share: float) -> int:
    """How many of the groups ``frame`` (the frames' sides) hold ``min_share`` of ``member``."""
    ids = np.unique(frame)
    return int(sum(member[frame == f].mean() >= min_share for f in ids))


def _fit_modes(lab, tex, shade, line, frame, labels, k, params: AdaptiveParams, *,
               sides: bool = False):
    floor = params.colour_floor ** 2 * np.eye(3)
    # A line's contrast is a difference of the means of LINE_HALF cells and of twice as
    # many: with the colour floor's noise in each cell, its spread is at least this.
    line_floor = params.colour_floor * np.sqrt(1.5 / LINE_HALF)
    shares = np.bincount(labels, minlength=k) / len(labels)
    modes = []
    dist = np.full(len(lab), np.inf)
    for m in np.argsort(-shares, kind="stable"):
        if shares[m] < params.min_mode_share and modes:
            continue
        if sides and modes and _sides_held(frame, labels == m, params.min_mode_share) < 2:
            continue  # an object reaching into one side of the border
        x, t, sh, li = lab[labels == m], tex[labels == m], shade[labels == m], line[labels == m]
        keep = np.ones(len(x), bool)
        for _ in range(3):  # trimmed estimate: the anomalies in the sample do not widen it
            mean = np.median(x[keep], axis=0)
            cov = np.cov(x[keep].T) * _TRIM_FACTOR if keep.sum() > 3 else np.zeros((3, 3))
            cov = cov + floor
            diff = x - mean
            d2 = np.einsum("ni,ij,nj->n", diff, np.linalg.inv(cov), diff)
            keep = d2 < _TRIM_D2
        # Heavy tails: widen the mode until, in its typical sampled frame, 95 % of the frame's
        # cells lie within the Gaussian's 95 % (a Gaussian is left as it is). Judged frame by
        # frame and the median taken: a large anomaly (an algae patch filling a fifth of a
        # frame) fills a few sampled frames, not most of them, and must not widen the mode.
        widen = float(np.max(_typical_quantiles(d2, frame[labels == m], _TAIL_Q) / _TAIL_CHI2))
        core = cov
        if widen > 1.0:
            cov = cov * widen
            keep = d2 / widen < _TRIM_D2
        # Texture: the median and a spread on each side from the 1st and 99th percentiles
        # (log gradient energy is skewed, and its tails are the background's own).
        lo, t_c, hi = (float(v) for v in np.quantile(t[keep], [0.01, 0.5, 0.99]))
        below = float(np.hypot((t_c - lo) / _Z99, params.texture_floor))
        above = float(np.hypot((hi - t_c) / _Z99, params.texture_floor))
        # Shading: only a steeper slope than the background's is novel (its 99th percentile).
        s_c, s_hi = (float(v) for v in np.quantile(sh[keep], [0.5, 0.99]))
        s_above = float(np.hypot((s_hi - s_c) / _Z99, params.shading_floor))
        # Thin lines: only a stronger contrast than the background's own (its 99th percentile).
        line_c, line_hi = (float(v) for v in np.quantile(li[keep], [0.5, 0.99]))
        line_above = float(np.hypot((line_hi - line_c) / _Z99, line_floor))
        # Lightness is skewed too: lit crystals and facets of the ice make a long light tail,
        # shadows a dark one. Each side's spread from the 1st and 99th percentiles of the
        # mode's cells in its typical sampled frame (never narrower than the covariance's).
        sd = float(np.sqrt(cov[0, 0]))
        l_lo, l_hi = _typical_quantiles(x[:, 0], frame[labels == m], [0.01, 0.99])
        light = np.array([max(sd, (mean[0] - l_lo) / _Z99), max(sd, (l_hi - mean[0]) / _Z99)])
        modes.append((mean, cov, (t_c, below, above), float(shares[m]), (s_c, s_above), light,
                      (line_c, line_above)))
        # Whether more modes are needed is judged by the mode's core, before its tails are
        # widened: a second cloud (a coral the camera stays on) fills the typical frame's tail
        # as a heavy tail would, and widening would explain it away. Lightness is judged by
        # its spread on each side (the lit and shaded tails are the background's own).
        diff = lab - mean
        diff[:, 0] *= lightness_factor(diff[:, 0], float(np.sqrt(core[0, 0])), light)
        d_col = np.sqrt(np.einsum("ni,ij,nj->n", diff, np.linalg.inv(core), diff))
        d_tex = np.where(tex > t_c, (tex - t_c) / above, (t_c - tex) / below)
        dist = np.minimum(dist, np.maximum(d_col, d_tex))
    return modes, dist
