"""Live sources made inside the tests: frames of a small under-ice scene, an MPEG-TS stream sent
over UDP on the loopback at real-time pace (PyAV), a video file to replay."""

from __future__ import annotations

import socket
import threading
import time

import av
import cv2
import numpy as np
import pytest

W, H, FPS = 320, 192, 10


def scene(i: int) -> np.ndarray:
    """Blue ice with platelets sliding past and, from frame 20 to 34, a yellow sponge."""
    rng = np.random.default_rng(1000 + i)
    img = np.zeros((H, W, 3), np.uint8)
    img[:] = (200, 110, 30)
    for _ in range(30):
        x = int((rng.integers(0, W) + 4 * i) % W)
        y = int(rng.integers(0, H))
        cv2.ellipse(img, (x, y), (7, 3), float(rng.integers(0, 180)), 0, 360, (240, 170, 90), -1)
    if 20 <= i < 35:
        cv2.circle(img, (40 + 8 * (i - 20), 90), 16, (20, 210, 230), -1)
    return img


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# what a topside encoder sends: a keyframe every second, no B-frames, the parameter sets
# repeated (a receiver that joins late or reconnects can decode)
LIVE_X264 = {"bf": "0", "tune": "zerolatency", "preset": "ultrafast",
             "x264-params": "repeat-headers=1"}


def h264_stream(container, fps: int, **options):
    stream = container.add_stream("libx264", rate=fps)
    stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
    stream.options = {"g": str(fps), **options}
    return stream


def encode(container, stream, i: int | None) -> None:
    """Frame ``i`` of the scene into ``container`` (None: flush the encoder)."""
    frame = None if i is None else av.VideoFrame.from_ndarray(scene(i), format="bgr24")
    for packet in stream.encode(frame):
        container.mux(packet)


def write_video(path, n: int, fps: int = FPS):
    container = av.open(str(path), "w")
    stream = h264_stream(container, fps, crf="12", bf="0")
    for i in [*range(n), None]:
        encode(container, stream, i)
    container.close()
    return path


class UdpSender(threading.Thread):
    """MPEG-TS (H.264) to udp://127.0.0.1:PORT at ``fps``, frames ``0..n-1``; ``pause=(i, s)``
    stops sending for ``s`` seconds before frame ``i`` (a dropped link)."""

    def __init__(self, port: int, n: int, *, fps: int = FPS, pause: tuple[int, float] | None = None,
                 start_delay: float = 0.5):
        super().__init__(daemon=True)
        self.port, self.n, self.fps, self.pause, self.start_delay = port, n, fps, pause, start_delay
        self.sent = 0

    def run(self):
        time.sleep(self.start_delay)
        container = av.open(f"udp://127.0.0.1:{self.port}?pkt_size=1316", "w", format="mpegts")
        stream = h264_stream(container, self.fps, crf="18", **LIVE_X264)
        t0 = time.monotonic()
        for i in range(self.n):
            if self.pause is not None and i == self.pause[0]:
                time.sleep(self.pause[1])
                t0 += self.pause[1]
            wait = t0 + i / self.fps - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            encode(container, stream, i)
            self.sent += 1
        encode(container, stream, None)
        container.close()


@pytest.fixture(scope="session")
def clip(tmp_path_factory):
    """A 4-s video of the scene (40 frames at 10 frames/s)."""
    return write_video(tmp_path_factory.mktemp("live") / "dive.mp4", 40)


def rtp_sender(port: int, n: int, *, fps: int = FPS, start_delay: float = 0.3):
    """A thread sending RTP/H.264 to 127.0.0.1:PORT (as BlueOS does on UDP 5600), and the SDP
    text that describes it."""
    sdp = (f"v=0\no=- 0 0 IN IP4 127.0.0.1\ns=icemap test\nc=IN IP4 127.0.0.1\nt=0 0\n"
           f"m=video {port} RTP/AVP 96\na=rtpmap:96 H264/90000\n"
           f"a=fmtp:96 packetization-mode=1\n")

    def send():
        time.sleep(start_delay)
        container = av.open(f"rtp://127.0.0.1:{port}", "w", format="rtp")
        stream = h264_stream(container, fps, **LIVE_X264)
        t0 = time.monotonic()
        for i in range(n):
            time.sleep(max(0.0, t0 + i / fps - time.monotonic()))
            encode(container, stream, i)
        encode(container, stream, None)
        container.close()

    return threading.Thread(target=send, daemon=True), sdp


def mpegts_bytes(n: int, fps: int = FPS) -> bytes:
    """``n`` frames of the scene as an MPEG-TS byte stream."""
    import io

    buf = io.BytesIO()
    container = av.open(buf, "w", format="mpegts")
    stream = h264_stream(container, fps, **LIVE_X264)
    for i in [*range(n), None]:
        encode(container, stream, i)
    container.close()
    return buf.getvalue()


def tcp_server(data: bytes, seconds: float):
    """A thread serving ``data`` to the first client of 127.0.0.1:PORT over ``seconds``, then
    closing; and the port."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    server.settimeout(60)
    port = server.getsockname()[1]

    def serve():
        with server:
            conn, _ = server.accept()
            with conn:
                step = max(1, len(data) // 100)
                for k in range(0, len(data), step):
                    conn.sendall(data[k:k + step])
                    time.sleep(seconds / 100)

    return threading.Thread(target=serve, daemon=True), port
