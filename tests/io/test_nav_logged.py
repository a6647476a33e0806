"""Navigation as vehicles log it (issue 23): separate date and time columns, local time zones,
offsets, times of day over midnight, and a downward camera's altitude as its range."""

import numpy as np
import pandas as pd
import pytest

from icemap.config import CameraParams, NavParams
from icemap.core.geometry import pixel_to_world
from icemap.errors import NavigationError
from icemap.io.nav import load_nav


def write(tmp_path, **columns):
    path = tmp_path / "nav.csv"
    n = len(next(iter(columns.values())))
    pd.DataFrame({**columns, "Latitude": [36.8] * n, "Longitude": [-121.9] * n}).to_csv(
        path, index=False)
    return path


def test_date_and_time_columns_in_a_named_time_zone(tmp_path):
    # 1 July: Pacific daylight time, UTC-7; the date changes with the time at midnight
    path = write(tmp_path, Date=["2024-07-01", "2024-07-01", "2024-07-02"],
                 Time=["23:59:58", "23:59:59.5", "00:00:01"])
    nav = load_nav(path, params=NavParams(timezone="America/Los_Angeles"),
                   video_start="2024-07-02T06:59:58Z")
    np.testing.assert_allclose(nav.time_s, [0.0, 1.5, 3.0])
    assert nav.describe(hash=False)["columns"]["date"] == "Date"


def test_times_of_day_roll_over_midnight_on_the_videos_date(tmp_path):
    path = write(tmp_path, time=["23:59:59", "00:00:00", "00:00:02"])
    nav = load_nav(path, video_start="2024-07-01T23:59:59Z")
    np.testing.assert_allclose(nav.time_s, [0.0, 1.0, 3.0])
    # a fixed offset: 01:00:00 at -08:00 is 09:00:00 UTC
    path = write(tmp_path, time=["01:00:00", "01:00:10"])
    nav = load_nav(path, params=NavParams(timezone="-08:00"), video_start="2024-01-10T09:00:00Z")
    np.testing.assert_allclose(nav.time_s, [0.0, 10.0])


def test_offsets_written_in_the_times_are_read_as_they_say(tmp_path):
    path = write(tmp_path, time=["2024-07-01T10:00:00+02:00", "2024-07-01T08:00:05Z"])
    nav = load_nav(path, params=NavParams(timezone="Asia/Tokyo"),
                   video_start="2024-07-01T08:00:00Z")
    np.testing.assert_allclose(nav.time_s, [0.0, 5.0])


def test_naive_iso_times_are_in_the_given_zone(tmp_path):
    path = write(tmp_path, time=["2024-01-10 12:00:00", "2024-01-10 12:00:30"])
    nav = load_nav(path, params=NavParams(timezone="+01:00"), video_start="2024-01-10T11:00:00Z")
    np.testing.assert_allclose(nav.time_s, [0.0, 30.0])


@pytest.mark.parametrize("zone, video_start, needle", [
    ("Mars/Olympus", "2024-07-01T00:00:00Z", "not a time zone"),
    (None, None, "--video-start"),
])
def test_time_errors_say_what_to_do(tmp_path, zone, video_start, needle):
    path = write(tmp_path, time=["10:00:00", "10:00:01"])
    with pytest.raises(NavigationError, match=needle):
        load_nav(path, params=NavParams(timezone=zone), video_start=video_start)


def test_a_downward_camera_takes_the_altitude_as_its_range(tmp_path):
    path = write(tmp_path, time=[0.0, 1.0], Altitude=[2.0, 3.0], heading=[0.0, 0.0])
    assert np.isnan(load_nav(path).range_m).all()  # an upward camera: never a range to ice
    nav = load_nav(path, altitude_as_range=True)
    np.testing.assert_allclose(nav.at([0.5])["range_m"], [2.5])


def test_a_downward_camera_sees_starboard_on_the_right():
    down = CameraParams(model="down", hfov_deg=90, vfov_deg=90)
    assert down.image_right == "starboard"
    kw = dict(width=640, height=480, x=0.0, y=0.0, heading_deg=0.0, range_m=1.0)
    # top-right pixel, heading north: forward 1 m (north), right 1 m = starboard (east)
    wx, wy = pixel_to_world(640, 0, camera=down, **kw)
    assert (round(float(wx), 6), round(float(wy), 6)) == (1.0, 1.0)
    up = CameraParams(hfov_deg=90, vfov_deg=90)
    wx, wy = pixel_to_world(640, 0, camera=up, **kw)
    assert (round(float(wx), 6), round(float(wy), 6)) == (-1.0, 1.0)  # port (west) from below
