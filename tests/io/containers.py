"""Video files as vehicles and cameras write them, made in the tests with PyAV (FFmpeg's own muxers).

Each writer makes a small file of one container case: an MP4 trimmed without re-encoding (an edit
list over pre-roll packets with negative timestamps), variable frame rate, H.265 at 59.94 frames/s
with an audio stream, MPEG-TS whose timestamps start high or wrap. :func:`pyav_decode` is the
reference every case is compared with: what PyAV's plain decode loop presents.
"""

from __future__ import annotations

from fractions import Fraction

import av
import numpy as np
from conftest import pattern, write_video

NTSC = Fraction(30000, 1001)


def pyav_decode(path, **options):
    """(frame count, times in s, stream rate) as PyAV's decode loop presents them."""
    with av.open(str(path), options=options) as container:
        stream = container.streams.video[0]
        rate = stream.guessed_rate
        times = [float(frame.pts * frame.time_base) for frame in container.decode(stream)]
    return len(times), np.asarray(times), rate


def packet_pts(path, **options):
    """Timestamps of the video packets in file order (``options``: demuxer options)."""
    with av.open(str(path), options=options) as container:
        stream = container.streams.video[0]
        return [p.pts for p in container.demux(stream) if p.size]


def write_trimmed_mp4(path, *, n=400, first=117, last=389, gop=30, faststart=False):
    """An MP4 cut from ``first`` to ``last`` without re-encoding, as ``ffmpeg -ss T -i IN -c copy``
    does: the packets from the keyframe before ``first`` are kept (the pre-roll, with negative
    timestamps) and the muxer writes an edit list that starts the presentation at ``first``.

    The source is H.264 with B-frames at 30000/1001 frames/s, keyframes every ``gop`` frames;
    frame ``k`` of the trimmed file shows ``pattern(first + k)``. ``last`` should end a group of
    pictures (the frame before a keyframe), or its B-frames lose the frame they refer to. The
    defaults give the AUV case of 27 negative timestamps: 300 packets, 273 frames, as
    ``ffmpeg -ss 3.9 -i SOURCE -c copy -t 9.04`` cuts the same source. ``faststart`` puts the
    index first, so that a copy cut short can still be opened.
    """
    src = write_video(path.with_name(path.stem + "-source.mp4"), n=n, rate=NTSC,
                      options={"bf": "3", "g": str(gop), "sc_threshold": "0"})
    with av.open(str(src)) as inp:
        stream = inp.streams.video[0]
        packets = [p for p in inp.demux(stream) if p.size]
        order = sorted(p.pts for p in packets)
        keyframe = max(p.pts for p in packets if p.is_keyframe and p.pts <= order[first])
        offset = order[first]
        options = {"movflags": "+faststart"} if faststart else {}
        with av.open(str(path), "w", options=options) as out:
            o = out.add_stream_from_template(stream)
            for p in packets:
                if keyframe <= p.pts <= order[last]:
                    p.pts -= offset
                    p.dts -= offset
                    p.stream = o
                    out.mux(p)
    return path


def write_vfr_mp4(path, durations_ms):
    """A phone-style variable-frame-rate MP4: frame ``i`` lasts ``durations_ms[i]`` ms."""
    pts = np.concatenate([[0], np.cumsum(durations_ms[:-1])]).astype(int).tolist()
    return write_video(path, n=len(pts), pts=pts, rate=30)


def write_hevc_with_audio(path, *, n=30, rate=Fraction(60000, 1001)):
    """H.265 at 59.94 frames/s with an AAC audio track, in MP4 (as ROV recorders write)."""
    with av.open(str(path), "w") as out:
        video = out.add_stream("libx265", rate=rate)
        video.width, video.height, video.pix_fmt = 160, 96, "yuv420p"
        video.options = {"x265-params": "log-level=none:bframes=3:keyint=15"}
        audio = out.add_stream("aac", rate=48000)
        audio.layout = "mono"
        samples = 0
        for i in range(n):
            for packet in video.encode(av.VideoFrame.from_ndarray(pattern(i), format="bgr24")):
                out.mux(packet)
            while samples < (i + 1) * 48000 / float(rate):
                frame = av.AudioFrame.from_ndarray(np.zeros((1, 1024), np.float32),
                                                   format="fltp", layout="mono")
                frame.sample_rate, frame.pts = 48000, samples
                samples += 1024
                for packet in audio.encode(frame):
                    out.mux(packet)
        for stream in (video, audio):
            for packet in stream.encode():
                out.mux(packet)
    return path


def write_ts(path, *, first_s, n=60, rate=25):
    """MPEG-TS whose first frame is stamped ``first_s`` (the 90 kHz clock wraps at 2**33)."""
    with av.open(str(path), "w", format="mpegts") as out:
        stream = out.add_stream("libx264", rate=rate)
        stream.width, stream.height, stream.pix_fmt = 160, 96, "yuv420p"
        stream.options = {"bf": "2", "g": "12"}
        stream.codec_context.time_base = Fraction(1, 90000)
        start = round(first_s * 90000)
        for i in range(n):
            frame = av.VideoFrame.from_ndarray(pattern(i), format="bgr24")
            frame.pts = start + i * 90000 // rate
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return path


TS_WRAP_S = 2**33 / 90000  # 26.5 h
TS_MUX_DELAY_S = 0.7  # FFmpeg's mpegts muxer adds its max_delay to every timestamp
