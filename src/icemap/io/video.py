"""Video files through PyAV (FFmpeg), read frame-exactly by index in presentation order.

A video is indexed once by demuxing its packets without decoding (frame ``i`` is the packet with
the ``i``-th smallest timestamp, exact with B-frames and variable frame rate); a range is read by
seeking to the keyframe at or before its first frame and decoding forward, so any split of a
video into chunks yields the same frames.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from fractions import Fraction
from pathlib import Path

import numpy as np

from icemap.errors import InputError, VideoError
from icemap.io.base import FrameSource
from icemap.io.hashing import sha256_file

logger = logging.getLogger(__name__)

_MAX_SEEK_RETRIES = 3  # overshooting seeks stepped back before decoding from the start
# Frames of the current group of pictures worth decoding rather than seeking to the next
# keyframe (a seek costs a keyframe's decoding and refilling the decoder, a few frames' worth).
_SEEK_GAP = 16
# Decoders whose skip_frame = NONREF skips exactly the frames no other frame is predicted from.
_SKIP_NONREF_CODECS = frozenset({"h264", "hevc"})


@dataclass(frozen=True, eq=False)
class VideoIndex:
    """Presentation-order index of a video stream, built once by demuxing without decoding.

    ``pts`` holds every frame's timestamp sorted (frame ``i`` has ``pts[i]``); ``keyframe_pts``
    the sorted timestamps of keyframes; ``corrupt_pts`` those of packets the demuxer flagged as
    damaged. ``timed`` is False for streams without timestamps (raw H.264), which are then read
    from the start each time. ``lost`` counts frames the container announces beyond the
    readable end of a truncated file; ``discarded`` the packets an edit list leaves out (the
    pre-roll of a trimmed MP4/MOV: decoded as references, never shown). ``rate`` is the stream's
    frame rate as FFmpeg guesses it (``r_frame_rate``), ``fps`` the same as a float.
    ``start_time`` is the UTC time of the first frame when the file says it, from
    ``start_time_from`` (``"creation_time"`` or ``"timecode"``).
    """

    path: str
    size_bytes: int
    mtime_ns: int
    stream_index: int
    time_base: Fraction
    pts: np.ndarray
    keyframe_pts: np.ndarray
    corrupt_pts: frozenset
    timed: bool
    lost: int
    width: int
    height: int
    fps: float
    codec: str
    creation_time: datetime | None
    rate: Fraction | None = None
    discarded: int = 0
    timecode: str | None = None
    start_time: datetime | None = None
    start_time_from: str | None = None

    @property
    def frame_count(self) -> int:
        return len(self.pts) + self.lost

    def matches(self, path: Path) -> bool:
        st = path.stat()
        return (Path(self.path) == path and self.size_bytes == st.st_size
                and self.mtime_ns == st.st_mtime_ns)


def _open_container(path: Path):
    import av

    try:
        return av.open(str(path), mode="r", metadata_errors="ignore")
    except av.error.FFmpegError as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise VideoError(f"{path} is not a readable video ({reason}): check that the file is a "
                         f"complete video or image; a truncated mp4/mov whose index was never "
                         f"written cannot be read") from None


def _video_stream(container, path: Path):
    for stream in container.streams.video:
        disposition = int(getattr(stream, "disposition", 0) or 0)
        if not disposition & 0x400:  # AV_DISPOSITION_ATTACHED_PIC: cover art, not video
            return stream
    raise VideoError(f"{path} has no video stream: give a video file, an image folder or an image")


def _parse_creation_time(container, stream) -> datetime | None:
    text = container.metadata.get("creation_time") or stream.metadata.get("creation_time")
    if not text:
        return None
    try:
        value = datetime.fromisoformat(text.strip())
    except ValueError:
        logger.warning("creation_time %r in the video is not ISO 8601: ignored", text)
        return None
    value = value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)
    if value.year < 1980:  # mp4's unset 1904/1970 epoch
        return None
    return value


def build_video_index(path) -> VideoIndex:
    """Demux every packet of the first video stream of ``path`` (no decoding) into a VideoIndex."""
    import av

    path = Path(path)
    st = path.stat()
    if st.st_size == 0:
        raise VideoError(f"{path} is empty (0 bytes): the recording or copy failed; use the "
                         f"original file")
    container = _open_container(path)
    try:
        stream = _video_stream(container, path)
        cc = stream.codec_context
        pts, kf, corrupt, untimed, discarded = [], [], [], 0, 0
        last_dts, last_corrupt = None, False
        damaged = False
        try:
            for packet in container.demux(stream):
                if packet.size == 0:
                    continue
                last_corrupt = bool(packet.is_corrupt)
                t = packet.pts if packet.pts is not None else packet.dts
                if packet.is_discard:
                    # outside the edit list (a trim's pre-roll): decoded, never presented
                    discarded += 1
                    continue
                if t is None:
                    untimed += 1
                    t = untimed
                pts.append(t)
                if packet.dts is not None:
                    last_dts = packet.dts if last_dts is None else max(last_dts, packet.dts)
                if packet.is_keyframe:
                    kf.append(t)
                if packet.is_corrupt:
                    corrupt.append(t)
        except av.error.FFmpegError as exc:
            damaged = True
            logger.warning("%s: demuxing stopped after %d frames: %s", path.name, len(pts), exc)
        timed = untimed == 0
        if not pts:
            raise VideoError(f"{path} contains no video frames (truncated or empty stream): use "
                             f"the original file")
        if not timed:
            if untimed != len(pts):
                raise VideoError(f"{path} has timestamps on some frames only: remux it "
                                 f"(ffmpeg -i IN -c copy OUT.mkv)")
            logger.warning("%s has no timestamps (raw stream): every read decodes from the start; "
                           "remux it to mkv or mp4 for fast seeking", path.name)
            pts, kf = list(range(len(pts))), [0]
        pts_arr = np.sort(np.asarray(pts, dtype=np.int64))
        kf_arr = np.unique(np.asarray(kf or pts[:1], dtype=np.int64))
        if kf_arr[0] > pts_arr[0]:
            # frames before the first keyframe (a cut stream) can only come from the start
            kf_arr = np.concatenate([[pts_arr[0]], kf_arr])
        n_dup = len(pts_arr) - len(np.unique(pts_arr))
        if n_dup:
            logger.warning("%s: %d frames share a timestamp with another; they are numbered in "
                           "decoding order", path.name, n_dup)
        time_base = Fraction(stream.time_base) if timed else Fraction(1, 1)
        rate = _stream_rate(stream, pts_arr, time_base if timed else None)
        fps = float(rate)
        if not timed:
            time_base = 1 / rate
        keep, lost = _truncation(container, stream, pts_arr, last_dts if timed else None,
                                 last_corrupt, damaged, discarded, fps, time_base,
                                 path)
        if keep < len(pts_arr):
            pts_arr = pts_arr[:keep]
            kf_arr = kf_arr[kf_arr <= pts_arr[-1]]
        creation_time = _parse_creation_time(container, stream)
        timecode = _metadata(container, stream, "timecode")
        start_time, start_from = _start_time(creation_time, timecode, rate, path)
        return VideoIndex(
            path=str(path), size_bytes=st.st_size, mtime_ns=st.st_mtime_ns,
            stream_index=stream.index, time_base=time_base, pts=pts_arr, keyframe_pts=kf_arr,
            corrupt_pts=frozenset(int(c) for c in corrupt), timed=timed, lost=lost,
            width=int(cc.width), height=int(cc.height), fps=fps, codec=cc.name,
            creation_time=creation_time, rate=rate, discarded=discarded, timecode=timecode,
            start_time=start_time, start_time_from=start_from,
        )
    finally:
        container.close()


def _stream_rate(stream, pts: np.ndarray, time_base: Fraction | None) -> Fraction:
    """The stream's frame rate as FFmpeg presents it (``r_frame_rate``, PyAV's ``guessed_rate``).

    Not the container's average (``avg_frame_rate``): an edit list's pre-roll and variable frame
    rate skew the average, while the stream rate is the nominal one (30000/1001 for NTSC).
    """
    for rate in (stream.guessed_rate, stream.base_rate, stream.average_rate):
        if rate is not None and rate > 0:
            return Fraction(rate)
    if time_base is not None and len(pts) > 1 and pts[-1] > pts[0]:
        return Fraction((len(pts) - 1) / ((pts[-1] - pts[0]) * time_base)).limit_denominator(
            100_000)
    logger.warning("%s: no frame rate known; assuming 25 frames/s", stream)
    return Fraction(25)


def _metadata(container, stream, key: str) -> str | None:
    """A metadata value of the stream, else of the container, else of another stream (a
    QuickTime timecode track), the key matched ignoring case (Matroska writes ``TIMECODE``)."""
    for meta in [stream.metadata, container.metadata,
                 *(s.metadata for s in container.streams if s is not stream)]:
        for k, v in meta.items():
            if k.lower() == key and str(v).strip():
                return str(v).strip()
    return None


def _timecode_seconds(timecode: str, rate: Fraction) -> float | None:
    """Seconds since midnight of an SMPTE timecode ``HH:MM:SS:FF`` (``;`` for drop-frame)."""
    parts = timecode.replace(";", ":").replace(".", ":").split(":")
    try:
        h, m, sec, ff = (int(p) for p in parts)
    except ValueError:
        return None
    if not (0 <= h < 24 and 0 <= m < 60 and 0 <= sec < 60 and ff >= 0):
        return None
    return h * 3600 + m * 60 + sec + ff / max(1, round(float(rate)))


def _start_time(creation_time, timecode, rate, path) -> tuple[datetime | None, str | None]:
    """UTC time of the first frame, and where it comes from.

    ``creation_time`` (whole seconds in MP4/MOV) gives the date and time. A timecode gives the
    time of day to the frame but no date: it refines ``creation_time`` when the two agree within
    a minute (taken as the same clock), else ``creation_time`` is kept with a warning. A timecode
    alone gives no start (icemap's choice: a time of day without a date cannot place ISO
    navigation).
    """
    if creation_time is None:
        return None, None
    seconds = None if timecode is None else _timecode_seconds(timecode, rate)
    if seconds is None:
        if timecode is not None:
            logger.warning("%s: timecode %r is not HH:MM:SS:FF: ignored", path.name, timecode)
        return creation_time, "creation_time"
    midnight = creation_time.replace(hour=0, minute=0, second=0, microsecond=0)
    candidates = [midnight + timedelta(days=d, seconds=seconds) for d in (-1, 0, 1)]
    best = min(candidates, key=lambda c: abs((c - creation_time).total_seconds()))
    gap = abs((best - creation_time).total_seconds())
    if gap <= 60:
        return best, "timecode"
    logger.warning("%s: timecode %s and creation_time %s differ by %.0f s: the start is taken "
                   "from creation_time; give --video-start if neither is right", path.name,
                   timecode, creation_time.isoformat(), gap)
    return creation_time, "creation_time"


def _truncation(container, stream, pts, last_dts, last_corrupt, damaged, discarded, fps,
                time_base, path):
    """Frames to keep from ``pts`` and frames announced but lost, when the file is cut short.

    Evidence of a cut: the demuxer failed or flagged its last packet as damaged, the header
    announces more frames than were found (counting those an edit list leaves out), or
    (single-stream files) the header's duration runs clearly past the last frame found. A
    damaged packet mid-stream is no cut: that frame alone is skipped when read.
    """
    n = len(pts)
    announced = int(stream.frames or 0)
    cut = damaged or last_corrupt or announced > n + discarded
    span = float((pts[-1] - pts[0]) * time_base) + 1.0 / fps
    duration = None
    if stream.duration is not None and stream.time_base is not None:
        duration = float(stream.duration * stream.time_base)
    elif container.duration is not None and len(container.streams) == 1:
        duration = container.duration / 1_000_000
        if "matroska" in container.format.name:
            # a Matroska segment's duration runs from timestamp 0, not from the first frame
            duration -= float(pts[0] * time_base)
    missing_time = 0.0 if duration is None else duration - span
    if missing_time > max(3.0 / fps, 0.25):
        cut = True
    if not cut:
        return n, 0
    keep = n
    if last_dts is not None:
        # a frame lost at the cut has pts >= its dts > the last dts read, so every frame
        # shown up to the last dts is complete; later ones may have holes (B-frames)
        keep = max(1, int(np.searchsorted(pts, last_dts, side="right")))
    by_duration = round(duration * fps) if duration is not None else 0
    lost = max(announced, by_duration, n) - keep
    logger.warning("%s is damaged or truncated: frames 0..%d are readable, %d later frame(s) "
                   "are lost; re-copy the original file if you have it", path.name, keep - 1,
                   lost)
    return keep, lost


class VideoSource(FrameSource):
    """Frames of a video file through PyAV, frame-exact by presentation index."""

    kind = "video"

    def __init__(self, path: Path, *, index: VideoIndex | None = None, threads: int = 1):
        super().__init__()
        self.path = Path(path)
        if index is not None and not isinstance(index, VideoIndex):
            raise InputError(f"index must be a VideoIndex for a video, got {type(index).__name__}")
        if index is None or not index.matches(self.path):
            if index is not None:
                logger.warning("%s changed since it was indexed: indexing again", self.path.name)
            index = build_video_index(self.path)
        self._index = index
        self.threads = threads
        self.width, self.height = index.width, index.height
        self.fps = index.fps
        self.frame_count = index.frame_count
        self.creation_time = index.creation_time
        self.start_time, self.start_time_from = index.start_time, index.start_time_from
        self._container = None
        self._fresh = False
        self._first_index: dict[int, int] | None = None

    def keyframe_indices(self) -> np.ndarray:
        """Frame indices of the keyframes (where decoding can start), sorted; empty for a
        stream without timestamps, which is always read from its start."""
        idx = self._index
        if not idx.timed:
            return np.zeros(0, np.int64)
        return np.searchsorted(idx.pts, idx.keyframe_pts).astype(np.int64)

    def index_state(self) -> VideoIndex:
        return self._index

    @property
    def codec(self) -> str:
        return self._index.codec

    def frame_times(self) -> np.ndarray:
        idx = self._index
        base = float(idx.time_base)
        times = (idx.pts - idx.pts[0]).astype(np.float64) * base
        if idx.lost:
            # lost frames of a truncated file: times continue at the nominal rate
            more = times[-1] + np.arange(1, idx.lost + 1) / idx.fps
            times = np.concatenate([times, more])
        return times

    def describe(self, *, hash: bool = True) -> dict:
        out = super().describe(hash=hash)
        idx = self._index
        rate = idx.rate if idx.rate is not None else Fraction(idx.fps).limit_denominator(100_000)
        out.update(codec=self.codec, frame_rate=f"{rate.numerator}/{rate.denominator}",
                   lost_frames=idx.lost, edit_list_preroll=idx.discarded, timecode=idx.timecode)
        return out

    def close(self) -> None:
        if self._container is not None:
            self._container.close()
            self._container = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_container"] = None
        state["_first_index"] = None
        return state

    # ----------------------------------------------------------------- decoding
    def _size_bytes(self) -> int:
        return self._index.size_bytes

    def _content_digest(self) -> tuple[int, str]:
        if self._digest is None:
            self._digest = (self.path.stat().st_size, sha256_file(self.path))
        return self._digest

    def _open(self, fresh: bool):
        """The open container; a newly opened one when ``fresh`` and this one has been read."""
        if self._container is not None and fresh and not self._fresh:
            self.close()
        if self._container is None:
            self._container = _open_container(self.path)
            self._fresh = True
            stream = self._container.streams[self._index.stream_index]
            stream.thread_count = self.threads
            stream.thread_type = "AUTO" if self.threads > 1 else "SLICE"
        return self._container

    def _frame_index_of(self) -> dict[int, int]:
        if self._first_index is None:
            pts = self._index.pts
            # first index of each timestamp (duplicates follow in decoding order)
            uniq, first = np.unique(pts, return_index=True)
            self._first_index = dict(zip(uniq.tolist(), first.tolist()))
        return self._first_index

    def _keyframe_of(self, index: int) -> int:
        """Position in ``keyframe_pts`` of the keyframe at or before frame ``index``."""
        kf = self._index.keyframe_pts
        return max(0, int(np.searchsorted(kf, self._index.pts[index], side="right")) - 1)

    def _seek_beats_decoding(self, i: int, last_kf: int, target: int) -> bool:
        """Whether to seek to the keyframe before ``target`` rather than decode on from frame
        ``i`` (of the group of pictures ``last_kf``): when a whole group lies between, or when
        more than ``_SEEK_GAP`` frames of this group would be decoded for nothing (a sparse
        read: the background model's sample, a long stride)."""
        k = self._keyframe_of(target)
        if k > last_kf + 1:
            return True
        if k <= last_kf:
            return False
        first = int(np.searchsorted(self._index.pts, self._index.keyframe_pts[k]))
        return first - i > _SEEK_GAP

    def _read(self, indices: Sequence[int]) -> Iterator[tuple[int, float, np.ndarray]]:
        n_ok = len(self._index.pts)
        targets = [i for i in indices if i < n_ok]
        lost = [i for i in indices if i >= n_ok]
        times = self.frame_times()
        pos = 0
        while pos < len(targets):
            pos = yield from self._session(targets, pos, times)
        for i in lost:
            # announced once when the file was indexed
            self._skip(i, "lost: the video is truncated", level=logging.DEBUG)

    def _session(self, targets: list[int], pos: int, times: np.ndarray):
        """Seek for ``targets[pos]``, decode forward; yield frames; return the next position."""
        import av

        idx = self._index
        k = self._keyframe_of(targets[pos]) if idx.timed else 0
        retries = 0
        while True:
            container = self._open(fresh=(k == 0))
            stream = container.streams[idx.stream_index]
            if k > 0 or not self._fresh:
                container.seek(int(idx.keyframe_pts[k]), stream=stream, backward=True)
                stream.codec_context.flush_buffers()
            self._fresh = False
            frames = self._decode(container, stream, self._wanted_pts(targets, pos))
            first = next(frames, None)
            if (first is not None and k > 0 and first[0] is not None
                    and first[0] > idx.pts[targets[pos]]):
                # the demuxer landed after the wanted frame: step back a keyframe, or restart
                logger.debug("%s: seek to keyframe %d overshot frame %d", self.path.name, k,
                             targets[pos])
                frames.close()
                retries += 1
                k = k - 1 if retries < _MAX_SEEK_RETRIES else 0
                continue
            break
        to_index = self._frame_index_of()
        seen: dict[int, int] = {}
        count = -1
        last_kf = k
        corrupt = idx.corrupt_pts
        item = first
        while item is not None:
            p, frame = item
            item = None
            count += 1
            if idx.timed:
                if p is None or p not in to_index:
                    logger.debug("%s: decoded a frame with unknown pts %r", self.path.name, p)
                    item = next(frames, None)
                    continue
                i = to_index[p] + seen.get(p, 0)
                seen[p] = seen.get(p, 0) + 1
            else:
                i = count
            if i >= len(idx.pts):
                break  # past the readable end of a truncated file
            last_kf = max(last_kf, self._keyframe_of(i))
            while pos < len(targets) and targets[pos] < i:
                self._skip(targets[pos], "could not be decoded")
                pos += 1
            if pos < len(targets) and targets[pos] == i:
                if p in corrupt or frame.is_corrupt:
                    self._skip(i, "damaged data (corrupt packet)")
                else:
                    try:
                        image = frame.to_ndarray(format="bgr24")
                    except (av.error.FFmpegError, ValueError) as exc:
                        self._skip(i, f"cannot convert to BGR ({exc})")
                    else:
                        yield i, float(times[i]), image
                pos += 1
            if pos == len(targets):
                frames.close()
                return pos
            if idx.timed and self._seek_beats_decoding(i, last_kf, targets[pos]):
                frames.close()
                return pos
            item = next(frames, None)
        frames.close()
        # the stream ended: wanted frames in the GOPs already passed cannot come any more
        while pos < len(targets) and (not idx.timed
                                      or self._keyframe_of(targets[pos]) <= last_kf):
            self._skip(targets[pos], "could not be decoded")
            pos += 1
        return pos

    def _wanted_pts(self, targets: list[int], pos: int) -> frozenset | None:
        """Timestamps of the frames still to yield, when frames that no other frame refers to
        may be left undecoded between them (None: decode every frame).

        Only for H.264 and H.265 with one frame per timestamp: their decoders skip exactly
        the non-reference frames (``skip_frame = NONREF``), so every reference frame, and so
        every frame yielded, is decoded as before (bit for bit: tests/io/test_keyframes.py).
        A chunk that starts between keyframes, a stride and the background model's sample
        then decode less: x264's B-frames leave about 40 % of the frames non-reference, and
        skipping them saves about a quarter of the decoding between wanted frames.
        """
        idx = self._index
        if not idx.timed or idx.codec not in _SKIP_NONREF_CODECS or not self._unique_pts():
            return None
        return frozenset(idx.pts[targets[pos:]].tolist())

    def _unique_pts(self) -> bool:
        return len(self._frame_index_of()) == len(self._index.pts)

    def _decode(self, container, stream, wanted: frozenset | None = None):
        """Yield ``(pts, frame)`` from the current position; skip undecodable packets. With
        ``wanted`` (timestamps), non-reference frames of other timestamps are not decoded."""
        import av

        name = self.path.name
        cc = stream.codec_context
        skipping = False
        try:
            for packet in container.demux(stream):
                if wanted is not None and (packet.pts not in wanted) != skipping:
                    skipping = not skipping
                    cc.skip_frame = "NONREF" if skipping else "DEFAULT"
                try:
                    decoded = cc.decode(packet)
                except av.error.FFmpegError as exc:
                    logger.debug("%s: packet at pts %s not decodable: %s", name, packet.pts, exc)
                    continue
                for frame in decoded:
                    yield frame.pts, frame
        except av.error.FFmpegError as exc:
            logger.warning("%s: demuxing stopped: %s", name, exc)
            try:
                for frame in cc.decode(None):
                    yield frame.pts, frame
            except av.error.FFmpegError:
                pass
        finally:
            if skipping:
                cc.skip_frame = "DEFAULT"



__all__ = ["VideoIndex", "VideoSource", "build_video_index"]
