"""Runs whose navigation does not cover every frame, as real logs do: logging starts after the
camera, stops before it, has gaps; one image of a folder lies outside the log; a run finds
nothing (issue 23). Each ends with exit 0, the tables, the report and every export that applies.
"""

from __future__ import annotations

import json

import av
import cv2
import numpy as np
import pandas as pd
import pytest
from missions import FPS, H, N, W, mission_frame
from helpers import run

pytestmark = pytest.mark.slow


def nav_rows(times):
    """Geographic fixes at ``times`` (s) along the mission's straight track."""
    t = np.asarray(times, float)
    return pd.DataFrame({"time": t, "lat": -77.85 + 2e-6 * t, "lon": 166.67 + 1e-5 * t,
                         "range_m": 2.0, "heading_deg": 90.0})


def check_run(out, nav_times, *, max_gap_s=None):
    frames = pd.read_csv(out / "frames.csv")
    t = frames["time_s"].to_numpy(float)
    inside = (t >= nav_times.min() - 1e-6) & (t <= nav_times.max() + 1e-6)
    if max_gap_s is not None:
        near = np.abs(t[:, None] - nav_times[None, :]).min(axis=1)
        inside &= near <= max_gap_s
    # a position exactly where the log covers the frame, none elsewhere
    assert frames["lat"].notna().to_numpy().tolist() == inside.tolist()
    run_json = json.loads((out / "run.json").read_text())
    assert run_json["frames"]["without_position"] == int((~inside).sum())
    assert (out / "report.html").is_file()
    for name in ("viame.csv", "coco.json", "anomalies.geojson", "anomalies.kml"):
        assert (out / name).is_file(), name
    an = pd.read_csv(out / "anomalies.csv")
    placed = int((an["lat"].notna() & an["lon"].notna()).sum()) if len(an) else 0
    gj = json.loads((out / "anomalies.geojson").read_text())
    assert len(gj["features"]) == placed
    return frames, an


@pytest.mark.parametrize("shape, nav_times, max_gap_s", [
    # starts late and ends early: only the middle of the 4.8 s clip
    ("middle", np.arange(1.5, 3.01, 0.25), None),
    # starts at 0, ends early
    ("ends early", np.arange(0.0, 2.01, 0.25), None),
    # two stretches with a 1.5 s hole between them, which nav.max_gap_s keeps a hole
    ("gaps", np.r_[np.arange(0.0, 1.01, 0.25), np.arange(2.5, 5.01, 0.25)], 0.3),
])
def test_nav_covering_part_of_the_clip(mission, tmp_path, shape, nav_times, max_gap_s):
    nav = tmp_path / "nav.csv"
    nav_rows(nav_times).to_csv(nav, index=False)
    args = [mission["video"], "--nav", nav, "-o", tmp_path / "out", "-q"]
    if max_gap_s is not None:
        (tmp_path / "gap.toml").write_text(f"[nav]\nmax_gap_s = {max_gap_s}\n")
        args += ["--config", tmp_path / "gap.toml"]
    result = run(args)
    assert result.exit_code == 0, result.output
    frames, an = check_run(tmp_path / "out", nav_times, max_gap_s=max_gap_s)
    assert frames["lat"].notna().any() and frames["lat"].isna().any()
    assert len(an)  # the sponge is found: anomalies with and without positions are exported


def test_an_image_outside_the_log(tmp_path):
    folder = tmp_path / "stills"
    folder.mkdir()
    n = 6
    for i in range(n):
        cv2.imwrite(str(folder / f"img_{i:02d}.png"), mission_frame(8 * i))
    start = pd.Timestamp("2024-11-02T10:00:00Z")
    stamps = [start + pd.Timedelta(seconds=2 * i) for i in range(n)]
    pd.DataFrame({"file": [f"img_{i:02d}.png" for i in range(n)],
                  "time": [s.strftime("%Y-%m-%dT%H:%M:%SZ") for s in stamps]}).to_csv(
        tmp_path / "times.csv", index=False)
    # the log ends one second after the fifth image: the sixth lies outside it
    fixes = pd.date_range(start, start + pd.Timedelta(seconds=9), freq="500ms")
    nav = nav_rows(np.arange(len(fixes)) * 0.5)
    nav["time"] = fixes.strftime("%Y-%m-%dT%H:%M:%S.%fZ")
    nav.to_csv(tmp_path / "nav.csv", index=False)
    result = run([folder, "--times", tmp_path / "times.csv", "--nav", tmp_path / "nav.csv",
                  "-o", tmp_path / "out", "-q"])
    assert result.exit_code == 0, result.output
    frames = pd.read_csv(tmp_path / "out" / "frames.csv")
    assert frames["lat"].notna().tolist() == [True] * 5 + [False]
    assert (tmp_path / "out" / "report.html").is_file()
    assert (tmp_path / "out" / "anomalies.geojson").is_file()


def test_a_run_with_no_detection(tmp_path):
    video = tmp_path / "plain.mp4"
    container = av.open(str(video), "w")
    stream = container.add_stream("libx264", rate=FPS)
    stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
    plain = np.zeros((H, W, 3), np.uint8)
    plain[:] = (200, 110, 30)  # smooth blue ice, nothing on it
    for _ in range(N // 2):
        for packet in stream.encode(av.VideoFrame.from_ndarray(plain, format="bgr24")):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()
    nav_times = np.arange(0.5, 1.51, 0.25)
    nav_rows(nav_times).to_csv(tmp_path / "nav.csv", index=False)
    result = run([video, "--nav", tmp_path / "nav.csv", "-o", tmp_path / "out", "-q"])
    assert result.exit_code == 0, result.output
    assert len(pd.read_csv(tmp_path / "out" / "detections.csv")) == 0
    _, an = check_run(tmp_path / "out", nav_times)
    assert len(an) == 0


def test_a_benthic_rov_log_with_a_downward_camera(mission, tmp_path):
    """docs/inputs.md's example: local Date and Time columns over midnight, the altitude as
    the downward camera's range."""
    t = np.arange(0.0, 5.01, 0.5)
    stamps = pd.Timestamp("2024-07-02T06:59:58Z") + pd.to_timedelta(t, unit="s")
    local = stamps.tz_convert("America/Los_Angeles")
    pd.DataFrame({"Date": local.strftime("%Y-%m-%d"), "Time": local.strftime("%H:%M:%S.%f"),
                  "Latitude": 36.8, "Longitude": -121.9 + 1e-5 * t, "Heading": 90.0,
                  "Altitude": 2.0 + 0.1 * t}).to_csv(tmp_path / "telemetry.csv", index=False)
    assert local[0].strftime("%H:%M:%S") == "23:59:58"  # the log crosses local midnight
    result = run([mission["video"], "--nav", tmp_path / "telemetry.csv", "--camera", "down",
                  "--nav-timezone", "America/Los_Angeles", "--video-start",
                  "2024-07-02T06:59:58Z", "-o", tmp_path / "out", "-q"])
    assert result.exit_code == 0, result.output
    frames = pd.read_csv(tmp_path / "out" / "frames.csv")
    np.testing.assert_allclose(frames["range_m"], 2.0 + 0.1 * frames["time_s"], atol=1e-6)
    np.testing.assert_allclose(frames["footprint_w_m"],
                               2 * frames["range_m"] * np.tan(np.radians(40.0)), rtol=1e-6)
    camera = json.loads((tmp_path / "out" / "run.json").read_text())["config"]["camera"]
    assert camera["model"] == "down" and camera["image_right"] == "starboard"
    assert (tmp_path / "out" / "report.html").is_file()
