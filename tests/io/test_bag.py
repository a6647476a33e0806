"""ROS 1 and ROS 2 bags written in the tests with rosbags: frames, times, navigation topics."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from bags import COMPRESSED, FIX, IMAGE, ODOM, POSE, POSECOV, quaternion, write_bag
from conftest import decode_pattern, pattern

from icemap.errors import InputError
from icemap.io.bag import enu_heading, list_topics, load_bag_nav
from icemap.io.sources import open_source

T0 = 1_730_541_600_000_000_000  # 2024-11-02T10:00:00Z, ns
DT = 100_000_000                # 10 frames/s
N = 30


def jpeg(frame):
    return cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()


def messages(n=N, *, nav_every=2):
    out = []
    for i in range(n):
        frame = pattern(i)
        out.append(("/cam/compressed", COMPRESSED, T0 + i * DT, dict(frame=None, data=jpeg(frame))))
        out.append(("/cam/raw", IMAGE, T0 + i * DT, dict(frame=frame, encoding="rgb8")))
        out.append(("/cam/mono16", IMAGE, T0 + i * DT, dict(frame=frame[..., 0],
                                                            encoding="mono16")))
        if i % nav_every == 0:
            t = i * DT / 1e9
            out.append(("/odom", ODOM, T0 + i * DT, dict(x=t, y=-2 * t, heading=30.0 + 10 * t)))
            out.append(("/fix", FIX, T0 + i * DT, dict(lat=-77.85 + 1e-5 * t, lon=166.67)))
            out.append(("/pose", POSE, T0 + i * DT, dict(x=t, y=0.0, heading=None)))
            out.append(("/posecov", POSECOV, T0 + i * DT, dict(x=-t, y=t, heading=200.0)))
    return out


@pytest.fixture(scope="module", params=["ros1", "ros2-sqlite3", "ros2-mcap"])
def bag(request, tmp_path_factory):
    root = tmp_path_factory.mktemp("bag")
    if request.param == "ros1":
        return write_bag(root / "dive.bag", 1, messages())
    return write_bag(root / "dive", 2, messages(), storage=request.param.split("-")[1])


def test_topics_are_listed(bag):
    assert list_topics(bag) == [
        ("/cam/compressed", COMPRESSED, N), ("/cam/mono16", IMAGE, N), ("/cam/raw", IMAGE, N),
        ("/fix", FIX, N // 2), ("/odom", ODOM, N // 2), ("/pose", POSE, N // 2),
        ("/posecov", POSECOV, N // 2)]


@pytest.mark.parametrize("topic", ["/cam/compressed", "/cam/raw"])
def test_frames_and_times(bag, topic):
    src = open_source(bag, image_topic=topic)
    assert (src.kind, src.width, src.height, src.frame_count) == ("bag", 160, 96, N)
    np.testing.assert_allclose(src.frame_times(), np.arange(N) / 10, atol=1e-12)
    assert src.fps == pytest.approx(10.0)
    assert src.creation_time.isoformat() == "2024-11-02T10:00:00+00:00"
    got = list(src.read_range(0, N))
    assert [i for i, _, _ in got] == list(range(N))
    assert [decode_pattern(f) for _, _, f in got] == list(range(N))
    if topic == "/cam/raw":  # raw pixels come back exactly
        for i, _, f in got:
            np.testing.assert_array_equal(f, pattern(i))
    else:  # as the JPEG decodes
        for i, _, f in got[:3]:
            np.testing.assert_array_equal(f, cv2.imdecode(np.frombuffer(jpeg(pattern(i)),
                                                                        np.uint8), 1))
    desc = src.describe(hash=True)
    assert desc["image_topic"] == topic and desc["time_source"] == "header"
    assert len(desc["sha256"]) == 64


def test_chunks_read_exactly_their_frames(bag):
    src = open_source(bag, image_topic="/cam/compressed")
    index = src.index_state()
    whole = [(i, t) for i, t, _ in src.read_range(0, N, 3)]
    pieces = []
    for a, b in ((0, 7), (7, 8), (8, 21), (21, N)):
        # a worker opens the bag again from the index, as the pipeline's chunks do
        with open_source(bag, index=index) as part:
            pieces += [(i, t, decode_pattern(f)) for i, t, f in part.read_range(a, b, 3)]
    assert [(i, t) for i, t, _ in pieces] == whole
    assert [d for _, _, d in pieces] == [i for i, _ in whole]
    assert [i for i, _, _ in src.read_frames([29, 2, 150 % N])] == [0, 2, 29]


def test_sixteen_bit_images_follow_the_image_rule(bag):
    src = open_source(bag, image_topic="/cam/mono16")
    i, _, frame = next(iter(src.read_range(4, 5)))
    np.testing.assert_array_equal(frame, cv2.cvtColor(pattern(4)[..., 0], cv2.COLOR_GRAY2BGR))


def test_odometry_navigation(bag):
    src = open_source(bag, image_topic="/cam/raw")
    nav = load_bag_nav(bag, "/odom", video_start=src.creation_time)
    got = nav.at([0.0, 0.3, 2.8])
    np.testing.assert_allclose(got["x"], [0.0, 0.3, 2.8], atol=1e-9)
    np.testing.assert_allclose(got["y"], [0.0, -0.6, -5.6], atol=1e-9)
    np.testing.assert_allclose(got["heading_deg"], [30.0, 33.0, 58.0], atol=1e-9)
    desc = nav.describe()
    assert desc["topic"] == "/odom" and desc["time"]["kind"] == "epoch_ns"
    assert desc["coordinates"]["frame"] == "local"


def test_navsatfix_navigation_has_positions_and_no_heading(bag, caplog):
    src = open_source(bag, image_topic="/cam/raw")
    nav = load_bag_nav(bag, "/fix", video_start=src.creation_time)
    got = nav.at([0.0, 1.0])
    np.testing.assert_allclose(got["lat"], [-77.85, -77.84999], atol=1e-9)
    assert got["heading_deg"].isna().all() and nav.geographic
    assert "nav.heading" in caplog.text
    # a pose without orientation (all-zero quaternion) has no heading either
    nav = load_bag_nav(bag, "/pose", video_start=src.creation_time)
    assert np.isnan(nav.heading_deg).all()
    nav = load_bag_nav(bag, "/posecov", video_start=src.creation_time)
    np.testing.assert_allclose(nav.at([1.0])[["x", "y", "heading_deg"]].to_numpy(),
                               [[-1.0, 1.0, 200.0]], atol=1e-9)


def test_heading_from_enu_quaternion():
    class Q:
        def __init__(self, q):
            self.x, self.y, self.z, self.w = q

    # ENU yaw 0 (facing east) is compass 90; yaw 90 (north) is 0; yaw -90 (south) is 180
    for yaw, heading in ((0, 90), (90, 0), (-90, 180), (180, 270), (45, 45)):
        r = math.radians(yaw)
        assert enu_heading(Q((0, 0, math.sin(r / 2), math.cos(r / 2)))) == pytest.approx(
            heading % 360, abs=1e-9)
    for heading in (0.0, 10.0, 200.0, 359.0):
        assert enu_heading(Q(quaternion(heading))) == pytest.approx(heading, abs=1e-9)
    assert math.isnan(enu_heading(Q((0, 0, 0, 0))))


def one_line_then_topics(exc):
    lines = str(exc.value).splitlines()
    return lines[0], lines[1:]


def test_without_a_topic_the_bag_lists_its_topics(bag):
    with pytest.raises(InputError) as exc:
        open_source(bag)
    first, rest = one_line_then_topics(exc)
    assert first == f"choose the topic with --image-topic; bag {bag.name} has:"
    assert len(rest) == 7
    assert rest[0].split() == ["/cam/compressed", "sensor_msgs/msg/CompressedImage,", "30",
                               "messages", "(images:", "--image-topic)"]
    assert "/odom" in rest[4] and "(navigation: --nav-topic)" in rest[4]
    with pytest.raises(InputError, match="--image-topic /odom carries nav_msgs/msg/Odometry"):
        open_source(bag, image_topic="/odom")
    with pytest.raises(InputError, match="--nav-topic /nope is not in the bag"):
        load_bag_nav(bag, "/nope")


def test_a_ros2_storage_file_names_its_folder(tmp_path):
    folder = write_bag(tmp_path / "dive", 2, messages(4))
    db3 = next(folder.glob("*.db3"))
    assert open_source(db3, image_topic="/cam/raw").path == folder


def test_damaged_bag_is_one_line(tmp_path):
    path = tmp_path / "broken.bag"
    path.write_bytes(b"#ROSBAG V2.0\n" + bytes(100))
    with pytest.raises(InputError) as exc:
        open_source(path, image_topic="/cam/raw")
    assert "\n" not in str(exc.value) and "cannot be read" in str(exc.value)
