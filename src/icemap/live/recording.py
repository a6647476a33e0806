"""A network stream kept as it arrives: its packets remuxed, not decoded again, into one
MPEG-TS file, so that the run's report (and any later ``icemap analyze``) can read the frames
that were analysed live.

Every connection's packets are written from its first keyframe on (the source decodes from
there too), with timestamps shifted so that the file's clock runs on across reconnects: frame
``i`` of the recording is frame ``i`` of the run. Recording costs no decoding and about the
stream's bit rate in disk (a 10 Mbit/s feed: 4.5 GB an hour). A stream whose packets cannot be
remuxed (no time base, or a change of codec or size part-way) stops being recorded with one
warning; the analysis goes on.
"""

from __future__ import annotations

import logging
from fractions import Fraction
from pathlib import Path
from typing import Any

__all__ = ["RECORDING_FILE", "Recorder"]

logger = logging.getLogger(__name__)

RECORDING_FILE = "recording.ts"


class Recorder:
    """Writes the packets of one video stream, connection after connection, into ``path``."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.frames = 0              # frames the run decoded from the recorded packets
        self.stopped: str | None = None   # why recording stopped early
        self._out = None
        self._stream = None
        self._shape: tuple | None = None
        self._shift = 0              # added to this connection's timestamps (its time base)
        self._end: Fraction | None = None   # the written clock's end, s
        self._step = Fraction(1, 25)

    @property
    def active(self) -> bool:
        return self.stopped is None

    def connect(self, stream) -> None:
        """A new connection to the stream begins; its first packet sets its timestamps' shift."""
        if not self.active:
            return
        import av

        ctx = stream.codec_context
        shape = (ctx.name, ctx.width, ctx.height)
        if self._out is None:
            try:
                self._out = av.open(str(self.path), "w", format="mpegts")
                self._stream = self._out.add_stream_from_template(stream)
            except (av.error.FFmpegError, ValueError) as exc:
                self._stop(f"the stream cannot be remuxed into MPEG-TS ({exc})")
                return
            self._shape = shape
        elif shape != self._shape:
            self._stop(f"the stream changed from {self._shape[0]} {self._shape[1]}x"
                       f"{self._shape[2]} to {shape[0]} {shape[1]}x{shape[2]}")
            return
        if stream.average_rate:
            self._step = 1 / Fraction(stream.average_rate)
        self._shift = None

    def write(self, packet) -> bool:
        """Keep ``packet`` (of the stream given to :meth:`connect`); False once recording has
        stopped, so that the caller can stop counting frames into it."""
        if not self.active or self._out is None:
            return False
        if packet.size == 0:
            return True
        tb = packet.time_base
        if tb is None:
            self._stop("the stream has no time base")
            return False
        stamp = packet.dts if packet.dts is not None else packet.pts
        after = Fraction(0) if self._end is None else self._end + self._step
        if stamp is None:
            # (RTP's first packet, before the sender's clock is known): one frame on
            packet.pts = packet.dts = round(after / tb)
        else:
            if self._shift is None:   # this connection's first stamped packet follows on
                self._shift = round(after / tb) - stamp
            if packet.pts is not None:
                packet.pts += self._shift
            if packet.dts is not None:
                packet.dts += self._shift
        packet.stream = self._stream
        import av

        try:
            self._out.mux(packet)
        except (av.error.FFmpegError, ValueError) as exc:
            self._stop(f"a packet could not be written ({exc})")
            return False
        last = packet.pts if packet.pts is not None else packet.dts
        end = last * tb
        self._end = end if self._end is None else max(self._end, end)
        return True

    def count(self) -> None:
        """One more frame of the run was decoded from the recorded packets."""
        if self.active:
            self.frames += 1

    def close(self) -> dict[str, Any]:
        """Finish the file; what run.json records of it."""
        if self._out is not None:
            try:
                self._out.close()
            except Exception as exc:  # noqa: BLE001 - the analysis' outputs matter more
                self._stop(f"the file could not be finished ({exc})")
            self._out = None
        return {"path": self.path.name if self.path.exists() else None,
                "frames": self.frames, "stopped": self.stopped}

    def _stop(self, why: str) -> None:
        if self.stopped is None:
            self.stopped = why
            logger.warning("recording of the stream stopped after %d frames: %s; the analysis "
                           "goes on", self.frames, why)
