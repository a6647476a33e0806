"""One dive recorded as several segment files (recorders cut a dive every 10-30 minutes): the
ordered videos read as one source, with frame indices and times that continue across the files.

Segment ``k`` starts on the dive's time line where its own start time (the container's
``creation_time``, refined by a timecode when there is one) says, counted from the first
segment's; when a segment has no start time, or its start time falls before the end of the
previous segment, it starts right after the previous one ends (end to end). A segment ends one
nominal frame after its last frame.
"""

from __future__ import annotations

import hashlib
import logging
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from icemap.errors import InputError
from icemap.io.base import FrameSource
from icemap.io.video import VideoIndex, VideoSource

logger = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class SegmentsIndex:
    """The segments' own indexes, in order, and where each starts on the dive's time line."""

    name: str
    files: tuple[str, ...]
    segments: tuple[VideoIndex, ...]
    offsets_s: tuple[float, ...]


class SegmentsSource(FrameSource):
    """The frames of a dive's segment files, in order, as one source (kind ``"dive"``)."""

    kind = "dive"

    def __init__(self, paths: Sequence[str | Path] | None = None, *, name: str | None = None,
                 index: SegmentsIndex | None = None, threads: int = 1):
        super().__init__()
        if index is not None and not isinstance(index, SegmentsIndex):
            raise InputError(f"index must be a SegmentsIndex for a dive, got "
                             f"{type(index).__name__}")
        files = (tuple(index.files) if index is not None
                 else tuple(os.path.abspath(p) for p in paths or ()))
        if len(files) < 1:
            raise InputError("a dive needs at least one segment file")
        given = index.segments if index is not None else (None,) * len(files)
        self.parts = [VideoSource(Path(f), index=i, threads=threads)
                      for f, i in zip(files, given)]
        first = self.parts[0]
        for part in self.parts[1:]:
            if (part.width, part.height) != (first.width, first.height):
                raise InputError(f"segment {part.path.name} is {part.width}x{part.height} but "
                                 f"{first.path.name} is {first.width}x{first.height}: the "
                                 f"segments of one dive must have one frame size")
        self.name = index.name if index is not None else (name or first.path.stem)
        self.path = first.path
        self.width, self.height, self.fps = first.width, first.height, first.fps
        counts = [p.frame_count for p in self.parts]
        self.first_frames = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.frame_count = int(self.first_frames[-1])
        self.creation_time = first.creation_time
        self.start_time, self.start_time_from = first.start_time, first.start_time_from
        self.offsets_s = (tuple(index.offsets_s) if index is not None
                          else tuple(segment_offsets(self.parts)))
        self._times: np.ndarray | None = None

    def index_state(self) -> SegmentsIndex:
        return SegmentsIndex(name=self.name, files=tuple(str(p.path) for p in self.parts),
                             segments=tuple(p.index_state() for p in self.parts),
                             offsets_s=self.offsets_s)

    @property
    def codec(self) -> str:
        return self.parts[0].codec

    def keyframe_indices(self) -> np.ndarray:
        """Every segment's keyframes, and each segment's first frame (decoding starts anew
        in each file)."""
        out = [np.r_[0, p.keyframe_indices()] + first
               for p, first in zip(self.parts, self.first_frames)]
        return np.unique(np.concatenate(out)).astype(np.int64)

    def frame_times(self) -> np.ndarray:
        if self._times is None:
            self._times = np.concatenate([_shifted_times(p, off)
                                          for p, off in zip(self.parts, self.offsets_s)])
        return self._times

    def describe(self, *, hash: bool = True) -> dict:
        out = super().describe(hash=hash)
        out.update(codec=self.codec, dive=self.name, segments=[
            {**p.describe(hash=hash), "first_frame": int(first), "offset_s": off}
            for p, first, off in zip(self.parts, self.first_frames, self.offsets_s)])
        return out

    def close(self) -> None:
        for part in self.parts:
            part.close()

    def _size_bytes(self) -> int:
        return sum(p._size_bytes() for p in self.parts)

    def _content_digest(self) -> tuple[int, str]:
        if self._digest is None:
            digests = [p._content_digest() for p in self.parts]
            joined = hashlib.sha256("".join(d for _, d in digests).encode()).hexdigest()
            self._digest = (sum(s for s, _ in digests), joined)
        return self._digest

    def _read(self, indices: Sequence[int]) -> Iterator[tuple[int, float, np.ndarray]]:
        indices = np.asarray(list(indices), np.int64)
        which = np.searchsorted(self.first_frames, indices, side="right") - 1
        times = self.frame_times()
        for k in np.unique(which):
            part, first = self.parts[k], int(self.first_frames[k])
            local = (indices[which == k] - first).tolist()
            for i, _, frame in part._read(local):
                yield i + first, float(times[i + first]), frame
            for i, reason in part.skipped:
                self._skip(i + first, reason)
            part.close()  # a chunk moves on to the next file


def _shifted_times(part: VideoSource, offset_s: float) -> np.ndarray:
    """A segment's frame times moved to start at ``offset_s``: in its own clock ticks where the
    offset is a whole number of them, so that a file cut into segments gives the whole file's
    times to the last bit."""
    idx = part.index_state()
    base = float(idx.time_base) if idx.time_base else 0.0
    if idx.timed and not idx.lost and base > 0:
        ticks = round(offset_s / base)
        if abs(ticks * base - offset_s) <= 1e-6:
            return (idx.pts - idx.pts[0] + ticks).astype(np.float64) * base
    return part.frame_times() + offset_s


def segment_offsets(parts: Sequence[FrameSource]) -> list[float]:
    """Where each segment starts on the dive's time line, s (see the module's text)."""
    offsets = [0.0]
    start0 = parts[0].start_time
    for prev, part in zip(parts, parts[1:]):
        times = prev.frame_times()
        end = offsets[-1] + (float(times[-1]) if len(times) else 0.0) + 1.0 / (prev.fps or 1.0)
        if start0 is not None and part.start_time is not None:
            at = (part.start_time - start0).total_seconds()
            if at < end - 1.0:  # creation times are often whole seconds: a second's slack
                logger.warning("segment %s starts at %s, before %s ends: placed right after it",
                               part.path.name, part.start_time.isoformat(), prev.path.name)
            at = max(at, end)
        else:
            at = end
        offsets.append(round(float(at), 6))
    return offsets


__all__ = ["SegmentsIndex", "SegmentsSource", "segment_offsets"]
