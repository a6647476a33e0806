"""The hue algorithms' fast paths give what the whole-frame OpenCV formulation gives.

``hue_planes`` counts and boxes the non-ice pixels in one pass, the histogram is counted in
numba, and the closing and labelling run on the raw mask's bounding box only; each is compared
here with the straightforward whole-frame computation.
"""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from icemap.config import ColorParams, HueAnomalyParams
from icemap.core.color import (_circular_mean_hue, _hue_anomalies, hue_histogram, hue_peak_mask,
                               hue_planes)
from icemap.core.results import Detection

KERNEL = np.ones((3, 3), np.uint8)


def direct_mean_hue(hues):
    """The circular mean hue computed pixel by pixel (no look-up table)."""
    if hues.size == 0:
        return float("nan")
    angle = hues.astype(np.float64) * (2 * np.pi / 180.0)
    mean = np.arctan2(np.sin(angle).mean(), np.cos(angle).mean())
    return float(np.round((mean * 180.0 / (2 * np.pi)) % 180.0, 3))


def whole_frame(planes, method, params):
    """The closing, labelling and detections computed on the whole frame."""
    raw = hue_peak_mask(planes, params) if method == "hue-peaks" else planes.nonice
    if not cv2.countNonZero(raw):
        return ()
    it = params.morph_iterations
    grown = cv2.dilate(raw, KERNEL, iterations=it)
    closed = cv2.erode(grown, KERNEL, iterations=it, borderType=cv2.BORDER_CONSTANT,
                       borderValue=255)
    if planes.valid is not None:
        closed = cv2.bitwise_and(closed, closed, mask=planes.valid)
    n, labels, stats, centroids = cv2.connectedComponentsWithStatsWithAlgorithm(
        closed, 8, cv2.CV_32S, cv2.CCL_GRANA)
    found = []
    for i in range(1, n):
        x, y, w, h, area = (int(v) for v in stats[i])
        if area <= params.min_area_fraction * planes.area:
            continue
        box = (slice(y, y + h), slice(x, x + w))
        own = (labels[box] == i) & (raw[box] != 0)
        found.append(Detection(
            method=method, x0=x, y0=y, x1=x + w, y1=y + h, cx=float(centroids[i, 0]),
            cy=float(centroids[i, 1]), area_px=area, score=float(own.sum() / area),
            extra={"mean_hue": direct_mean_hue(planes.hue[box][own])}))
    found.sort(key=lambda det: (det.y0, det.x0))
    return tuple(found)


def blob_frame(seed, shape=(97, 131)):
    """Blue ice with a few coloured blobs and specks, some on the frame's edges."""
    rng = np.random.default_rng(seed)
    frame = np.empty(shape + (3,), np.uint8)
    frame[:] = (200, 90, 20)
    frame = np.clip(frame + rng.normal(0, 6, frame.shape), 0, 255).astype(np.uint8)
    colours = [(0, 220, 230), (40, 40, 220), (200, 60, 200), (30, 200, 60)]
    for _ in range(int(rng.integers(1, 7))):
        x, y = int(rng.integers(-5, shape[1] + 5)), int(rng.integers(-5, shape[0] + 5))
        r = int(rng.integers(1, 12))
        cv2.circle(frame, (x, y), r, colours[int(rng.integers(0, 4))], -1)
    for _ in range(int(rng.integers(0, 20))):  # single pixels
        frame[int(rng.integers(0, shape[0])), int(rng.integers(0, shape[1]))] = colours[0]
    return frame


def random_mask(seed, shape):
    rng = np.random.default_rng(seed)
    mask = np.ones(shape, np.uint8)
    x, y = int(rng.integers(0, shape[1])), int(rng.integers(0, shape[0]))
    mask[y:, :x] = 0
    return mask if rng.random() < 0.5 else None


@settings(max_examples=120, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["hue-peaks", "hue-threshold"]),
       st.sampled_from([0, 1, 4, 6]), st.sampled_from([0.0, 0.0003, 0.002]))
def test_box_limited_closing_equals_whole_frame(seed, method, iterations, min_area):
    frame = blob_frame(seed)
    mask = random_mask(seed, frame.shape[:2])
    valid = None if mask is None else mask
    planes = hue_planes(frame, valid, ColorParams())
    params = HueAnomalyParams(morph_iterations=iterations, min_area_fraction=min_area)
    assert _hue_anomalies(planes, method, params) == whole_frame(planes, method, params)


@pytest.mark.parametrize("seed", range(6))
def test_planes_equal_the_opencv_formulation(seed):
    frame = blob_frame(seed, (64, 90))
    valid = random_mask(seed + 1, frame.shape[:2])
    params = ColorParams()
    planes = hue_planes(frame, valid, params)
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    counted = cv2.inRange(hsv, (0, params.min_saturation, params.min_value), (255, 255, 255))
    if valid is not None:
        counted = cv2.bitwise_and(counted, counted, mask=valid)
    hue = hsv[:, :, 0].copy()
    blue = cv2.inRange(hue, params.hue_low, params.hue_high)
    nonice = cv2.bitwise_and(counted, cv2.bitwise_not(blue))
    np.testing.assert_array_equal(planes.hue, hue)
    np.testing.assert_array_equal(planes.counted, counted)
    np.testing.assert_array_equal(planes.nonice, nonice)
    assert planes.n_nonice == cv2.countNonZero(nonice)
    if planes.n_nonice:
        x, y, w, h = cv2.boundingRect(nonice)
        assert planes.nonice_box == (x, y, x + w, y + h)
    hist = cv2.calcHist([hue], [0], counted, [180], [0, 180]).ravel().astype(float) / planes.area
    np.testing.assert_array_equal(hue_histogram(planes), hist)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 179), min_size=1, max_size=3000), st.integers(0, 179))
def test_mean_hue_by_table_equals_pixel_by_pixel(hues, shift):
    hues = (np.array(hues, np.uint8) + shift) % 180
    assert _circular_mean_hue(hues) == direct_mean_hue(hues)
    assert _circular_mean_hue(np.repeat(hues, 7)) == direct_mean_hue(np.repeat(hues, 7))
