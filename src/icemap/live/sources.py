"""Where live frames come from: a network stream or capture device through PyAV, a folder that
images are written into, or a video file replayed at its own frame rate.

Each source runs in its own thread (:class:`SourceThread`) and hands every decoded frame to a
callback with the moment it was decoded; it says when it is connected, waiting for data (a stall
or a drop, after which it reconnects) or ended. The analysis never waits on it: a slow analysis
skips frames instead (:mod:`icemap.live.loop`).
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

import numpy as np

from icemap.errors import InputError
from icemap.live.recording import Recorder

__all__ = ["LiveFrame", "SourceThread", "open_live_source", "source_kind", "stream_options"]

logger = logging.getLogger(__name__)

NETWORK_SCHEMES = ("udp", "rtp", "rtsp", "rtsps", "srt", "tcp", "http", "https")
# FFmpeg's UDP receive buffer, in 188-byte MPEG-TS packets (icemap's choice: about 10 s of a
# 10 Mbit/s 1080p feed), and dropping its oldest packets rather than stopping when full.
UDP_FIFO_PACKETS = 65536
# Short probing, so that a stream starts in well under a second: FFmpeg reads this much (bytes,
# microseconds) before it settles the streams' parameters; the first keyframe completes them.
PROBE_SIZE = 262144
ANALYZE_US = 500000
# An image in a watched folder is complete once its size and time stay the same for this long.
SETTLE_S = 0.3
POLL_S = 0.1


@dataclass
class LiveFrame:
    """One decoded frame: its pixels, when it was decoded (``time.monotonic()`` and UTC), and
    its own time in the stream, s, when the source has one (a replayed file), or its file name
    (a folder).

    A stream's frame stays as the decoder gave it until :meth:`pixels` is asked for (a frame
    that is skipped is never converted to BGR, a third of a core at 1080p and 25 frames/s)."""

    image: Any
    arrived: float
    utc: datetime
    stream_s: float | None = None
    name: str | None = None
    index: int | None = None   # a replayed file's frame number

    def pixels(self) -> np.ndarray:
        """The (H, W, 3) uint8 BGR frame."""
        if not isinstance(self.image, np.ndarray):
            self.image = self.image.to_ndarray(format="bgr24")
        return self.image


def source_kind(spec: str, *, replay: bool = False) -> str:
    """``"stream"`` (a URL or an ``.sdp`` file), ``"device"`` (V4L2), ``"folder"`` or
    ``"replay"`` (a video file with ``replay``)."""
    scheme = urlsplit(spec).scheme.lower()
    if scheme in NETWORK_SCHEMES:
        return "stream"
    path = Path(spec)
    if spec.startswith("/dev/video") or spec.startswith("v4l2:"):
        return "device"
    if path.suffix.lower() == ".sdp":
        if not path.is_file():
            raise InputError(f"SDP file {spec} does not exist: give the .sdp the vehicle's "
                             f"video service writes (e.g. BlueOS, port 5600)")
        return "stream"
    if path.is_dir():
        return "folder"
    if path.is_file():
        if not replay:
            raise InputError(f"{spec} is a file: add --replay to play it at its own frame rate "
                             f"as if it were live, or analyse it with `icemap analyze`")
        return "replay"
    raise InputError(f"live source {spec!r} is neither a stream URL (udp://, rtsp://, srt://, "
                     f"tcp://, http://), an .sdp file, a V4L2 device (/dev/videoN), a folder "
                     f"nor a video file: check it")


def stream_options(spec: str) -> tuple[str, str | None, dict[str, str]]:
    """The URL, the container format and FFmpeg's options with which PyAV opens ``spec``.

    >>> url, fmt, opts = stream_options("udp://0.0.0.0:5000")
    >>> url
    'udp://0.0.0.0:5000?fifo_size=65536&overrun_nonfatal=1'
    >>> fmt, opts["rtsp_transport"] if "rtsp_transport" in opts else None
    (None, None)
    >>> stream_options("rtsp://cam/stream")[2]["rtsp_transport"]
    'tcp'
    """
    # (not fflags=nobuffer: it drops the packets read while probing, the stream's first second)
    opts = {"probesize": str(PROBE_SIZE), "analyzeduration": str(ANALYZE_US)}
    parts = urlsplit(spec)
    scheme = parts.scheme.lower()
    fmt = None
    if scheme == "udp":
        query = dict(parse_qsl(parts.query))
        query.setdefault("fifo_size", str(UDP_FIFO_PACKETS))
        query.setdefault("overrun_nonfatal", "1")
        spec = urlunsplit(parts._replace(query=urlencode(query)))
    elif scheme in ("rtsp", "rtsps"):
        opts["rtsp_transport"] = "tcp"
    elif spec.lower().endswith(".sdp"):
        fmt = "sdp"
        opts["protocol_whitelist"] = "file,udp,rtp,crypto,data"
        opts["reorder_queue_size"] = "0"
    elif spec.startswith("/dev/video") or spec.startswith("v4l2:"):
        fmt, spec = "v4l2", spec.removeprefix("v4l2:")
        opts = {}
    return spec, fmt, opts


class SourceThread(threading.Thread):
    """Reads a live source until told to stop, calling ``on_frame(LiveFrame)`` for every frame
    and ``on_state(state, text)`` when it connects (``"connected"``), loses the stream
    (``"waiting"``) or ends (``"ended"``)."""

    def __init__(self, spec: str, kind: str, *, on_frame: Callable[[LiveFrame], None],
                 on_state: Callable[[str, str], None], stall_s: float = 2.0,
                 reconnect_s: float = 0.5, recorder: Recorder | None = None):
        super().__init__(name="icemap-live-source", daemon=True)
        self.spec, self.kind = spec, kind
        self.recorder = recorder                   # keeps a network stream's packets
        self.on_frame, self.on_state = on_frame, on_state
        self.stall_s, self.reconnect_s = stall_s, reconnect_s
        self.stopping = threading.Event()
        self.size: tuple[int, int] | None = None   # (width, height) of the first frame
        self.fps: float | None = None
        self.start_time: datetime | None = None    # a replayed file's own UTC start, if any
        self.error: InputError | None = None       # why it could not read at all

    def stop(self) -> None:
        self.stopping.set()

    def run(self) -> None:
        try:
            {"stream": self._stream, "device": self._stream, "folder": self._folder,
             "replay": self._replay}[self.kind]()
        except InputError as exc:  # said as one line by the run
            self.error = exc
            self.on_state("ended", str(exc))
            return
        except Exception as exc:  # the run ends with the reason, not a silent thread
            logger.exception("live source %s failed", self.spec)
            self.on_state("ended", f"{self.spec}: {exc}")
            return
        self.on_state("ended", f"{self.spec}: ended")

    def _emit(self, image, *, stream_s: float | None = None, name: str | None = None,
              index: int | None = None, recorded: bool = False) -> None:
        if recorded:
            self.recorder.count()
        if self.size is None:
            self.size = ((image.shape[1], image.shape[0]) if isinstance(image, np.ndarray)
                         else (image.width, image.height))
        self.on_frame(LiveFrame(image=image, arrived=time.monotonic(), utc=datetime.now(UTC),
                                stream_s=stream_s, name=name, index=index))

    # ------------------------------------------------------------------ network and devices
    def _stream(self) -> None:
        import av

        url, fmt, opts = stream_options(self.spec)
        while not self.stopping.is_set():
            try:
                container = av.open(url, format=fmt, options=opts,
                                    timeout=(max(self.stall_s, 5.0), self.stall_s))
            except av.error.ProtocolNotFoundError:
                scheme = urlsplit(self.spec).scheme
                raise InputError(f"the FFmpeg inside PyAV cannot read {scheme}:// streams (it "
                                 f"was built without it): relay the stream as udp:// MPEG-TS "
                                 f"or rtsp://") from None
            except (av.error.FFmpegError, OSError) as exc:
                self.on_state("waiting", f"{self.spec}: not reachable yet ({_reason(exc)})")
                self.stopping.wait(self.reconnect_s)
                continue
            stream = None
            try:
                stream = container.streams.video[0]
                stream.thread_type = "AUTO"
                if stream.average_rate:
                    self.fps = float(stream.average_rate)
                if self._connection(container, stream):
                    return
                self.on_state("waiting", f"{self.spec}: the stream ended; waiting for it")
            except IndexError:
                self.on_state("waiting", f"{self.spec}: no video stream in it yet")
            except (av.error.FFmpegError, OSError) as exc:
                self.on_state("waiting", f"{self.spec}: stalled or dropped ({_reason(exc)}); "
                                         f"reconnecting")
            finally:
                if stream is not None:
                    self._drain(stream)
                container.close()
            self.stopping.wait(self.reconnect_s)

    def _connection(self, container, stream) -> bool:
        """Decode one connection's packets from its first keyframe on (what comes before it
        cannot be decoded whole), keeping them in the recording; True when told to stop."""
        keyframe = self.kind == "device"   # a capture device's frames stand alone
        connected = False
        for packet in container.demux(stream):
            if not keyframe:
                if not packet.is_keyframe:
                    continue
                keyframe = True
                if self.recorder is not None:
                    self.recorder.connect(stream)
            frames = packet.decode()   # before the recorder re-stamps the packet
            kept = self.recorder is not None and self.recorder.write(packet)
            for frame in frames:
                if not connected:
                    self.on_state("connected", f"{self.spec}: receiving "
                                               f"{frame.width}x{frame.height}")
                    connected = True
                self._emit(frame, recorded=kept)
                if self.stopping.is_set():
                    return True
        return False

    def _drain(self, stream) -> None:
        """The frames the decoder still holds when a connection ends (its threads keep a few):
        they were received, and they are in the recording."""
        import av

        try:
            for frame in stream.codec_context.decode(None):
                self._emit(frame, recorded=self.recorder is not None and self.recorder.active)
        except (av.error.FFmpegError, ValueError):
            pass

    # ------------------------------------------------------------------ a folder of images
    def _folder(self) -> None:
        import cv2
        from natsort import natsorted

        from icemap.io.images import IMAGE_SUFFIXES

        folder = Path(self.spec)
        seen: set[str] = set()
        pending: dict[str, tuple[int, int, float]] = {}  # name -> (size, mtime, first seen same)
        self.on_state("connected", f"{folder}: watching for new images")
        while not self.stopping.is_set():
            now = time.monotonic()
            ready = []
            with os.scandir(folder) as entries:
                for e in entries:
                    if e.name in seen or not e.is_file() or e.name.startswith("."):
                        continue
                    if Path(e.name).suffix.lower() not in IMAGE_SUFFIXES:
                        continue
                    st = e.stat()
                    sig = (st.st_size, st.st_mtime_ns)
                    old = pending.get(e.name)
                    if old is None or old[:2] != sig:
                        pending[e.name] = (*sig, now)
                    elif now - old[2] >= SETTLE_S and st.st_size > 0:
                        ready.append(e.name)
            for name in natsorted(ready):
                image = cv2.imread(str(folder / name), cv2.IMREAD_COLOR)
                if image is None:  # still being written (or not an image): look again
                    pending.pop(name, None)
                    continue
                seen.add(name)
                pending.pop(name, None)
                self._emit(image, name=name)
            self.stopping.wait(POLL_S)

    # ------------------------------------------------------------------ a replayed file
    def _replay(self) -> None:
        from icemap.io.sources import open_source

        with open_source(self.spec, threads=2) as src:
            self.fps, self.start_time = src.fps, src.start_time
            self.on_state("connected", f"{self.spec}: replaying at "
                                       f"{src.fps or 0:.3g} frames/s")
            t0 = time.monotonic()
            for index, time_s, image in src.read_range(0, None, 1):
                wait = t0 + time_s - time.monotonic()
                if wait > 0 and self.stopping.wait(wait):
                    return
                if self.stopping.is_set():
                    return
                self._emit(image, stream_s=float(time_s), index=int(index))


def _reason(exc: BaseException) -> str:
    return getattr(exc, "strerror", None) or str(exc) or type(exc).__name__


def open_live_source(spec: str, *, replay: bool, on_frame, on_state, stall_s: float = 2.0,
                     record: Path | None = None) -> SourceThread:
    """The reader thread of ``spec`` (not started); a network stream is kept in the file
    ``record`` when one is given."""
    kind = source_kind(str(spec), replay=replay)
    recorder = Recorder(record) if record is not None and kind == "stream" else None
    return SourceThread(str(spec), kind, on_frame=on_frame, on_state=on_state,
                        stall_s=stall_s, recorder=recorder)
