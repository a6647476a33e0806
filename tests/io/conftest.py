"""Small videos written inside the tests: frame ``i`` shows ``i`` in binary as 8 blocks."""

from __future__ import annotations

from fractions import Fraction

import av
import numpy as np
import pytest

W, H = 160, 96


def pattern(i: int, *, w: int = W, h: int = H, seed: int | None = None) -> np.ndarray:
    """Frame ``i``: top half = bits of ``i`` as 8 blocks (white = 1), bottom half = noise."""
    rng = np.random.default_rng(i if seed is None else seed)
    img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    for b in range(8):
        img[: h // 2, b * w // 8:(b + 1) * w // 8] = 255 if (i >> b) & 1 else 0
    return img


def decode_pattern(frame: np.ndarray) -> int:
    h, w = frame.shape[:2]
    m = min(4, w // 32)  # stay off the block edges, where compression blurs
    band = frame[m: h // 2 - m]
    return sum(int(band[:, b * w // 8 + m:(b + 1) * w // 8 - m].mean() > 128) << b
               for b in range(8))


def write_video(path, *, n=40, codec="libx264", options=None, rate=25, container_options=None,
                metadata=None, stream_metadata=None, bad_packets=(), junk=None, pts=None, w=W,
                h=H):
    """Write ``n`` pattern frames; packets whose decode-order number is in ``bad_packets`` are
    replaced by ``junk`` bytes (default: same-size random bytes)."""
    if options is None and codec == "libx264":
        options = {"bf": "3", "g": "10", "sc_threshold": "0"}
    container = av.open(str(path), "w", options=container_options or {})
    if metadata:
        container.metadata.update(metadata)
    stream = container.add_stream(codec, rate=rate)
    if stream_metadata:
        stream.metadata.update(stream_metadata)
    stream.width, stream.height = w, h
    stream.pix_fmt = "yuvj420p" if codec == "mjpeg" else "yuv420p"
    if pts is not None:
        stream.codec_context.time_base = stream.time_base = Fraction(1, 1000)
    if options:
        stream.options = options
    rng = np.random.default_rng(123)
    count = 0

    def mux(packet):
        nonlocal count
        if count in bad_packets:
            data = junk if junk is not None else rng.integers(0, 256, packet.size,
                                                              dtype=np.uint8).tobytes()
            bad = av.Packet(data)
            bad.pts, bad.dts, bad.time_base = packet.pts, packet.dts, packet.time_base
            bad.stream = packet.stream
            bad.is_keyframe = packet.is_keyframe
            packet = bad
        count += 1
        container.mux(packet)

    for i in range(n):
        frame = av.VideoFrame.from_ndarray(pattern(i, w=w, h=h), format="bgr24")
        if pts is not None:
            frame.pts = pts[i]
        for packet in stream.encode(frame):
            mux(packet)
    for packet in stream.encode():
        mux(packet)
    container.close()
    return path


@pytest.fixture(scope="session")
def videos(tmp_path_factory):
    """A few small videos shared by the tests (written once per session)."""
    root = tmp_path_factory.mktemp("videos")
    out = {
        "mp4": write_video(root / "bframes.mp4", container_options={"movflags": "+faststart"}),
        "mkv": write_video(root / "bframes.mkv"),
        "avi": write_video(root / "mjpeg.avi", codec="mjpeg"),
        "mjpeg_mkv": write_video(root / "mjpeg.mkv", codec="mjpeg"),
    }
    return out
