"""Reading one still image as the 8-bit BGR frame the core expects."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from icemap.errors import InputError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")


def read_image(path: str | Path) -> np.ndarray:
    """Read ``path`` as an (H, W, 3) uint8 BGR array.

    Grey images are expanded to three channels, an alpha channel is dropped, and 16-bit images
    are scaled to 8 bits (divided by 257), so every decoded frame means the same to the core.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"image {path} does not exist: check the path")
    if path.is_dir():
        raise InputError(f"{path} is a folder, not an image")
    data = np.fromfile(path, np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise InputError(f"{path} is not a readable image (jpg, png, tif): check the file")
    if image.dtype == np.uint16:
        image = (image // 257).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise InputError(f"{path} has {image.dtype} pixels: icemap reads 8- or 16-bit images")
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    elif image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return np.ascontiguousarray(image)
