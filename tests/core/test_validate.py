"""Bad frames and masks give errors that say what was expected and what arrived."""

import numpy as np
import pytest

from icemap.core.color import nonice_fraction
from icemap.core.features import detect_gftt
from icemap.errors import InputError


@pytest.mark.parametrize("frame, message", [
    (np.zeros((10, 10, 3), np.float32), "got dtype float32"),
    (np.zeros((10, 10), np.uint8), r"got shape \(10, 10\)"),
    (np.zeros((10, 10, 4), np.uint8), r"got shape \(10, 10, 4\)"),
    (np.zeros((0, 10, 3), np.uint8), "is empty"),
    ([[1, 2, 3]], "got list"),
])
def test_bad_frames(frame, message):
    with pytest.raises(InputError, match=message):
        nonice_fraction(frame)


def test_mask_of_another_size():
    with pytest.raises(InputError, match="mask has size 20x10 but the frame is 30x10"):
        nonice_fraction(np.zeros((10, 30, 3), np.uint8), mask=np.ones((10, 20), np.uint8))


def test_mask_with_no_valid_pixel():
    with pytest.raises(InputError, match="no pixel as valid"):
        nonice_fraction(np.zeros((10, 30, 3), np.uint8), mask=np.zeros((10, 30), np.uint8))


def test_gray_must_be_2d():
    with pytest.raises(InputError, match=r"\(H, W\) uint8 grey"):
        detect_gftt(np.zeros((10, 10, 3), np.uint8))


def test_gftt_drops_corners_touching_the_mask():
    img = np.zeros((100, 100), np.uint8)
    img[20:40, 20:40] = 255
    img[60:80, 60:80] = 255
    all_corners = detect_gftt(img)
    assert len(all_corners) == 8
    mask = np.ones_like(img)
    mask[:, 79:] = 0  # touches the right corners of the second square
    kept = detect_gftt(img, mask=mask)
    assert len(kept) == 6
    assert (kept.xy[:, 0] < 75).all()
