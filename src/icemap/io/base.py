"""The reader interface every frame source implements (a video file, image folders, one image).

A source delivers frames by index in presentation order, as BGR uint8 arrays, with their times;
what cannot be read is skipped and recorded. Subclasses implement :meth:`FrameSource._read`,
:meth:`FrameSource.frame_times`, :meth:`FrameSource.index_state` and the size and digest helpers,
as xarray's backends implement one entry point each.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator, Sequence
from datetime import datetime
from pathlib import Path

import numpy as np

from icemap.errors import InputError

logger = logging.getLogger(__name__)


class FrameSource:
    """Frames of one input, by index in presentation order, as BGR uint8 arrays.

    Attributes
    ----------
    path : Path
    kind : {"video", "images", "image", "bag"}
    width, height : int
        Frame size, px.
    fps : float or None
        Nominal frame rate (``None`` for one image): a video's stream rate, an image folder's
        ``--fps`` (or the median rate of its ``--times``).
    frame_count : int
        Frames in the source, including those that turn out undecodable.
    creation_time : datetime or None
        UTC creation time the file's metadata states (videos), or the earliest ISO ``--times``
        or EXIF time (image folders), or the first stamp (bags).
    start_time : datetime or None
        UTC time of the first frame when the input says it: a video's ``creation_time``,
        refined by its timecode; an image folder's earliest ``--times`` or EXIF time; a bag's
        first stamp.
    start_time_from : str or None
        Where ``start_time`` comes from: ``"creation_time"``, ``"timecode"``, ``"times"``,
        ``"exif"`` or ``"bag"``.
    skipped : list of (int, str)
        Frames asked for that could not be delivered, with the reason, in the order met.
    """

    path: Path
    kind: str
    width: int
    height: int
    fps: float | None
    frame_count: int
    creation_time: datetime | None
    start_time: datetime | None = None
    start_time_from: str | None = None

    def __init__(self):
        self._skipped: dict[int, str] = {}
        self._digest: tuple[int, str] | None = None

    # ----------------------------------------------------------------- interface
    @property
    def skipped(self) -> list[tuple[int, str]]:
        return list(self._skipped.items())

    def frame_times(self) -> np.ndarray:
        """``time_s`` of every frame, float64, seconds since the first frame (or as given)."""
        raise NotImplementedError

    def read_range(self, start: int = 0, stop: int | None = None, stride: int = 1
                   ) -> Iterator[tuple[int, float, np.ndarray]]:
        """Yield ``(index, time_s, frame)`` for ``start <= index < stop``, ``index % stride == 0``.

        The stride is aligned to absolute indices, so cutting a range into chunks never changes
        which frames are picked. Frames that cannot be decoded are left out and recorded in
        :attr:`skipped`.
        """
        start, stop, stride = self._check_range(start, stop, stride)
        first = -(-start // stride) * stride
        return self._read(range(first, stop, stride))

    def read_frames(self, indices: Iterable[int]) -> Iterator[tuple[int, float, np.ndarray]]:
        """Yield ``(index, time_s, frame)`` for a sparse set of indices, in increasing order."""
        wanted = sorted({int(i) for i in indices})
        if wanted and (wanted[0] < 0 or wanted[-1] >= self.frame_count):
            raise InputError(f"frame indices must be in 0..{self.frame_count - 1}, got "
                             f"{wanted[0]}..{wanted[-1]}")
        return self._read(wanted)

    def describe(self, *, hash: bool = True) -> dict:
        """Provenance for ``run.json``: path, kind, size, sha256, frame size, fps, frame count.

        ``hash=False`` leaves ``sha256`` as None (hashing reads the whole file).
        """
        size, digest = self._content_digest() if hash else (self._size_bytes(), None)
        return {"path": str(self.path), "kind": self.kind, "size_bytes": size, "sha256": digest,
                "width": self.width, "height": self.height, "fps": self.fps,
                "frame_count": self.frame_count, "creation_time": _iso(self.creation_time),
                "start_time": _iso(self.start_time), "start_time_from": self.start_time_from}

    def index_state(self):
        """A picklable index that :func:`open_source` accepts as ``index=`` to skip re-indexing."""
        raise NotImplementedError

    def close(self) -> None:
        """Release open files; the source reopens them if read again."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return (f"<{type(self).__name__} {self.kind} {str(self.path)!r} {self.width}x{self.height} "
                f"{self.frame_count} frames>")

    # ----------------------------------------------------------------- helpers
    def _read(self, indices: Sequence[int]) -> Iterator[tuple[int, float, np.ndarray]]:
        raise NotImplementedError

    def _skip(self, index: int, reason: str, *, level: int = logging.WARNING) -> None:
        if index not in self._skipped:
            logger.log(level, "%s: frame %d skipped: %s", self.path.name, index, reason)
            self._skipped[index] = reason

    def _check_range(self, start, stop, stride) -> tuple[int, int, int]:
        for name, value in (("start", start), ("stride", stride)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise InputError(f"{name} must be an integer, got {value!r}")
        if stop is None:
            stop = self.frame_count
        elif isinstance(stop, bool) or not isinstance(stop, (int, np.integer)):
            raise InputError(f"stop must be an integer or None, got {stop!r}")
        if start < 0:
            raise InputError(f"start must be >= 0, got {start}")
        if stride < 1:
            raise InputError(f"stride must be >= 1, got {stride}")
        return int(start), int(min(stop, self.frame_count)), int(stride)

    def _size_bytes(self) -> int:
        raise NotImplementedError

    def _content_digest(self) -> tuple[int, str]:
        raise NotImplementedError



def _iso(t: datetime | None) -> str | None:
    return None if t is None else t.isoformat()


__all__ = ["FrameSource"]
