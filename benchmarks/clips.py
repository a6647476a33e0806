"""Test videos for the throughput benchmark: simulated under-ice clips at a camera-like bitrate.

A clip is ``frames`` frames rendered by icemap's simulator at poses spread evenly along the whole
mission rectangle (so every ice type appears in its share), encoded with libx264 at a constant
bitrate. Long videos are made by looping a clip: its packets are remuxed with shifted timestamps,
which costs no rendering or encoding.
"""

from __future__ import annotations

import logging
from fractions import Fraction
from pathlib import Path

log = logging.getLogger(__name__)


def render_clip(path, *, size: tuple[int, int], frames: int = 150, fps: float = 30.0,
                bitrate: float = 16e6, mission_frames: int = 1800, seed: int = 0) -> Path:
    """Render ``frames`` simulated frames to ``path`` (mp4, H.264 at ``bitrate`` bit/s).

    The poses are ``frames`` of a ``mission_frames``-frame mission at even steps, so the clip
    samples the whole Fig. 6 layout; a keyframe every 2 s, B-frames as libx264 chooses.
    """
    import av

    from icemap.sim.mission import MissionParams, trajectory
    from icemap.sim.render import Camera, View
    from icemap.sim.world import build_world

    path = Path(path)
    params = MissionParams(frames=mission_frames, width_px=size[0], height_px=size[1], fps=fps,
                           seed=seed)
    world = build_world(params)
    traj = trajectory(params)
    camera = Camera(world, params.size, seed=seed)
    picks = [round(i * (mission_frames - 1) / max(frames - 1, 1)) for i in range(frames)]
    rate = Fraction(fps).limit_denominator(1001)
    tmp = path.with_name(path.name + ".part")
    with av.open(str(tmp), "w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=rate)
        stream.width, stream.height = size
        stream.pix_fmt = "yuv420p"
        stream.time_base = 1 / rate
        kbps = int(bitrate / 1000)
        stream.options = {"preset": "veryfast", "g": str(round(2 * fps)),
                          "b": f"{kbps}k", "maxrate": f"{kbps}k", "bufsize": f"{2 * kbps}k",
                          "threads": "1"}
        _mux(container, stream, (
            camera.render(View(float(traj.a[i]), float(traj.b[i]), float(traj.range_m[i]),
                               float(traj.footprint_w_m[i]), float(traj.footprint_h_m[i])), i)
            for i in picks))
    tmp.replace(path)
    return path


def _mux(container, stream, images) -> None:
    """Encode BGR ``images`` as frames 0, 1, ... of ``stream`` into ``container``, then flush."""
    import av

    for n, image in enumerate(images):
        frame = av.VideoFrame.from_ndarray(image, format="bgr24")
        frame.pts = n
        for packet in stream.encode(frame):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)


def textured_frames(size: tuple[int, int], frames: int, *, seed: int = 0):
    """Busy blue ice texture panning across the view, with a coloured blob moving through it.

    Yields BGR frames: a seamless noise texture (two octaves of blurred noise, strong enough to
    give thousands of corners and SURF points a frame, like platelet ice) on ice blue, panned
    5 px a frame right and 2 px down, and an orange-yellow blob of a tenth of the frame height
    crossing the view every 10 s.
    """
    import cv2
    import numpy as np

    w, h = size
    rng = np.random.default_rng(seed)
    side = 2 * max(w, h)
    tex = np.zeros((side, side), np.float32)
    for cell, weight in ((4, 0.6), (16, 0.4)):
        small = rng.standard_normal((side // cell, side // cell)).astype(np.float32)
        tex += weight * cv2.resize(small, (side, side), interpolation=cv2.INTER_CUBIC)
    tex = np.tile(tex, (2, 2))  # pans wrap around without a seam in view
    base = np.array([200, 110, 30], np.float32)  # BGR ice blue
    gain = np.array([45, 35, 20], np.float32)
    r = h // 10
    for n in range(frames):
        x0, y0 = (5 * n) % side, (2 * n) % side
        t = tex[y0:y0 + h, x0:x0 + w, None]
        frame = np.clip(base + gain * t, 0, 255).astype(np.uint8)
        phase = (n % 300) / 300
        cx, cy = int(-r + phase * (w + 2 * r)), int(h / 2 + h / 4 * np.sin(2 * np.pi * phase))
        cv2.ellipse(frame, (cx, cy), (r, int(0.7 * r)), 15.0, 0, 360, (20, 170, 240), -1)
        yield frame


def encode(path, frames, *, size: tuple[int, int], fps: float = 30.0, bitrate: float = 16e6,
           gop: int = 60, codec: str = "h264") -> Path:
    """Encode BGR ``frames`` to an mp4 at a constant bitrate with a keyframe every ``gop``
    frames exactly (no scene-cut keyframes); ``codec`` "h264" (libx264 veryfast, B-frames as
    it chooses) or "h265" (libx265 ultrafast)."""
    import av

    path = Path(path)
    rate = Fraction(fps).limit_denominator(1001)
    kbps = int(bitrate / 1000)
    tmp = path.with_name(path.name + ".part")
    with av.open(str(tmp), "w", format="mp4") as container:
        if codec == "h264":
            stream = container.add_stream("libx264", rate=rate)
            stream.options = {"preset": "veryfast", "g": str(gop), "keyint_min": str(gop),
                              "sc_threshold": "0", "b": f"{kbps}k", "maxrate": f"{kbps}k",
                              "bufsize": f"{2 * kbps}k", "threads": "2"}
        elif codec == "h265":
            stream = container.add_stream("libx265", rate=rate)
            stream.options = {"preset": "ultrafast", "b": f"{kbps}k",
                              "x265-params": f"keyint={gop}:min-keyint={gop}:scenecut=0:"
                                             f"vbv-maxrate={kbps}:vbv-bufsize={2 * kbps}:"
                                             f"log-level=error:pools=2"}
        else:
            raise ValueError(f"codec {codec!r}: use h264 or h265")
        stream.width, stream.height = size
        stream.pix_fmt = "yuv420p"
        stream.time_base = 1 / rate
        _mux(container, stream, frames)
    tmp.replace(path)
    return path


def loop_clip(src, dst, *, repeats: int, keyframe_every: int | None = None,
              frames: int | None = None) -> Path:
    """Write ``dst``: the packets of ``src`` ``repeats`` times, timestamps shifted each time.

    Each repetition starts with the clip's keyframe, so the result decodes as a normal video
    ``repeats`` times as long (no re-encoding). With ``keyframe_every``, only the keyframes at
    multiples of that many frames stay marked as keyframes in the container: the others are
    still self-contained frames (closed GOPs), but the index no longer offers them as places
    to start decoding, so a reader must decode from the marked keyframe before, as in a video
    encoded with that keyframe spacing. ``frames`` stops after that many frames (whole GOPs of
    the source only).
    """
    import av

    src, dst = Path(src), Path(dst)
    tmp = dst.with_name(dst.name + ".part")
    with av.open(str(src)) as inp:
        in_stream = inp.streams.video[0]
        packets = [p for p in inp.demux(in_stream) if p.size]
        ends = [p.pts + (p.duration or 1) for p in packets]
        period = max(ends) - min(p.pts for p in packets)
        rank = {pts: k for k, pts in enumerate(sorted(p.pts for p in packets))}
        n = len(packets)
        with av.open(str(tmp), "w", format="mp4") as out:
            out_stream = out.add_stream_from_template(in_stream)
            gop_start = None
            for r in range(repeats):
                shift = r * period
                for p in packets:
                    index = r * n + rank[p.pts]
                    if p.is_keyframe:
                        gop_start = index
                    if frames is not None and gop_start >= frames:
                        break
                    q = av.Packet(bytes(p))
                    q.pts, q.dts = p.pts + shift, p.dts + shift
                    q.duration = p.duration
                    q.is_keyframe = p.is_keyframe and (keyframe_every is None
                                                       or index % keyframe_every == 0)
                    q.time_base = in_stream.time_base
                    q.stream = out_stream
                    out.mux(q)
    tmp.replace(dst)
    return dst


def bitrate_of(path) -> float:
    """Mean video bitrate of a file, bit/s."""
    import av

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        size = sum(p.size for p in c.demux(s))
        return 8 * size / float(s.frames / s.average_rate) if s.frames else float("nan")
