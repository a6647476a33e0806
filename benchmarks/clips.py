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
        for n, i in enumerate(picks):
            view = View(float(traj.a[i]), float(traj.b[i]), float(traj.range_m[i]),
                        float(traj.footprint_w_m[i]), float(traj.footprint_h_m[i]))
            frame = av.VideoFrame.from_ndarray(camera.render(view, i), format="bgr24")
            frame.pts = n
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    tmp.replace(path)
    return path


def loop_clip(src, dst, *, repeats: int) -> Path:
    """Write ``dst``: the packets of ``src`` ``repeats`` times, timestamps shifted each time.

    Each repetition starts with the clip's keyframe, so the result decodes as a normal video
    ``repeats`` times as long (no re-encoding).
    """
    import av

    src, dst = Path(src), Path(dst)
    tmp = dst.with_name(dst.name + ".part")
    with av.open(str(src)) as inp:
        in_stream = inp.streams.video[0]
        packets = [p for p in inp.demux(in_stream) if p.size]
        ends = [p.pts + (p.duration or 1) for p in packets]
        period = max(ends) - min(p.pts for p in packets)
        with av.open(str(tmp), "w", format="mp4") as out:
            out_stream = out.add_stream_from_template(in_stream)
            for r in range(repeats):
                shift = r * period
                for p in packets:
                    q = av.Packet(bytes(p))
                    q.pts, q.dts = p.pts + shift, p.dts + shift
                    q.duration = p.duration
                    q.is_keyframe = p.is_keyframe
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
