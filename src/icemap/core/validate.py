"""Checks at the public boundary of the core: frames and valid-pixel masks."""

from __future__ import annotations

import numpy as np

from icemap.errors import InputError

__all__ = ["check_frame", "check_gray", "check_mask", "valid_area"]


def check_frame(frame, name: str = "frame") -> np.ndarray:
    """Return ``frame`` if it is a non-empty (H, W, 3) uint8 BGR array, else raise InputError."""
    if not isinstance(frame, np.ndarray):
        raise InputError(f"{name} must be a (H, W, 3) uint8 BGR numpy array, got "
                         f"{type(frame).__name__}")
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise InputError(f"{name} must be a (H, W, 3) uint8 BGR array, got shape {frame.shape}")
    if frame.dtype != np.uint8:
        raise InputError(f"{name} must be a (H, W, 3) uint8 BGR array, got dtype {frame.dtype}")
    if frame.shape[0] == 0 or frame.shape[1] == 0:
        raise InputError(f"{name} is empty: shape {frame.shape}")
    return frame


def check_gray(image, name: str = "image") -> np.ndarray:
    """Return ``image`` if it is a non-empty (H, W) uint8 array, else raise InputError."""
    if not isinstance(image, np.ndarray) or image.ndim != 2 or image.dtype != np.uint8:
        got = (f"shape {image.shape}, dtype {image.dtype}" if isinstance(image, np.ndarray)
               else type(image).__name__)
        raise InputError(f"{name} must be a (H, W) uint8 grey array, got {got}")
    if image.size == 0:
        raise InputError(f"{name} is empty: shape {image.shape}")
    return image


def check_mask(mask, shape: tuple[int, int]) -> np.ndarray | None:
    """Return the valid-pixel mask as a (H, W) uint8 array of 0/1, or ``None`` for all valid."""
    if mask is None:
        return None
    if not isinstance(mask, np.ndarray):
        raise InputError(f"mask must be a (H, W) array, got {type(mask).__name__}")
    if mask.ndim != 2:
        raise InputError(f"mask must be a 2-D (H, W) array, got shape {mask.shape}")
    if mask.shape != tuple(shape):
        raise InputError(f"mask has size {mask.shape[1]}x{mask.shape[0]} but the frame is "
                         f"{shape[1]}x{shape[0]}: make the mask the frame's size")
    valid = (mask != 0).astype(np.uint8)
    if not valid.any():
        raise InputError("mask marks no pixel as valid: white (non-zero) pixels are analysed")
    return valid


def valid_area(mask: np.ndarray | None, shape: tuple[int, int]) -> int:
    """Number of valid pixels: the 'image area' of every percentage."""
    return int(shape[0] * shape[1]) if mask is None else int(np.count_nonzero(mask))
