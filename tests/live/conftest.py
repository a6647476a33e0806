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


def http_server(data: bytes, seconds: float):
    """A thread serving ``data`` as a live MPEG-TS response (sent over ``seconds``) to the first
    GET of http://127.0.0.1:PORT/live.ts, 404 after it (the topside stopped sending); and the
    port. Stop it with ``shutdown()`` and ``server_close()``."""
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    served = []

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self):
            if served or self.path != "/live.ts":
                self.send_error(404)
                return
            served.append(self.path)
            self.send_response(200)
            self.send_header("Content-Type", "video/mp2t")
            self.end_headers()
            step = max(1, len(data) // 100)
            for k in range(0, len(data), step):
                self.wfile.write(data[k:k + step])
                self.wfile.flush()
                time.sleep(seconds / 100)

        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    return server, server.server_address[1]


class RtspServer(threading.Thread):
    """The least of an RTSP server a camera or a topside encoder is, for one client over TCP:
    it answers OPTIONS, DESCRIBE (an SDP for H.264 on payload 96), SETUP (interleaved channels
    0-1 only: what ``rtsp_transport=tcp`` asks for) and PLAY, then sends ``n`` frames of the
    scene at real-time pace, each RTP packet framed as RFC 2326 section 10.12 says (``$``,
    channel, length). The RTP packets are PyAV's own RTP muxer's, caught on a loopback UDP port.
    ``url`` is what to open."""

    def __init__(self, n: int, *, fps: int = FPS):
        super().__init__(daemon=True)
        self.n, self.fps = n, fps
        self.server = socket.socket()
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(1)
        self.server.settimeout(60)
        self.url = f"rtsp://127.0.0.1:{self.server.getsockname()[1]}/stream1"
        self.methods: list[str] = []

    def run(self):
        with self.server:
            conn, _ = self.server.accept()
            with conn:
                reader = conn.makefile("rb")
                while True:
                    method, headers = self._request(reader)
                    if method is None:
                        return
                    self.methods.append(method)
                    self._answer(conn, method, headers)
                    if method == "PLAY":
                        self._play(conn)
                        return

    @staticmethod
    def _request(reader):
        line = reader.readline().decode()
        if not line:
            return None, {}
        headers = {}
        while (h := reader.readline().decode().strip()):
            k, _, v = h.partition(":")
            headers[k.strip().lower()] = v.strip()
        if int(headers.get("content-length", 0)):
            reader.read(int(headers["content-length"]))
        return line.split()[0], headers

    def _answer(self, conn, method, headers):
        extra, body = [], b""
        if method == "OPTIONS":
            extra.append("Public: OPTIONS, DESCRIBE, SETUP, PLAY, TEARDOWN")
        elif method == "DESCRIBE":
            body = (f"v=0\r\no=- 0 0 IN IP4 127.0.0.1\r\ns=icemap test\r\nt=0 0\r\n"
                    f"m=video 0 RTP/AVP 96\r\na=rtpmap:96 H264/90000\r\n"
                    f"a=fmtp:96 packetization-mode=1\r\na=control:track0\r\n").encode()
            extra += ["Content-Type: application/sdp", f"Content-Base: {self.url}/"]
        elif method == "SETUP":
            assert "interleaved=0-1" in headers.get("transport", ""), headers  # TCP, as asked
            extra += ["Transport: RTP/AVP/TCP;unicast;interleaved=0-1", "Session: 1234"]
        elif method == "PLAY":
            extra.append("Session: 1234")
        lines = ["RTSP/1.0 200 OK", f"CSeq: {headers.get('cseq', '0')}", *extra,
                 f"Content-Length: {len(body)}"]
        conn.sendall(("\r\n".join(lines) + "\r\n\r\n").encode() + body)

    def _play(self, conn):
        import struct

        catch = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        catch.bind(("127.0.0.1", 0))
        catch.settimeout(0.5)
        port = catch.getsockname()[1]
        sender, _ = rtp_sender(port, self.n, fps=self.fps, start_delay=0.0)
        sender.start()
        with catch:
            while True:
                try:
                    packet = catch.recv(65536)
                except TimeoutError:
                    if not sender.is_alive():
                        return
                    continue
                try:
                    conn.sendall(b"$" + struct.pack(">BH", 0, len(packet)) + packet)
                except OSError:       # the client went away
                    return
