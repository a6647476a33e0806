"""The chunk planner: balanced chunks whatever the keyframe spacing, and the same tables for
every plan."""

import heapq
import json
import signal

import av
import numpy as np
import pytest
from helpers import assert_same_tables, run, run_until_chunks
from hypothesis import given, settings
from hypothesis import strategies as st

from icemap.io.sources import open_source
from icemap.pipeline.planner import ChunkPlan, plan

SHARE = 0.2


def loads(chunks, keyframes, workers, share=SHARE):
    """Each worker's frames of work when they take the chunks in order, the next one when free:
    a chunk analyses its frames and first decodes those since the keyframe before its start."""
    kf = np.asarray(keyframes)
    free = [0.0] * workers
    for c in chunks:
        key = kf[kf <= c.start].max()
        heapq.heappush(free, heapq.heappop(free) + (c.stop - c.start) + share * (c.start - key))
    return sorted(free)


def starts_between(chunks, keyframes):
    return [c.start for c in chunks if c.start not in set(keyframes)]


def test_dense_keyframes_keep_chunks_on_keyframes_and_balance():
    kf = list(range(0, 1800, 30))
    p = plan(0, 1800, stride=1, chunk_frames=120, keyframes=kf, workers=2, decode_share=SHARE)
    assert starts_between(p.chunks, kf) == []
    a, b = loads(p.chunks, kf, 2)
    assert b <= 0.52 * 1800 and b - a <= 60  # within one fine tail chunk of each other
    assert p.strategy == "keyframes" and p.between == 0


def test_sparse_keyframes_cut_between_them():
    # x264's default on a 10 s clip: keyframes at 0 and 249 only
    kf = [0, 249]
    p = plan(0, 300, stride=1, chunk_frames=120, keyframes=kf, workers=2, decode_share=SHARE)
    only_keyframes = plan(0, 300, stride=1, chunk_frames=120, keyframes=kf, workers=1)
    assert [(c.start, c.stop) for c in only_keyframes.chunks] == [(0, 249), (249, 300)]
    assert max(loads(only_keyframes.chunks, kf, 2)) == 249  # one worker does 83 % of the work
    assert len(starts_between(p.chunks, kf)) >= 1
    assert max(loads(p.chunks, kf, 2)) <= 0.6 * 300
    assert p.strategy == "between keyframes"
    assert p.modelled["plan"] < p.modelled["keyframes_only"]


def test_one_keyframe_only():
    # a stream with a keyframe at its start only: the second worker's chunk decodes from 0
    p = plan(0, 1000, stride=1, chunk_frames=120, keyframes=[0], workers=2, decode_share=SHARE)
    assert len(p.chunks) >= 2
    a, b = loads(p.chunks, [0], 2)
    # the best two-way split: x = (1000 - x) + 0.2 x, x = 555.6 frames of work each
    assert 555 <= b <= 0.6 * 1000


def test_sparse_keyframes_on_four_workers():
    kf = list(range(0, 1800, 600))  # a 20 s GOP: three keyframes in a minute
    p = plan(0, 1800, stride=1, chunk_frames=120, keyframes=kf, workers=4, decode_share=SHARE)
    assert max(loads(p.chunks, kf, 4)) <= 0.3 * 1800  # keyframes only: 600 = 0.33


def test_one_worker_never_starts_between_keyframes():
    kf = list(range(0, 1800, 250))
    p = plan(0, 1800, stride=1, chunk_frames=120, keyframes=kf, workers=1)
    assert starts_between(p.chunks, kf) == []


def test_without_keyframes_the_edges_are_nominal():
    p = plan(5, 103, stride=2, chunk_frames=10, workers=2)
    assert [(c.start, c.stop) for c in p.chunks] == [
        (5, 20), (20, 40), (40, 60), (60, 80), (80, 100), (100, 103)]
    assert p.strategy == "nominal"


def test_plan_record_round_trip():
    p = plan(0, 300, stride=1, chunk_frames=120, keyframes=[0, 249], workers=2)
    back = ChunkPlan.from_record(p.describe())
    assert back.chunks == p.chunks and back.strategy == p.strategy
    assert back.describe() == p.describe()


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 3000), first=st.integers(0, 200), gop=st.integers(1, 800),
       stride=st.integers(1, 7), workers=st.integers(1, 4), chunk=st.integers(5, 200))
def test_every_frame_once_deterministic(n, first, gop, stride, workers, chunk):
    start, stop = min(first, n - 1), n
    kf = list(range(0, n, gop))
    a = plan(start, stop, stride=stride, chunk_frames=chunk, keyframes=kf, workers=workers)
    b = plan(start, stop, stride=stride, chunk_frames=chunk, keyframes=kf, workers=workers)
    assert a == b
    covered = np.concatenate([np.arange(c.start, c.stop) for c in a.chunks])
    np.testing.assert_array_equal(covered, np.arange(start, stop))
    assert [c.id for c in a.chunks] == list(range(len(a.chunks)))


W, H, FPS = 320, 192, 10


def mission_frame(i: int) -> np.ndarray:
    """Blue ice with platelets moving with the camera and a yellow sponge drifting through."""
    import cv2

    rng = np.random.default_rng(1000 + i)
    img = np.zeros((H, W, 3), np.uint8)
    img[:] = (200, 110, 30)
    for _ in range(30):
        x, y = int((rng.integers(0, W) + 4 * i) % W), int(rng.integers(0, H))
        cv2.ellipse(img, (x, y), (7, 3), float(rng.integers(0, 180)), 0, 360, (240, 170, 90), -1)
    cv2.circle(img, (40 + 5 * i, 90), 14, (20, 210, 230), -1)
    return img


@pytest.fixture(scope="module")
def long_gop_video(tmp_path_factory):
    """300 frames of the test mission encoded as x264 does by default: keyframes at 0 and 250."""
    path = tmp_path_factory.mktemp("gop250") / "dive.mp4"
    container = av.open(str(path), "w")
    stream = container.add_stream("libx264", rate=FPS)
    stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
    stream.options = {"crf": "12", "g": "250", "bf": "2", "sc_threshold": "0"}
    for i in range(300):
        frame = av.VideoFrame.from_ndarray(mission_frame(i % 48), format="bgr24")
        for packet in stream.encode(frame):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()
    return path


def chunk_spans(out):
    """The chunks a run used, as its stored plan gives them."""
    record = json.loads((out / ".icemap" / "chunk_plan.json").read_text())
    return [tuple(span) for span in record["chunks"]]


@pytest.mark.slow
def test_same_tables_for_every_plan(long_gop_video, tmp_path, monkeypatch):
    with open_source(long_gop_video) as src:
        assert list(src.keyframe_indices()) == [0, 250]
    serial = tmp_path / "keyframes"
    assert run([long_gop_video, "-o", serial, "--workers", "1", "--no-report", "-q"]
               ).exit_code == 0
    assert chunk_spans(serial) == [(0, 250), (250, 300)]
    between = tmp_path / "between"
    assert run([long_gop_video, "-o", between, "--workers", "2", "--no-report", "-q"]
               ).exit_code == 0
    spans = chunk_spans(between)
    assert any(lo not in (0, 250) for lo, _ in spans), spans
    info = json.loads((between / "run.json").read_text())["chunks"]
    assert info["strategy"] == "between keyframes" and info["count"] == len(spans)
    assert_same_tables(serial, between)
    # every nominal edge kept, wherever the keyframes are (in this process: one worker)
    import icemap.pipeline.planner as planner

    nominal = tmp_path / "nominal"
    plan_ = planner.plan
    monkeypatch.setattr(planner, "plan", lambda *a, **k: plan_(*a, **{**k, "keyframes": None}))
    assert run([long_gop_video, "-o", nominal, "--workers", "1", "--no-report", "-q"]
               ).exit_code == 0
    assert chunk_spans(nominal) == [(0, 120)] + [(k, k + 30) for k in range(120, 300, 30)]
    assert_same_tables(serial, nominal)


@pytest.mark.slow
def test_resume_continues_with_the_stored_plan(long_gop_video, tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    assert run([long_gop_video, "-o", full, "--workers", "1", "--no-report", "-q"]
               ).exit_code == 0
    # Ctrl-C from outside, as a user would, once the first chunk is saved
    status, stderr = run_until_chunks([long_gop_video, "-o", part, "--workers", "2",
                                       "--no-report", "-q"], part, sig=signal.SIGINT)
    assert status == 130, stderr
    planned = chunk_spans(part)
    assert len(planned) > 2  # one worker would plan two chunks on the keyframes
    markers = (part / ".icemap" / "chunks").glob("*.done.json")
    done = {m.name: m.stat().st_mtime_ns for m in markers}
    assert done
    # resumed with one worker: the two-worker plan is kept, and its finished chunks are not
    # analysed again
    resumed = run([long_gop_video, "-o", part, "--workers", "1", "--no-report", "-q",
                   "--resume", "--keep-chunks"])
    assert resumed.exit_code == 0, resumed.output
    assert chunk_spans(part) == planned
    for name, mtime in done.items():
        assert (part / ".icemap" / "chunks" / name).stat().st_mtime_ns == mtime
    assert_same_tables(full, part)
