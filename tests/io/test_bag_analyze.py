"""``icemap analyze`` on ROS bags gives the frames.csv of the same frames as an image folder
with a navigation CSV (bags written in the test with rosbags)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pandas as pd
import pytest
from bags import COMPRESSED, FIX, IMAGE, ODOM, write_bag
from click.testing import CliRunner

from icemap.cli.main import cli

pytestmark = pytest.mark.slow  # whole analyses of bags, each a few seconds

T0 = 1_730_541_600_000_000_000  # 2024-11-02T10:00:00Z, ns
DT = 100_000_000                # 10 frames/s
N, W, H = 20, 160, 96
START = "2024-11-02T10:00:00Z"


def frame(i: int) -> np.ndarray:
    """Blue ice, platelets drifting with the camera, a yellow sponge crossing the view."""
    rng = np.random.default_rng(7 + i)
    img = np.zeros((H, W, 3), np.uint8)
    img[:] = (200, 110, 30)
    for _ in range(12):
        x, y = int((rng.integers(0, W) + 3 * i) % W), int(rng.integers(0, H))
        cv2.ellipse(img, (x, y), (5, 2), float(rng.integers(0, 180)), 0, 360, (240, 170, 90), -1)
    cv2.circle(img, (20 + 6 * i, 45), 9, (20, 210, 230), -1)
    return img


def jpeg(img) -> bytes:
    return cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 92])[1].tobytes()


def nav_rows():
    """A fix every 0.2 s from 0.2 s before the first frame: x east, y north, heading 30."""
    for k in range(-1, N // 2 + 2):
        t = 0.2 * k
        yield (T0 + k * 2 * DT, t, dict(x=0.1 * k, y=0.05 * k, heading=30.0),
               dict(lat=-77.85 + 1e-6 * k, lon=166.67 + 2e-6 * k))


@pytest.fixture(scope="module")
def dive(tmp_path_factory):
    root = tmp_path_factory.mktemp("dive")
    msgs = []
    for i in range(N):
        stamp = T0 + i * DT
        msgs.append(("/camera/image_raw/compressed", COMPRESSED, stamp,
                     dict(frame=None, data=jpeg(frame(i)))))
        msgs.append(("/camera/image_raw", IMAGE, stamp, dict(frame=frame(i), encoding="rgb8")))
    for stamp, _, odom, fix in nav_rows():
        msgs.append(("/odom", ODOM, stamp, odom))
        msgs.append(("/fix", FIX, stamp, fix))
    msgs.sort(key=lambda m: m[2])
    ros1 = write_bag(root / "dive.bag", 1, msgs)
    ros2 = write_bag(root / "dive2", 2, msgs)
    # the same frames as image folders (the JPEG bytes of the compressed topic; raw as PNG),
    # timed by a --times CSV, and the same navigation as CSVs on the video's clock
    for name, ext in (("jpg", ".jpg"), ("png", ".png")):
        folder = root / name
        folder.mkdir()
        for i in range(N):
            path = folder / f"f{i:03d}{ext}"
            if ext == ".jpg":
                path.write_bytes(jpeg(frame(i)))
            else:
                cv2.imwrite(str(path), frame(i))
    stamps = pd.to_datetime(T0 + np.arange(N) * DT, unit="ns", utc=True)
    pd.DataFrame({"file": [f"f{i:03d}" for i in range(N)],
                  "taken_at": stamps.strftime("%Y-%m-%dT%H:%M:%S.%fZ")}).assign(
        file=lambda d: d["file"]).to_csv(root / "times.csv", index=False)
    rows = list(nav_rows())
    pd.DataFrame({"time": [r[1] for r in rows], "x": [r[2]["x"] for r in rows],
                  "y": [r[2]["y"] for r in rows],
                  "heading_deg": [r[2]["heading"] for r in rows]}).to_csv(root / "odom.csv",
                                                                          index=False)
    pd.DataFrame({"time": [r[1] for r in rows], "lat": [r[3]["lat"] for r in rows],
                  "lon": [r[3]["lon"] for r in rows]}).to_csv(root / "fix.csv", index=False)
    (root / "chunks.toml").write_text("[pipeline]\nchunk_frames = 7\n")
    return dict(root=root, ros1=ros1, ros2=ros2)


def analyze(*args):
    result = CliRunner().invoke(cli, ["analyze", *map(str, args), "-q"],
                                catch_exceptions=False)
    return result


def times_csv(dive, ext):
    """--times naming each image with its extension."""
    table = pd.read_csv(dive["root"] / "times.csv")
    table["file"] = table["file"] + ext
    path = dive["root"] / f"times{ext}.csv"
    table.to_csv(path, index=False)
    return path


def frames_csv(out):
    return pd.read_csv(out / "frames.csv").drop(columns=["file"], errors="ignore")


@pytest.mark.parametrize("bag, topic, folder, nav_topic, nav_csv", [
    ("ros1", "/camera/image_raw/compressed", "jpg", "/odom", "odom.csv"),
    ("ros1", "/camera/image_raw", "png", "/fix", "fix.csv"),
    ("ros2", "/camera/image_raw/compressed", "jpg", "/fix", "fix.csv"),
    ("ros2", "/camera/image_raw", "png", "/odom", "odom.csv"),
])
def test_bag_analyses_like_the_same_frames_with_a_nav_csv(dive, tmp_path, bag, topic, folder,
                                                          nav_topic, nav_csv):
    root = dive["root"]
    a, b = tmp_path / "bag", tmp_path / "folder"
    ok = analyze(dive[bag], "--image-topic", topic, "--nav-topic", nav_topic, "-o", a,
                 "--config", root / "chunks.toml", "--workers", 2, "--no-report")
    assert ok.exit_code == 0, ok.output
    ok = analyze(root / folder, "--times", times_csv(dive, f".{folder}"), "--nav",
                 root / nav_csv, "-o", b, "--workers", 1, "--no-report")
    assert ok.exit_code == 0, ok.output
    got, want = frames_csv(a), frames_csv(b)
    assert len(got) == N and got["x"].notna().all()
    assert got["utc"].iloc[0] == "2024-11-02T10:00:00.000+00:00"
    pd.testing.assert_frame_equal(got, want)
    for name in ("detections.csv", "anomalies.csv"):
        pd.testing.assert_frame_equal(pd.read_csv(a / name), pd.read_csv(b / name), obj=name)
    run = json.loads((a / "run.json").read_text())
    assert run["inputs"]["source"]["kind"] == "bag"
    assert run["inputs"]["source"]["image_topic"] == topic
    assert run["inputs"]["nav"]["topic"] == nav_topic


def test_bag_without_topics_lists_them_and_exits_2(dive, tmp_path):
    result = analyze(dive["ros1"], "-o", tmp_path / "out")
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert lines[0] == ("icemap: error: choose the topic with --image-topic; bag dive.bag has:")
    assert [line.split()[0] for line in lines[1:]] == [
        "/camera/image_raw", "/camera/image_raw/compressed", "/fix", "/odom"]
    assert "(navigation: --nav-topic)" in lines[3]


def test_nav_topic_needs_a_bag_and_not_a_csv_too(dive, tmp_path):
    root = dive["root"]
    result = analyze(root / "png", "--fps", 10, "--nav-topic", "/odom", "-o", tmp_path / "a")
    assert result.exit_code == 2 and "--nav-topic reads navigation from a ROS bag" in \
        result.output
    result = analyze(dive["ros1"], "--image-topic", "/camera/image_raw", "--nav-topic", "/odom",
                     "--nav", root / "odom.csv", "-o", tmp_path / "b")
    assert result.exit_code == 2 and "not both" in result.output


def test_bag_report_draws_its_frames(dive, tmp_path):
    out = tmp_path / "out"
    ok = analyze(dive["ros2"], "--image-topic", "/camera/image_raw/compressed", "--nav-topic",
                 "/odom", "-o", out, "--workers", 1)
    assert ok.exit_code == 0, ok.output
    assert (out / "report.html").exists()
    assert "not found" not in (out / "report.html").read_text()
    assert list((out / "assets" / "foi").glob("frame_*.jpg"))  # read back from the bag
