import hashlib
import logging
import pickle
from datetime import UTC, datetime

import cv2
import numpy as np
import pytest
from conftest import decode_pattern, pattern, write_video

from icemap.errors import InputError, VideoError
from icemap.io.images import read_image
from icemap.io.sources import open_source, sha256_file

N = 40


def codes(items):
    return [(i, decode_pattern(frame)) for i, _, frame in items]


def one_line(exc_info):
    text = str(exc_info.value)
    assert "\n" not in text
    return text


# ----------------------------------------------------------------------------- frame-exact
@pytest.mark.parametrize("kind", ["mp4", "mkv", "avi", "mjpeg_mkv"])
def test_sequential_read_gives_every_frame_in_order(videos, kind):
    src = open_source(videos[kind])
    assert (src.kind, src.width, src.height, src.frame_count) == ("video", 160, 96, N)
    assert src.fps == pytest.approx(25.0)
    assert codes(src.read_range(0, None)) == [(i, i) for i in range(N)]
    np.testing.assert_allclose(src.frame_times(), np.arange(N) / 25.0, atol=1e-9)
    assert src.skipped == []


@pytest.mark.parametrize("kind", ["mp4", "mkv"])
@pytest.mark.parametrize("chunk", [1, 3, 7, 11, 40])
@pytest.mark.parametrize("stride", [1, 3])
def test_any_chunk_split_equals_the_full_read(videos, kind, chunk, stride):
    full = codes(open_source(videos[kind]).read_range(0, N, stride=stride))
    src = open_source(videos[kind])
    # chunks read in a scrambled order, as workers would, by one source and by fresh ones
    starts = list(range(0, N, chunk))[::-1]
    got = []
    for a in starts:
        reader = src if a % 2 else open_source(videos[kind], index=src.index_state())
        got += codes(reader.read_range(a, a + chunk, stride=stride))
    assert sorted(got) == full
    assert full == [(i, i) for i in range(0, N, stride)]


def test_stride_is_aligned_to_absolute_indices(videos):
    src = open_source(videos["mkv"])
    assert [i for i, _, _ in src.read_range(5, 21, stride=4)] == [8, 12, 16, 20]
    assert [i for i, _, _ in src.read_range(0, 5, stride=4)] == [0, 4]
    assert [i for i, _, _ in src.read_range(38, 100)] == [38, 39]


def test_read_frames_sparse_and_times(videos):
    src = open_source(videos["mp4"])
    items = list(src.read_frames([33, 2, 17, 2, 39]))
    assert codes(items) == [(2, 2), (17, 17), (33, 33), (39, 39)]
    assert [t for _, t, _ in items] == pytest.approx([0.08, 0.68, 1.32, 1.56])
    with pytest.raises(InputError, match="0..39"):
        list(src.read_frames([40]))


def test_frames_are_bgr_uint8(tmp_path):
    import av

    path = tmp_path / "red.mkv"
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=25)
        stream.width, stream.height, stream.pix_fmt = 64, 48, "yuv420p"
        red = np.zeros((48, 64, 3), np.uint8)
        red[..., 2] = 255  # BGR red
        for _ in range(3):
            for packet in stream.encode(av.VideoFrame.from_ndarray(red, format="bgr24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    _, _, frame = next(iter(open_source(path).read_range(1, 2)))
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    b, g, r = frame[24, 32]
    assert r > 200 and b < 60 and g < 60


def test_variable_frame_rate_times_come_from_timestamps(tmp_path):
    pts = [0, 40, 80, 200, 210, 220, 500, 540, 560, 600]
    for suffix in ("mkv", "mp4"):
        src = open_source(write_video(tmp_path / f"vfr.{suffix}", n=len(pts), pts=pts))
        np.testing.assert_allclose(src.frame_times(), np.array(pts) / 1000, atol=1e-9)
        assert codes(src.read_range(3, 8)) == [(i, i) for i in range(3, 8)]


def test_hevc_in_mov(tmp_path):
    path = write_video(tmp_path / "h265.mov", codec="libx265",
                       options={"x265-params": "bframes=3:keyint=10:log-level=error"})
    src = open_source(path)
    full = codes(src.read_range(0, N))
    assert full == [(i, i) for i in range(N)]
    assert sorted(codes(src.read_range(21, 40)) + codes(src.read_range(0, 21))) == full


def test_index_state_and_pickle_reopen_without_reindexing(videos):
    src = open_source(videos["mp4"])
    state = pickle.loads(pickle.dumps(src.index_state()))
    again = open_source(videos["mp4"], index=state)
    assert codes(again.read_range(12, 15)) == [(12, 12), (13, 13), (14, 14)]
    list(src.read_range(0, 3))  # an open container must not stop pickling
    clone = pickle.loads(pickle.dumps(src))
    assert codes(clone.read_range(30, 32)) == [(30, 30), (31, 31)]


def test_creation_time_metadata(tmp_path):
    path = write_video(tmp_path / "meta.mp4", n=3,
                       metadata={"creation_time": "2024-01-02T03:04:05Z"})
    src = open_source(path)
    assert src.creation_time == datetime(2024, 1, 2, 3, 4, 5, tzinfo=UTC)  # mp4 keeps whole seconds
    assert open_source(write_video(tmp_path / "none.mkv", n=3)).creation_time is None


def test_describe_hashes_the_whole_file(videos):
    src = open_source(videos["avi"])
    info = src.describe()
    data = videos["avi"].read_bytes()
    assert info["sha256"] == hashlib.sha256(data).hexdigest()
    assert info["size_bytes"] == len(data)
    assert {k: info[k] for k in ("kind", "width", "height", "frame_count")} == {
        "kind": "video", "width": 160, "height": 96, "frame_count": N}
    assert src.describe(hash=False)["sha256"] is None


def test_sha256_file_in_blocks(tmp_path):
    path = tmp_path / "blob.bin"
    data = np.random.default_rng(0).integers(0, 256, 3 * 1024 * 1024 + 17, np.uint8).tobytes()
    path.write_bytes(data)
    assert sha256_file(path) == hashlib.sha256(data).hexdigest()
    assert sha256_file(path, block=1000) == hashlib.sha256(data).hexdigest()


# ----------------------------------------------------------------------------- bad videos
def test_missing_input(tmp_path):
    with pytest.raises(InputError, match="does not exist") as exc:
        open_source(tmp_path / "nope.mp4")
    one_line(exc)


def test_zero_byte_video(tmp_path):
    (tmp_path / "empty.mp4").touch()
    with pytest.raises(VideoError, match="empty") as exc:
        open_source(tmp_path / "empty.mp4")
    one_line(exc)


def test_text_file_named_mp4(tmp_path):
    path = tmp_path / "notes.mp4"
    path.write_text("this is not a video\n" * 50)
    with pytest.raises(VideoError, match="not a readable video") as exc:
        open_source(path)
    one_line(exc)


@pytest.mark.parametrize("suffix", ["mkv", "mp4"])
def test_truncated_video_keeps_frames_before_the_damage(tmp_path, suffix, caplog):
    whole = write_video(tmp_path / f"whole.{suffix}",
                        container_options={"movflags": "+faststart"} if suffix == "mp4" else None)
    data = whole.read_bytes()
    cut = tmp_path / f"cut.{suffix}"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with caplog.at_level(logging.WARNING):
        src = open_source(cut)
    assert "truncated" in caplog.text
    assert src.frame_count == N
    got = codes(src.read_range(0, N))
    assert len(got) >= 15
    assert all(i == c for i, c in got)  # what is read is right
    got_ids = {i for i, _ in got}
    skipped = dict(src.skipped)
    assert set(range(N)) == got_ids | set(skipped)  # every frame is either read or reported
    assert max(got_ids) < min(i for i in skipped if "lost" in skipped[i])
    assert src.describe(hash=False)["lost_frames"] > 0


def test_corrupt_packets_mid_stream_are_skipped_and_counted(tmp_path):
    path = write_video(tmp_path / "bad.avi", codec="mjpeg", bad_packets={5, 17})
    src = open_source(path)
    assert codes(src.read_range(0, N)) == [(i, i) for i in range(N) if i not in (5, 17)]
    assert [i for i, _ in src.skipped] == [5, 17]
    # the same frames are missing whatever the chunking
    other = open_source(path, index=src.index_state())
    assert codes(other.read_range(16, 19)) == [(16, 16), (18, 18)]
    assert [i for i, _ in other.skipped] == [17]


def test_undecodable_h264_packet_is_skipped(tmp_path):
    junk = b"\x00\x00\x00\x01\x41" + b"\xff" * 400
    path = write_video(tmp_path / "bad.mkv", bad_packets={13}, junk=junk)
    src = open_source(path)
    got = codes(src.read_range(0, N))
    assert len(got) == N - len(src.skipped) and len(src.skipped) >= 1
    assert all(i == c for i, c in got)


def test_read_range_checks_its_arguments(videos):
    src = open_source(videos["avi"])
    with pytest.raises(InputError, match="stride"):
        list(src.read_range(0, 5, stride=0))
    with pytest.raises(InputError, match="start"):
        list(src.read_range(-1, 5))


# ----------------------------------------------------------------------------- images
def write_images(folder, names, *, size=(48, 64)):
    folder.mkdir(exist_ok=True)
    for k, name in enumerate(names):
        cv2.imwrite(str(folder / name), pattern(k, w=size[1], h=size[0]))
    return folder


def test_image_folder_natural_sort_and_fps(tmp_path):
    names = ["img10.png", "img2.png", "img1.png", "IMG3.jpg", ".hidden.png", "notes.txt"]
    folder = tmp_path / "imgs"
    folder.mkdir()
    for name in names:
        (folder / name).write_bytes(b"x")
    for name in ["img10.png", "img2.png", "img1.png", "IMG3.jpg"]:
        cv2.imwrite(str(folder / name), pattern(int("".join(filter(str.isdigit, name))),
                                                w=64, h=48))
    src = open_source(folder, fps=2.0)
    assert src.kind == "images" and src.frame_count == 4
    assert [p.name for p in src.files] == ["img1.png", "img2.png", "IMG3.jpg", "img10.png"]
    assert codes(src.read_range(0, None)) == [(0, 1), (1, 2), (2, 3), (3, 10)]
    np.testing.assert_allclose(src.frame_times(), [0.0, 0.5, 1.0, 1.5])
    assert (src.width, src.height, src.fps) == (64, 48, 2.0)


def test_image_folder_without_fps_uses_the_index(tmp_path, caplog):
    folder = write_images(tmp_path / "imgs", ["a1.png", "a2.png"])
    with caplog.at_level(logging.WARNING):
        src = open_source(folder)
    np.testing.assert_allclose(src.frame_times(), [0.0, 1.0])
    assert "--fps" in caplog.text


def test_times_csv_with_file_names_and_iso_times(tmp_path):
    folder = write_images(tmp_path / "imgs", ["f1.png", "f2.png", "f10.png"])
    csv = tmp_path / "times.csv"
    csv.write_text("filename,taken_at\n"
                   "f10.png,2024-05-01T10:00:03.5Z\n"
                   "f1.png,2024-05-01T10:00:00Z\n"
                   "f2.png,2024-05-01T10:00:01Z\n")
    src = open_source(folder, times=csv)
    np.testing.assert_allclose(src.frame_times(), [0.0, 1.0, 3.5])
    assert src.creation_time == datetime(2024, 5, 1, 10, 0, tzinfo=UTC)


def test_times_csv_in_order_seconds(tmp_path):
    folder = write_images(tmp_path / "imgs", ["f1.png", "f2.png", "f3.png"])
    csv = tmp_path / "times.csv"
    csv.write_text("time_s\n0.0\n0.25\n0.75\n")
    np.testing.assert_allclose(open_source(folder, times=csv).frame_times(), [0, 0.25, 0.75])
    csv.write_text("time_s\n0.0\n0.25\n")
    with pytest.raises(InputError, match="2 rows but the folder holds 3 images") as exc:
        open_source(folder, times=csv)
    one_line(exc)
    csv.write_text("when\n0\n1\n2\n")
    with pytest.raises(InputError, match="expected one of .* found when"):
        open_source(folder, times=csv)
    np.testing.assert_allclose(open_source(folder, times=[0, 2, 4]).frame_times(), [0, 2, 4])


def test_unreadable_image_in_a_folder_is_skipped_and_counted(tmp_path):
    folder = write_images(tmp_path / "imgs", ["p1.png", "p2.png", "p3.png", "p4.png"])
    (folder / "p2.png").write_bytes(b"\x89PNG broken")
    cv2.imwrite(str(folder / "p4.png"), np.zeros((10, 10, 3), np.uint8))  # wrong size
    src = open_source(folder, fps=1)
    assert [i for i, _, _ in src.read_range(0, None)] == [0, 2]
    assert [i for i, _ in src.skipped] == [1, 3]
    assert "unreadable" in src.skipped[0][1] and "10x10" in src.skipped[1][1]


def test_folder_without_images(tmp_path):
    (tmp_path / "readme.txt").write_text("x")
    with pytest.raises(InputError, match="holds no images") as exc:
        open_source(tmp_path)
    one_line(exc)


def test_single_image(tmp_path):
    path = tmp_path / "one.png"
    cv2.imwrite(str(path), pattern(9, w=64, h=48))
    src = open_source(path)
    assert (src.kind, src.frame_count, src.width, src.height) == ("image", 1, 64, 48)
    assert codes(src.read_range()) == [(0, 9)]
    assert src.describe()["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    bad = tmp_path / "bad.jpg"
    bad.write_text("not an image")
    with pytest.raises(InputError, match="not a readable image") as exc:
        open_source(bad)
    one_line(exc)


def test_image_folder_index_state_round_trip(tmp_path):
    folder = write_images(tmp_path / "imgs", ["a1.png", "a2.png", "a3.png"])
    src = open_source(folder, fps=10)
    again = open_source(folder, index=pickle.loads(pickle.dumps(src.index_state())))
    assert codes(again.read_range(1, 3)) == [(1, 1), (2, 2)]
    assert again.describe()["sha256"] == src.describe()["sha256"]


def test_grey_and_16_bit_images_become_8_bit_bgr(tmp_path):
    folder = tmp_path / "imgs"
    folder.mkdir()
    cv2.imwrite(str(folder / "a1.png"), np.full((3, 4), 65535, np.uint16))
    cv2.imwrite(str(folder / "a2.tif"), np.full((3, 4), 77, np.uint8))
    frames = [f for _, _, f in open_source(folder, fps=1).read_range()]
    assert [(f.dtype, f.shape) for f in frames] == [(np.uint8, (3, 4, 3))] * 2
    assert frames[0].min() == 255 and frames[1].max() == 77


def test_16_bit_images_round_to_the_nearest_8_bit_value_in_both_readers(tmp_path):
    # one rule for analyze (folders, one image) and analyze-frame: round(v * 255 / 65535)
    folder = tmp_path / "imgs"
    folder.mkdir()
    v = np.arange(0, 65536, 257 // 2, dtype=np.uint16)[:512].reshape(16, 32)
    v[0, :4] = [0, 128, 129, 65535]  # 128 -> 0 and 129 -> 1 (the half-way point is 128.5)
    colour = np.dstack([v, 65535 - v, v // 2])  # B, G, R
    cv2.imwrite(str(folder / "grey.png"), v)
    cv2.imwrite(str(folder / "colour.png"), colour)
    expected = [np.rint(c.astype(np.float64) * 255 / 65535).astype(np.uint8)
                for c in (np.dstack([v] * 3), colour)]
    assert list(expected[0][0, :4, 0]) == [0, 0, 1, 255]
    from_folder = [f for _, _, f in open_source(folder, fps=1).read_range()]
    alone = [open_source(folder / name).read_range().__next__()[2]
             for name in ("colour.png", "grey.png")]
    assert len(from_folder) == 2
    for got in (from_folder, alone):
        np.testing.assert_array_equal(got[0], expected[1])  # natural order: colour, grey
        np.testing.assert_array_equal(got[1], expected[0])
    np.testing.assert_array_equal(read_image(folder / "colour.png"), expected[1])
    # an 8-bit image saved as 16 bits comes back exactly
    eight = np.arange(256, dtype=np.uint8).reshape(16, 16)
    cv2.imwrite(str(tmp_path / "x257.png"), eight.astype(np.uint16) * 257)
    np.testing.assert_array_equal(read_image(tmp_path / "x257.png")[..., 0], eight)


def test_image_suffixes_are_one_list():
    from icemap.io import images, sources

    assert sources.IMAGE_SUFFIXES is images.IMAGE_SUFFIXES
    assert not hasattr(sources, "IMAGE_EXTENSIONS")
