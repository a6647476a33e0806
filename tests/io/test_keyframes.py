"""Keyframe indices of a video, and chunk boundaries moved onto them (less decoding per chunk)."""

import numpy as np
from conftest import decode_pattern, write_video

from icemap.io.sources import open_source
from icemap.pipeline.chunks import plan_chunks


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
    assert [(c.start, c.stop) for c in plan_chunks(5, 103, stride=2, chunk_frames=10)] == [
        (5, 20), (20, 40), (40, 60), (60, 80), (80, 100), (100, 103)]


def test_boundaries_move_to_the_next_keyframe():
    kf = [0, 33, 92, 150, 183, 242, 300]
    chunks = plan_chunks(0, 330, stride=1, chunk_frames=120, keyframes=kf)
    assert [(c.id, c.start, c.stop) for c in chunks] == [(0, 0, 150), (1, 150, 242),
                                                         (2, 242, 330)]


def test_boundary_stays_when_no_keyframe_before_the_next_one():
    # no keyframe in [100, 200): the boundary at 100 stays; 200 moves to 250
    chunks = plan_chunks(0, 400, stride=1, chunk_frames=100, keyframes=[0, 250, 260])
    assert [(c.start, c.stop) for c in chunks] == [(0, 100), (100, 250), (250, 300),
                                                   (300, 400)]


def test_aligned_chunks_cover_every_frame_once():
    kf = np.arange(0, 1000, 37) + 5
    for start, stride in ((0, 1), (13, 3), (400, 7)):
        chunks = plan_chunks(start, 997, stride=stride, chunk_frames=20, keyframes=kf)
        covered = np.concatenate([np.arange(c.start, c.stop) for c in chunks])
        np.testing.assert_array_equal(covered, np.arange(start, 997))
        assert [c.id for c in chunks] == list(range(len(chunks)))
