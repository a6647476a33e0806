"""Hue-based algorithms: the non-ice colour estimate (paper III.C, Fig. 4) and hue anomaly
detection by histogram peaks or by blue thresholding (paper III.D, Fig. 5)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numba
import numpy as np

from icemap.config import ColorParams, HueAnomalyParams
from icemap.core.results import Detection
from icemap.core.validate import check_frame, check_mask, valid_area

if TYPE_CHECKING:
    from icemap.core.frame import FrameContext

__all__ = ["HuePlanes", "hue_anomalies", "hue_histogram", "hue_peak_mask", "hue_peaks_method",
           "hue_planes", "hue_threshold_method", "nonice_fraction", "nonice_pct_of", "peak_hues"]

_KERNEL = np.ones((3, 3), np.uint8)


@dataclass(frozen=True, eq=False)
class HuePlanes:
    """The HSV planes of a frame and the pixels whose hue counts, computed once per frame."""

    hue: np.ndarray       # (H, W) uint8, OpenCV 0..179
    counted: np.ndarray   # (H, W) uint8 0/255: valid and chromatic (greys have no hue)
    nonice: np.ndarray    # (H, W) uint8 0/255: counted and outside the blue band
    valid: np.ndarray | None
    area: int             # valid pixels: the image area of every percentage
    n_nonice: int = 0     # non-zero pixels of ``nonice``
    nonice_box: tuple = (0, 0, 0, 0)  # their bounding box x0, y0, x1, y1 (empty: all 0)


@numba.njit(cache=True, nogil=True)
def _nonice_mask(hue, counted, lo, hi, out):
    # out = counted where the hue is outside lo..hi, else 0; returns the number of such pixels.
    rows, cols = hue.shape
    n = 0
    for y in range(rows):
        h = hue[y]
        c = counted[y]
        o = out[y]
        row_n = 0
        for x in range(cols):
            m = c[x] & (np.uint8(255) * ((h[x] < lo) | (h[x] > hi)))
            o[x] = m
            row_n += m != 0
        n += row_n
    return n


def _box(mask: np.ndarray, n: int) -> tuple[int, int, int, int]:
    """Bounding box x0, y0, x1, y1 of the non-zero pixels (all 0 when there are none)."""
    if not n:
        return (0, 0, 0, 0)
    x, y, w, h = cv2.boundingRect(mask)
    return (x, y, x + w, y + h)


def hue_planes(frame: np.ndarray, valid: np.ndarray | None, params: ColorParams) -> HuePlanes:
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    lo = (0, params.min_saturation, params.min_value)
    counted = cv2.inRange(hsv, lo, (255, 255, 255))
    if valid is not None:
        counted = cv2.bitwise_and(counted, counted, mask=valid)
    hue = cv2.extractChannel(hsv, 0)
    # Non-ice: hue below the band's low end or above its high end (paper Fig. 4).
    nonice = np.empty_like(hue)
    n = int(_nonice_mask(hue, counted, np.uint8(params.hue_low), np.uint8(params.hue_high),
                         nonice))
    return HuePlanes(hue=hue, counted=counted, nonice=nonice, valid=valid,
                     area=valid_area(valid, frame.shape[:2]), n_nonice=n,
                     nonice_box=_box(nonice, n))


def nonice_fraction(frame: np.ndarray, /, *, mask: np.ndarray | None = None,
                    params: ColorParams = ColorParams()) -> float:
    """Percentage of the valid image area whose hue lies outside the blue ice band.

    Parameters
    ----------
    frame : (H, W, 3) uint8 BGR array
    mask : (H, W) array, optional
        Valid pixels (non-zero).
    params : ColorParams
        Blue band ``hue_low..hue_high`` (paper: 82..151, inclusive); pixels with saturation
        below ``min_saturation`` or value below ``min_value`` are achromatic and not counted
        (icemap's choice; set both to 0 for the paper's literal pseudo code).

    Returns
    -------
    float
        ``nonice_pct``, 0..100.

    Examples
    --------
    >>> blue = np.zeros((10, 10, 3), np.uint8); blue[:] = (200, 80, 20)
    >>> nonice_fraction(blue)
    0.0
    """
    check_frame(frame)
    valid = check_mask(mask, frame.shape[:2])
    return nonice_pct_of(hue_planes(frame, valid, params))


def nonice_pct_of(planes: HuePlanes) -> float:
    """The non-ice share of the valid area, %, from planes already computed."""
    return 100.0 * planes.n_nonice / planes.area


@numba.njit(cache=True, nogil=True)
def _hue_counts(hue, counted):
    # Four interleaved histograms break the store-to-load chain of repeated hues; uncounted
    # pixels go to bin 255.
    counts = np.zeros((4, 256), np.int64)
    rows, cols = hue.shape
    for y in range(rows):
        h = hue[y]
        c = counted[y]
        for x in range(cols):
            counts[x & 3, h[x] if c[x] else 255] += 1
    return counts[0, :180] + counts[1, :180] + counts[2, :180] + counts[3, :180]


def hue_histogram(planes: HuePlanes) -> np.ndarray:
    """180-bin histogram of the counted pixels' hues, normalised by the valid image area."""
    return _hue_counts(planes.hue, planes.counted).astype(np.float64) / planes.area


def peak_hues(hist: np.ndarray, params: HueAnomalyParams = HueAnomalyParams()) -> np.ndarray:
    """Hues selected by the local-maximum rule (paper Fig. 5), as a (180,) bool array.

    A bin ``i`` in 1..178, outside the band-stop ``stop_low..stop_high``, whose value lies within
    ``[min_peak_fraction, max_peak_fraction]`` and is strictly greater than both neighbours is a
    peak. The peak and each neighbour that is itself outside the band-stop and not 0 or 179 are
    selected.
    """
    hist = np.asarray(hist, np.float64)
    if hist.shape != (180,):
        raise ValueError(f"hist must have 180 bins, got shape {hist.shape}")
    i = np.arange(180)
    eligible = (i >= 1) & (i <= 178) & ((i < params.stop_low) | (i > params.stop_high))
    inner = np.zeros(180, bool)
    inner[1:-1] = (hist[1:-1] > hist[:-2]) & (hist[1:-1] > hist[2:])
    peaks = (eligible & inner & (hist <= params.max_peak_fraction)
             & (hist >= params.min_peak_fraction))
    selected = peaks.copy()
    selected[:-1] |= peaks[1:]
    selected[1:] |= peaks[:-1]
    return selected & eligible


def hue_anomalies(frame: np.ndarray, /, *, method: str = "hue-peaks",
                  mask: np.ndarray | None = None, color: ColorParams = ColorParams(),
                  params: HueAnomalyParams = HueAnomalyParams()) -> tuple[Detection, ...]:
    """Connected groups of anomalous hue: ``hue-peaks`` (local maximum) or ``hue-threshold``.

    Parameters
    ----------
    frame : (H, W, 3) uint8 BGR array
    method : {"hue-peaks", "hue-threshold"}
        ``hue-peaks``: pixels of the histogram's peak hues (:func:`peak_hues`);
        ``hue-threshold``: the non-ice pixels of :func:`nonice_fraction`.
    mask : (H, W) array, optional
        Valid pixels (non-zero).
    color : ColorParams
        Which pixels count (chromatic, valid) and the blue band.
    params : HueAnomalyParams
        The mask is dilated then eroded ``morph_iterations`` times (3x3), split into 8-connected
        components, and components larger than ``min_area_fraction`` of the image are kept.

    Returns
    -------
    tuple of Detection
        One per component, ordered by position; ``area_px`` is the component's pixel count,
        ``score`` the share of its pixels that are of anomalous hue themselves (not filled in
        by the morphology), ``extra["mean_hue"]`` the circular mean hue of those pixels.
    """
    check_frame(frame)
    if method not in ("hue-peaks", "hue-threshold"):
        raise ValueError(f"method {method!r} is invalid: use 'hue-peaks' or 'hue-threshold'")
    valid = check_mask(mask, frame.shape[:2])
    planes = hue_planes(frame, valid, color)
    return _hue_anomalies(planes, method, params)


def hue_peaks_method(ctx: FrameContext) -> tuple[Detection, ...]:
    """The ``hue-peaks`` method on one frame (:func:`hue_anomalies`)."""
    return _hue_anomalies(ctx.planes, "hue-peaks", ctx.config.hue)


def hue_threshold_method(ctx: FrameContext) -> tuple[Detection, ...]:
    """The ``hue-threshold`` method on one frame (:func:`hue_anomalies`)."""
    return _hue_anomalies(ctx.planes, "hue-threshold", ctx.config.hue)


def hue_peak_mask(planes: HuePlanes, params: HueAnomalyParams) -> np.ndarray:
    return _peak_mask(planes, params)[0]


def _peak_mask(planes: HuePlanes, params: HueAnomalyParams):
    # The mask of the peak hues, its pixel count and bounding box.
    lut = np.zeros(256, np.uint8)
    lut[:180][peak_hues(hue_histogram(planes), params)] = 255
    if not lut.any():
        return np.zeros_like(planes.hue), 0, (0, 0, 0, 0)
    out = cv2.LUT(planes.hue, lut)
    cv2.bitwise_and(out, planes.counted, dst=out)
    n = cv2.countNonZero(out)
    return out, n, _box(out, n)


def _hue_anomalies(planes: HuePlanes, method: str, params: HueAnomalyParams
                   ) -> tuple[Detection, ...]:
    if method == "hue-peaks":
        raw, n_raw, (bx0, by0, bx1, by1) = _peak_mask(planes, params)
    else:
        raw, n_raw, (bx0, by0, bx1, by1) = planes.nonice, planes.n_nonice, planes.nonice_box
    if not n_raw:
        return ()
    # The closing and the labelling only see the raw pixels' bounding box, grown by twice the
    # closing's reach: beyond it the closed mask is 0 whether computed there or not (the dilation
    # reaches ``it`` px out, and any pixel the erosion's border could touch is farther than that
    # from every raw pixel). The box starts on even coordinates, so the labelling's 2x2 blocks
    # line up with the whole frame's and components are numbered as on the whole frame.
    it = params.morph_iterations
    rows, cols = raw.shape
    x0, y0 = max(bx0 - 2 * it, 0) & ~1, max(by0 - 2 * it, 0) & ~1
    x1, y1 = min(bx1 + 2 * it, cols), min(by1 + 2 * it, rows)
    roi = (slice(y0, y1), slice(x0, x1))
    raw = raw[roi]
    grown = cv2.dilate(raw, _KERNEL, iterations=it)
    closed = cv2.erode(grown, _KERNEL, iterations=it,
                       borderType=cv2.BORDER_CONSTANT, borderValue=255)
    if planes.valid is not None:
        closed = cv2.bitwise_and(closed, closed, mask=planes.valid[roi])
    n, labels, stats, centroids = cv2.connectedComponentsWithStatsWithAlgorithm(
        closed, 8, cv2.CV_32S, cv2.CCL_GRANA)
    min_area = params.min_area_fraction * planes.area
    hue = planes.hue[roi]
    found = []
    for i in range(1, n):
        x, y, w, h, area = (int(v) for v in stats[i])
        if area <= min_area:
            continue
        box = (slice(y, y + h), slice(x, x + w))
        own = (labels[box] == i) & (raw[box] != 0)
        hues = hue[box][own]
        # OpenCV's centroid is the pixel coordinates' integer sum / area: recover the sum in
        # the box, shift it to frame coordinates and divide again, for the same double.
        sum_x = np.rint(centroids[i, 0] * area) + x0 * area
        sum_y = np.rint(centroids[i, 1] * area) + y0 * area
        found.append(Detection(
            method=method, x0=x + x0, y0=y + y0, x1=x + x0 + w, y1=y + y0 + h,
            cx=float(sum_x / area), cy=float(sum_y / area), area_px=area,
            score=float(own.sum() / area), extra=dict(mean_hue=_circular_mean_hue(hues))))
    found.sort(key=lambda det: (det.y0, det.x0))
    return tuple(found)


# Sine and cosine of each OpenCV hue's angle, looked up instead of computed per pixel.
_HUE_ANGLE = np.arange(180) * (2 * np.pi / 180.0)
_HUE_SIN, _HUE_COS = np.sin(_HUE_ANGLE), np.cos(_HUE_ANGLE)


def _circular_mean_hue(hues: np.ndarray) -> float:
    """Mean of OpenCV hues (integers 0..179) on their 180-step circle (so 175 and 5 average to
    0, not 90)."""
    if hues.size == 0:
        return float("nan")
    hues = np.asarray(hues).astype(np.intp, copy=False)
    mean = np.arctan2(_HUE_SIN[hues].mean(), _HUE_COS[hues].mean())
    return float(np.round((mean * 180.0 / (2 * np.pi)) % 180.0, 3))
