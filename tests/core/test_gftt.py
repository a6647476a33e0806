"""icemap's GFTT kernel gives exactly what cv2.goodFeaturesToTrack gives.

Widths that are multiples of 32 are compared bit for bit on the eigenvalue image too (at other
widths OpenCV's own last bits depend on its vector width, so only the corners are compared).
"""

import cv2
import numpy as np
import pytest

from icemap.config import GFTTParams
from icemap.core.features import gftt_keypoints, detect_gftt, erode_valid
from icemap.core.gftt import good_features, min_eigen_image


def textured(shape, seed, blur=1.5):
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.normal(0, 1, shape), (0, 0), blur)
    image = 120 + 60 * noise / noise.std()
    for _ in range(20):  # some hard edges and flat patches
        x, y = int(rng.integers(0, shape[1])), int(rng.integers(0, shape[0]))
        cv2.rectangle(image, (x, y), (x + 15, y + 9), float(rng.integers(0, 256)), -1)
    return np.clip(image, 0, 255).astype(np.uint8)


def opencv(gray, max_corners=3000, quality=0.01, distance=10.0, mask=None):
    c = cv2.goodFeaturesToTrack(gray, maxCorners=max_corners, qualityLevel=quality,
                                minDistance=distance, mask=mask, blockSize=3)
    return np.empty((0, 2), np.float32) if c is None else c.reshape(-1, 2)


@pytest.mark.parametrize("shape", [(96, 128), (180, 320), (64, 32)])
@pytest.mark.parametrize("seed", [0, 1])
def test_eigen_image_is_bit_identical(shape, seed):
    gray = textured(shape, seed)
    eig = np.empty(shape, np.float32)
    min_eigen_image(gray, eig)
    np.testing.assert_array_equal(eig, cv2.cornerMinEigenVal(gray, 3, 3))


@pytest.mark.parametrize("shape", [(96, 128), (101, 77), (37, 250), (8, 9)])
@pytest.mark.parametrize("seed", [0, 3])
@pytest.mark.parametrize("kwargs", [{}, {"quality": 0.2}, {"distance": 0.5},
                                    {"distance": 3.4}, {"distance": 10.5},
                                    {"max_corners": 7}])
def test_corners_equal_opencv(shape, seed, kwargs):
    gray = textured(shape, seed, blur=1.0)
    want = opencv(gray, **kwargs)
    got = good_features(gray, max_corners=kwargs.get("max_corners", 3000),
                        quality_level=kwargs.get("quality", 0.01),
                        min_distance=kwargs.get("distance", 10.0))
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("seed", [0, 5])
def test_corners_with_a_mask_equal_opencv(seed):
    gray = textured((120, 160), seed)
    valid = np.ones(gray.shape, np.uint8)
    valid[70:, :60] = 0
    mask = erode_valid(valid, 2)
    got = good_features(gray, max_corners=3000, quality_level=0.01, min_distance=10.0,
                        mask=mask)
    np.testing.assert_array_equal(got, opencv(gray, mask=mask))


@pytest.mark.parametrize("image", [np.zeros((40, 50), np.uint8),
                                   np.full((40, 50), 255, np.uint8),
                                   np.zeros((3, 3), np.uint8)])
def test_flat_and_tiny_images(image):
    got = good_features(image, max_corners=100, quality_level=0.01, min_distance=10.0)
    np.testing.assert_array_equal(got, opencv(image, max_corners=100))


def test_checkerboard_ties_are_ordered_as_opencv():
    # equal responses everywhere: the order falls back to the pixel address, descending
    board = (np.indices((64, 96)).sum(0) // 8 % 2 * 255).astype(np.uint8)
    got = good_features(board, max_corners=50, quality_level=0.01, min_distance=5.0)
    np.testing.assert_array_equal(got, opencv(board, max_corners=50, distance=5.0))


@pytest.mark.parametrize("block_size", [3, 5])
def test_detector_uses_the_kernel_or_opencv(block_size):
    gray = textured((96, 128), 2)
    params = GFTTParams(block_size=block_size)
    kps = gftt_keypoints(gray, None, params)
    want = cv2.goodFeaturesToTrack(gray, maxCorners=params.max_corners,
                                   qualityLevel=params.quality_level,
                                   minDistance=params.min_distance, blockSize=block_size)
    np.testing.assert_array_equal(kps.xy, want.reshape(-1, 2))
    assert len(detect_gftt(gray, params=params)) == len(kps)
