"""Non-ice colour estimate and hue anomaly detection on frames whose answer is known by hand."""

import cv2
import numpy as np
import pytest

from icemap.config import ColorParams, HueAnomalyParams
from icemap.core.color import hue_anomalies, nonice_fraction, peak_hues

BLUE = (200, 90, 20)      # BGR: hue ~ 104, well inside 82..151
YELLOW = (0, 220, 230)    # hue ~ 30


def solid(color, h=100, w=200):
    frame = np.zeros((h, w, 3), np.uint8)
    frame[:] = color
    return frame


def hue_of(color):
    return int(cv2.cvtColor(np.uint8([[color]]), cv2.COLOR_BGR2HSV)[0, 0, 0])


def test_test_colours_have_the_hues_we_think():
    assert 82 <= hue_of(BLUE) <= 151
    assert hue_of(YELLOW) < 82


def test_uniform_blue_is_zero_and_has_no_detections():
    frame = solid(BLUE)
    assert nonice_fraction(frame) == 0.0
    assert hue_anomalies(frame, method="hue-peaks") == ()
    assert hue_anomalies(frame, method="hue-threshold") == ()


def test_half_yellow_is_fifty_percent():
    frame = solid(BLUE)
    frame[:, :100] = YELLOW
    assert nonice_fraction(frame) == pytest.approx(50.0)


@pytest.mark.parametrize("grey", [0, 128, 255])
def test_achromatic_frames_are_excluded_by_default(grey):
    frame = solid((grey, grey, grey))
    assert nonice_fraction(frame) == 0.0
    literal = ColorParams(min_saturation=0, min_value=0)
    assert nonice_fraction(frame, params=literal) == pytest.approx(100.0)


def test_band_edges_are_inclusive():
    # OpenCV hue 151 is blue, 152 is not; 82 is blue, 81 is not.
    def frame_with_hue(h):
        hsv = np.zeros((10, 10, 3), np.uint8)
        hsv[:] = (h, 200, 200)
        return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)

    for h, expected in [(81, 100.0), (82, 0.0), (151, 0.0), (152, 100.0)]:
        frame = frame_with_hue(h)
        assert hue_of(tuple(int(c) for c in frame[0, 0])) == h
        assert nonice_fraction(frame) == pytest.approx(expected), h


def test_mask_changes_the_image_area():
    frame = solid(BLUE)
    frame[:, :50] = YELLOW
    mask = np.ones(frame.shape[:2], np.uint8)
    mask[:, 150:] = 0  # a quarter is vehicle
    assert nonice_fraction(frame, mask=mask) == pytest.approx(100 * 50 / 150)
    mask[:, :50] = 0  # the yellow is masked out
    assert nonice_fraction(frame, mask=mask) == 0.0


@pytest.mark.parametrize("method", ["hue-peaks", "hue-threshold"])
def test_yellow_square_gives_one_detection_at_the_square(method):
    frame = solid(BLUE, 400, 600)
    frame[100:140, 300:340] = YELLOW  # 1600 px = 0.67 % of the image
    found = hue_anomalies(frame, method=method)
    assert len(found) == 1
    det = found[0]
    # Dilate-then-erode with a 3x3 kernel does not grow a convex square.
    assert (det.x0, det.y0, det.x1, det.y1) == (300, 100, 340, 140)
    assert det.area_px == 1600
    assert det.cx == pytest.approx(319.5) and det.cy == pytest.approx(119.5)
    assert det.score == 1.0
    assert det.extra["mean_hue"] == pytest.approx(hue_of(YELLOW))


@pytest.mark.parametrize("method", ["hue-peaks", "hue-threshold"])
def test_square_below_min_area_gives_none(method):
    frame = solid(BLUE, 400, 600)  # 0.0003 * 240000 = 72 px
    frame[100:108, 300:309] = YELLOW  # 72 px: not larger than the threshold
    assert hue_anomalies(frame, method=method) == ()
    frame[100:108, 300:310] = YELLOW  # 80 px
    assert len(hue_anomalies(frame, method=method)) == 1


def test_two_nearby_blobs_merge_through_the_closing():
    frame = solid(BLUE, 400, 600)
    frame[100:140, 300:340] = YELLOW
    frame[100:140, 346:386] = YELLOW  # 6 px gap: 4 dilations close it
    found = hue_anomalies(frame, method="hue-threshold")
    assert len(found) == 1
    assert (found[0].x0, found[0].x1) == (300, 386)
    assert found[0].score == pytest.approx(3200 / (3200 + 6 * 40))


def test_mask_hides_a_detection():
    frame = solid(BLUE, 400, 600)
    frame[100:140, 300:340] = YELLOW
    mask = np.ones(frame.shape[:2], np.uint8)
    mask[90:150, 290:350] = 0
    assert hue_anomalies(frame, method="hue-threshold", mask=mask) == ()


def hist_with(**bins):
    hist = np.zeros(180)
    for k, v in bins.items():
        hist[int(k[1:])] = v
    return hist


def selected(hist):
    return set(np.flatnonzero(peak_hues(hist)).tolist())


def test_peak_rule_strict_local_maximum_with_neighbours():
    assert selected(hist_with(b30=0.01, b29=0.005, b31=0.002)) == {29, 30, 31}
    # A plateau has no strict maximum.
    assert selected(hist_with(b30=0.01, b31=0.01)) == set()


def test_peak_rule_skips_the_band_stop():
    assert selected(hist_with(b82=0.01)) == set()
    assert selected(hist_with(b150=0.01)) == set()
    assert selected(hist_with(b100=0.01)) == set()
    # 81 and 151 are outside the band-stop; their band-side neighbour is not added.
    assert selected(hist_with(b81=0.01)) == {80, 81}
    assert selected(hist_with(b151=0.01)) == {151, 152}


def test_peak_rule_skips_bins_0_and_179():
    assert selected(hist_with(b0=0.01)) == set()
    assert selected(hist_with(b179=0.01)) == set()
    # A peak at 1 does not add bin 0; a peak at 178 does not add 179.
    assert selected(hist_with(b1=0.01)) == {1, 2}
    assert selected(hist_with(b178=0.01)) == {177, 178}


def test_peak_rule_skips_too_large_and_too_small():
    assert selected(hist_with(b30=0.11)) == set()
    assert selected(hist_with(b30=0.1)) == {29, 30, 31}
    assert selected(hist_with(b30=0.00009)) == set()
    assert selected(hist_with(b30=0.0001)) == {29, 30, 31}
    custom = HueAnomalyParams(max_peak_fraction=0.5)
    assert set(np.flatnonzero(peak_hues(hist_with(b30=0.3), custom))) == {29, 30, 31}


def test_hue_peaks_ignores_a_colour_that_is_too_large():
    frame = solid(BLUE, 100, 100)
    frame[:, :20] = YELLOW  # 20 % of the image: background by the paper's rule
    assert hue_anomalies(frame, method="hue-peaks") == ()
    assert len(hue_anomalies(frame, method="hue-threshold")) == 1
