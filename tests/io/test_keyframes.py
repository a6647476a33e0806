"""Keyframe indices of a video, and chunk boundaries moved onto them (less decoding per chunk);
the planner between keyframes is tested in tests/pipeline/test_planner.py."""

import numpy as np
import pytest
from conftest import decode_pattern, write_video

from icemap.io.sources import open_source
from icemap.pipeline.planner import plan


def test_keyframe_indices_are_where_gops_start(tmp_path):
    path = tmp_path / "v.mp4"
    write_video(path, n=35)  # a keyframe every 10 frames, B-frames
    with open_source(path) as src:
        kf = src.keyframe_indices()
        np.testing.assert_array_equal(kf, [0, 10, 20, 30])
        # decoding can start there: a read from a keyframe needs no earlier frame
        frames = list(src.read_range(20, 23))
        assert [decode_pattern(f) for _, _, f in frames] == [20, 21, 22]


def test_plan_without_keyframes_is_unchanged():
    assert [(c.start, c.stop) for c in plan(5, 103, stride=2, chunk_frames=10).chunks] == [
        (5, 20), (20, 40), (40, 60), (60, 80), (80, 100), (100, 103)]


def test_boundaries_move_to_the_next_keyframe():
    kf = [0, 8, 23, 37, 45, 60, 75]
    chunks = plan(0, 82, stride=1, chunk_frames=30, keyframes=kf).chunks
    assert [(c.id, c.start, c.stop) for c in chunks] == [(0, 0, 37), (1, 37, 60), (2, 60, 82)]


def test_boundary_without_keyframe_before_the_next_one_is_dropped_for_one_worker():
    # no keyframe in [25, 50) nor after 75: those boundaries go; 50 moves to 62. One worker
    # gains nothing from chunks between keyframes, so every chunk starts on one.
    chunks = plan(0, 100, stride=1, chunk_frames=25, keyframes=[0, 62, 65]).chunks
    assert [(c.start, c.stop) for c in chunks] == [(0, 62), (62, 100)]


def test_the_last_two_spans_are_cut_four_times_finer():
    chunks = plan(0, 1000, stride=1, chunk_frames=120).chunks
    assert [(c.start, c.stop) for c in chunks] == (
        [(k, k + 120) for k in range(0, 840, 120)]
        + [(840, 870), (870, 900), (900, 930), (930, 960), (960, 990), (990, 1000)])
    # with a stride, in selected frames: 40 a chunk, 10 at the end
    chunks = plan(0, 800, stride=2, chunk_frames=40).chunks
    assert [(c.start, c.stop) for c in chunks][-9:] == [
        (560, 640)] + [(k, k + 20) for k in range(640, 800, 20)]
    # a run of at most two spans, or with fine chunks under 10 frames, is not cut finer
    assert len(plan(0, 240, stride=1, chunk_frames=120).chunks) == 2
    assert len(plan(0, 1000, stride=1, chunk_frames=36).chunks) == 28


def test_fine_tail_boundaries_move_onto_keyframes():
    kf = list(range(0, 1000, 60))  # a 2 s GOP at 30 frames/s
    chunks = plan(0, 1000, stride=1, chunk_frames=120, keyframes=kf).chunks
    # 870 and 930 have no keyframe before the next boundary; 900 and 960 are keyframes
    assert [(c.start, c.stop) for c in chunks][-3:] == [(840, 900), (900, 960), (960, 1000)]
    kf = [0, 845, 880, 899, 931, 995]
    chunks = plan(0, 1000, stride=1, chunk_frames=120, keyframes=kf).chunks
    # 840 -> 845, 870 -> 880; 900 has no keyframe before 930 (899 is behind it): dropped
    assert [(c.start, c.stop) for c in chunks] == [
        (0, 845), (845, 880), (880, 931), (931, 995), (995, 1000)]


def test_aligned_chunks_cover_every_frame_once():
    kf = np.arange(0, 1000, 37) + 5
    for start, stride in ((0, 1), (13, 3), (400, 7)):
        chunks = plan(start, 997, stride=stride, chunk_frames=20, keyframes=kf).chunks
        covered = np.concatenate([np.arange(c.start, c.stop) for c in chunks])
        np.testing.assert_array_equal(covered, np.arange(start, 997))
        assert [c.id for c in chunks] == list(range(len(chunks)))


def _busy_video(path, codec, n=48):
    """A moving noise texture (real B-frames: x264's and x265's defaults choose them)."""
    import av

    rng = np.random.default_rng(7)
    tex = rng.integers(0, 256, (160, 256, 3), dtype=np.uint8)
    with av.open(str(path), "w") as container:
        stream = container.add_stream(codec, rate=25)
        stream.width, stream.height, stream.pix_fmt = 128, 96, "yuv420p"
        if codec == "libx264":
            stream.options = {"g": "24", "sc_threshold": "0"}
        else:
            stream.options = {"x265-params": "keyint=24:min-keyint=24:scenecut=0:log-level=error"}
        for k in range(n):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(
                tex[k % 40: k % 40 + 96, 2 * k: 2 * k + 128]), format="bgr24")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def _every_frame(path):
    import av

    with av.open(str(path)) as container:
        frames = sorted(((f.pts, f.to_ndarray(format="bgr24"))
                         for f in container.decode(video=0)), key=lambda pf: pf[0])
    return [image for _, image in frames]


@pytest.mark.parametrize("codec", ["libx264", "libx265"])
@pytest.mark.parametrize("threads", [1, 2])
def test_frames_skipped_undecoded_leave_the_others_bit_identical(tmp_path, codec, threads):
    # Between the frames a read wants, frames no other frame refers to are not decoded
    # (skip_frame NONREF); every frame it yields equals a full decode's.
    path = tmp_path / "busy.mp4"
    _busy_video(path, codec)
    full = _every_frame(path)
    decoded = []
    with open_source(path, threads=threads) as src:
        plain_decode = src._decode

        def counting(*args, **kwargs):
            for item in plain_decode(*args, **kwargs):
                decoded.append(item[0])
                yield item

        src._decode = counting
        for start, stop, stride in ((0, 48, 3), (13, 40, 1), (5, 48, 7), (30, 31, 1)):
            decoded.clear()
            got = list(src.read_range(start, stop, stride))
            # a stride selects the frames whose index is a multiple of it
            assert [i for i, _, _ in got] == [i for i in range(start, stop) if i % stride == 0]
            for i, _, image in got:
                np.testing.assert_array_equal(image, full[i])
            if stride == 3:
                # frames were left out: fewer decoded than the 48 packets
                assert len(decoded) < 48
        # a sparse read (the background model's sample) seeks to the keyframe at 24 instead
        # of decoding frames 2..23 for nothing
        decoded.clear()
        got = list(src.read_frames([1, 30, 47]))
        assert [i for i, _, _ in got] == [1, 30, 47]
        for i, _, image in got:
            np.testing.assert_array_equal(image, full[i])
        assert not set(decoded) & set(src.index_state().pts[4:24].tolist())
