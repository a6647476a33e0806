"""The static valid-pixel mask: a PNG the frame's size, white where pixels are analysed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from icemap.errors import InputError


def load_mask(path, shape=None) -> np.ndarray:
    """Read a mask image as a (H, W) uint8 array of 1 (analysed) and 0 (ignored).

    Parameters
    ----------
    path : str or Path
        PNG (or any image OpenCV reads); pixels brighter than 127 are analysed, so white marks
        ice and black the vehicle, tether or burned-in text. Colour images are read as grey.
    shape : tuple, optional
        ``(H, W)`` (or a frame's ``(H, W, 3)``) the mask must have.

    Returns
    -------
    (H, W) uint8 array of 0 and 1
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError(f"mask {path} does not exist: check the --mask path")
    data = np.fromfile(path, dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
    if image is None:
        raise InputError(f"mask {path} is not a readable image: give a PNG, white where "
                         f"pixels are analysed")
    if image.dtype != np.uint8:  # 16-bit PNG
        image = (image >> 8).astype(np.uint8)
    if shape is not None:
        h, w = int(shape[0]), int(shape[1])
        if image.shape != (h, w):
            raise InputError(f"mask {path} is {image.shape[1]}x{image.shape[0]} but the frames "
                             f"are {w}x{h}: make the mask the frames' size")
    mask = (image > 127).astype(np.uint8)
    if not mask.any():
        raise InputError(f"mask {path} marks no pixel as analysed: white (bright) pixels are "
                         f"analysed, black ones ignored")
    return mask


def describe_mask(path, mask: np.ndarray) -> dict:
    """Provenance for ``run.json``: path, sha256 and number of valid pixels."""
    from icemap.io.sources import sha256_file

    return {"path": str(path), "sha256": sha256_file(path),
            "valid_px": int(np.count_nonzero(mask))}
