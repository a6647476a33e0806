"""Small frozen result objects returned by the per-frame algorithms."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from icemap.schema import count_column

__all__ = ["Detection", "FrameResult", "Keypoints", "TextureResult"]


@dataclass(frozen=True, eq=False)
class Keypoints:
    """Keypoint locations of one detector on one frame.

    Attributes
    ----------
    xy : (N, 2) float32 array
        Keypoint centres, ``x`` (column) then ``y`` (row), in pixels of the frame.
    size : (N,) float32 array
        Diameter of the detector's support, px (SURF: OpenCV's ``KeyPoint.size``).
    response : (N,) float32 array
        Detector response (GFTT: min eigenvalue; SURF: det(H)).
    """

    xy: np.ndarray
    size: np.ndarray
    response: np.ndarray

    def __post_init__(self):
        n = len(self.xy)
        if self.xy.shape != (n, 2) or self.size.shape != (n,) or self.response.shape != (n,):
            raise ValueError("Keypoints arrays must have shapes (N, 2), (N,), (N,)")

    @classmethod
    def empty(cls) -> Keypoints:
        return cls(np.empty((0, 2), np.float32), np.empty(0, np.float32),
                   np.empty(0, np.float32))

    def __len__(self) -> int:
        return len(self.xy)

    def select(self, keep: np.ndarray) -> Keypoints:
        return Keypoints(self.xy[keep], self.size[keep], self.response[keep])


@dataclass(frozen=True)
class Detection:
    """One anomaly candidate in one frame; the box is half-open ``[x0, x1) x [y0, y1)``."""

    method: str
    x0: int
    y0: int
    x1: int
    y1: int
    cx: float
    cy: float
    area_px: int
    score: float
    extra: dict[str, Any] = field(default_factory=dict)

    def as_record(self) -> dict[str, Any]:
        return dict(method=self.method, x0=self.x0, y0=self.y0, x1=self.x1, y1=self.y1,
                    cx=self.cx, cy=self.cy, area_px=self.area_px, score=self.score,
                    **self.extra)


@dataclass(frozen=True)
class TextureResult:
    """Point-cover texture estimate of one frame (paper III.A)."""

    texture_px: int
    texture_pct: float
    texture_spread: float
    valid_px: int
    cover: np.ndarray | None = field(default=None, repr=False, compare=False)


@dataclass(frozen=True)
class FrameResult:
    """Everything the texture and colour measures and the anomaly methods say about one frame."""

    texture: TextureResult
    n_gftt: int
    n_surf: int
    nonice_pct: float
    detections: dict[str, tuple[Detection, ...]]
    # Frame columns of the methods that ran (``AnomalyMethod.frame_columns``), by column.
    values: dict[str, Any] = field(default_factory=dict)
    gftt: Keypoints | None = field(default=None, repr=False, compare=False)
    surf: Keypoints | None = field(default=None, repr=False, compare=False)

    def as_record(self) -> dict[str, Any]:
        """The per-frame columns of ``frames.csv`` that the frame alone determines."""
        record = dict(
            texture_px=self.texture.texture_px,
            texture_pct=self.texture.texture_pct,
            texture_spread=self.texture.texture_spread,
            n_gftt=self.n_gftt,
            n_surf=self.n_surf,
            nonice_pct=self.nonice_pct,
            **self.values,
        )
        for method, found in self.detections.items():
            record[count_column(method)] = len(found)
        return record

    def detection_records(self) -> list[dict[str, Any]]:
        return [d.as_record() for found in self.detections.values() for d in found]
