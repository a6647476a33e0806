"""Smooth random fields shared by the world's textures and the anomalies' drawings."""

from __future__ import annotations

import math

import cv2
import numpy as np


def value_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: float) -> np.ndarray:
    """Smooth random field of about unit spread, varying over ``cell_px`` pixels (float32)."""
    cell_px = max(float(cell_px), 1.0)
    gh = int(math.ceil(shape[0] / cell_px)) + 4
    gw = int(math.ceil(shape[1] / cell_px)) + 4
    grid = rng.standard_normal((gh, gw), dtype=np.float32)
    if cell_px == 1.0:
        return grid[2:2 + shape[0], 2:2 + shape[1]].copy()
    big = cv2.resize(grid, (int(round(gw * cell_px)), int(round(gh * cell_px))),
                     interpolation=cv2.INTER_CUBIC)
    off = int(cell_px)
    out = big[off:off + shape[0], off:off + shape[1]]
    return out * np.float32(1.6)  # cubic interpolation of unit noise has a spread of ~0.6
