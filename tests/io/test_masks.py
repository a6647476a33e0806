import hashlib

import cv2
import numpy as np
import pytest

from icemap.errors import InputError
from icemap.io.masks import describe_mask, load_mask


def test_white_is_analysed(tmp_path):
    image = np.zeros((4, 6), np.uint8)
    image[1:3, 2:5] = 255
    image[0, 0] = 100  # dark grey: ignored
    path = tmp_path / "mask.png"
    cv2.imwrite(str(path), image)
    mask = load_mask(path, (4, 6, 3))
    assert mask.dtype == np.uint8 and mask.shape == (4, 6)
    assert mask.sum() == 6 and mask[1, 2] == 1 and mask[0, 0] == 0
    info = describe_mask(path, mask)
    assert info == {"path": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                    "valid_px": 6}


def test_colour_and_16_bit_masks(tmp_path):
    path = tmp_path / "rgb.png"
    cv2.imwrite(str(path), np.full((3, 3, 3), 255, np.uint8))
    assert load_mask(path).sum() == 9
    path = tmp_path / "deep.png"
    cv2.imwrite(str(path), np.full((3, 3), 65535, np.uint16))
    assert load_mask(path).sum() == 9


def test_wrong_size(tmp_path):
    path = tmp_path / "mask.png"
    cv2.imwrite(str(path), np.full((48, 64), 255, np.uint8))
    with pytest.raises(InputError, match="is 64x48 but the frames are 160x96") as exc:
        load_mask(path, (96, 160))
    assert "\n" not in str(exc.value)


def test_bad_masks(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_mask(tmp_path / "none.png")
    (tmp_path / "bad.png").write_text("not a png")
    with pytest.raises(InputError, match="not a readable image"):
        load_mask(tmp_path / "bad.png")
    cv2.imwrite(str(tmp_path / "black.png"), np.zeros((3, 3), np.uint8))
    with pytest.raises(InputError, match="no pixel"):
        load_mask(tmp_path / "black.png")
