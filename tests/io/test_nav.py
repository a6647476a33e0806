import logging
import pickle
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from pyproj import Geod, Transformer

from icemap.config import NavParams
from icemap.errors import ConfigError, NavigationError
from icemap.io.nav import load_nav

NAN = np.nan


def write(tmp_path, text, name="nav.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def one_line(exc_info):
    text = str(exc_info.value)
    assert "\n" not in text
    return text


LOCAL = """time,x,y,range_m,heading_deg,temp
0,0,0,2.0,350,1.0
10,10,-20,4.0,10,2.0
20,10,0,4.0,90,3.0
"""


def test_linear_interpolation_against_hand_values(tmp_path):
    nav = load_nav(write(tmp_path, LOCAL))
    got = nav.at([0, 5, 10, 15, 20, 25, -1])
    assert list(got.columns) == ["x", "y", "range_m", "heading_deg"]
    np.testing.assert_allclose(got["x"], [0, 5, 10, 10, 10, NAN, NAN])
    np.testing.assert_allclose(got["y"], [0, -10, -20, -10, 0, NAN, NAN])
    np.testing.assert_allclose(got["range_m"], [2, 3, 4, 4, 4, NAN, NAN])
    # 350 -> 10 passes through north: 0 at the midpoint, not 180
    np.testing.assert_allclose(got["heading_deg"], [350, 0, 10, 50, 90, NAN, NAN], atol=1e-9)
    assert nav.describe()["coordinates"] == {"frame": "local", "crs": None,
                                             "geographic": False, "origin": None}
    with pytest.raises(NavigationError, match="nav.crs"):
        nav.to_latlon([0.0], [0.0])


def test_heading_wrap_the_other_way(tmp_path):
    nav = load_nav(write(tmp_path, "time,x,y,heading_deg\n0,0,0,10\n2,0,0,350\n4,0,0,180\n"))
    np.testing.assert_allclose(nav.at([1, 3])["heading_deg"], [0.0, 265.0], atol=1e-9)


def test_extra_columns_are_kept_and_interpolated(tmp_path):
    nav = load_nav(write(tmp_path, LOCAL))
    assert "temp" in nav.table.columns
    np.testing.assert_allclose(nav.at([5, 15], extra=True)["temp"], [1.5, 2.5])
    np.testing.assert_allclose(nav.at([5], extra=["temp"])["temp"], [1.5])


def test_nav_offset_shifts_the_log_against_the_video(tmp_path):
    nav = load_nav(write(tmp_path, LOCAL), nav_offset_s=5.0)
    got = nav.at([5, 10, 25])
    np.testing.assert_allclose(got["x"], [0, 5, 10])
    assert nav.time_range == (5.0, 25.0)
    assert nav.describe()["time"]["nav_offset_s"] == 5.0


def test_iso_times_with_video_start_and_utc(tmp_path):
    path = write(tmp_path, "time,x,y\n2024-11-02T10:00:10Z,0,0\n2024-11-02T10:00:20Z,10,0\n")
    nav = load_nav(path, video_start="2024-11-02T10:00:00Z")
    assert nav.time_range == (10.0, 20.0)
    got = nav.at([0, 15])
    np.testing.assert_allclose(got["x"], [NAN, 5])
    assert got["utc"].iloc[1] == pd.Timestamp("2024-11-02T10:00:15Z")
    desc = nav.describe()
    assert desc["time"]["kind"] == "iso"
    assert desc["time"]["start_utc"] == "2024-11-02T10:00:10.000Z"
    # a datetime works as well as text, and the offset applies on top
    nav = load_nav(path, video_start=datetime(2024, 11, 2, 10, 0, 5, tzinfo=UTC),
                   nav_offset_s=-5.0)
    assert nav.time_range == (0.0, 10.0)


def test_iso_times_without_video_start_is_an_error(tmp_path):
    path = write(tmp_path, "time,x,y\n2024-11-02T10:00:10Z,0,0\n2024-11-02T10:00:20Z,10,0\n")
    with pytest.raises(NavigationError, match="--video-start") as exc:
        load_nav(path)
    assert "start time is unknown" in one_line(exc)


def test_seconds_with_known_video_start_give_utc(tmp_path):
    nav = load_nav(write(tmp_path, LOCAL), video_start="2024-01-01T00:00:00Z")
    assert nav.at([2.5])["utc"].iloc[0] == pd.Timestamp("2024-01-01T00:00:02.5Z")


BIIGLE = """file,taken_at,lng,lat,gps_altitude,distance_to_ground,area,yaw
dive.mp4,2016-12-19 12:27:00,166.6700,-77.8500,-20,3.5,1.2,90
dive.mp4,2016-12-19 12:27:10,166.6700,-77.8491,-20,3.6,1.2,180
"""


def test_biigle_columns(tmp_path):
    nav = load_nav(write(tmp_path, BIIGLE), video_start="2016-12-19T12:27:00Z")
    desc = nav.describe()
    assert desc["columns"] == {"time": "taken_at", "lat": "lat", "lon": "lng", "heading": "yaw"}
    assert np.isnan(nav.range_m).all()
    # distance_to_ground is the altitude: a downward camera's range
    down = load_nav(write(tmp_path, BIIGLE), altitude_as_range=True,
                    video_start="2016-12-19T12:27:00Z")
    np.testing.assert_allclose(down.range_m, [3.5, 3.6])
    assert down.describe()["columns"]["altitude"] == "distance_to_ground"
    got = nav.at([0, 5, 10])
    assert list(got.columns) == ["x", "y", "range_m", "heading_deg", "lat", "lon", "utc"]
    np.testing.assert_allclose(got["heading_deg"], [90, 135, 180])
    # distance_to_ground is height above the sea floor, never a range to the ice
    assert got["range_m"].isna().all()
    np.testing.assert_allclose(got["lat"], [-77.85, -77.84955, -77.8491], atol=1e-7)
    assert got["x"].iloc[0] == pytest.approx(0.0, abs=1e-6)
    assert got["y"].iloc[2] == pytest.approx(100.4, abs=0.5)  # 0.0009 deg of latitude


def test_latlon_round_trip_through_the_local_frame(tmp_path):
    rng = np.random.default_rng(1)
    lat = -77.85 + rng.uniform(-0.01, 0.01, 50)
    lon = 166.67 + rng.uniform(-0.05, 0.05, 50)
    rows = "\n".join(f"{i},{float(a)!r},{float(o)!r},2.0,0"
                     for i, (a, o) in enumerate(zip(lat, lon, strict=True)))
    nav = load_nav(write(tmp_path, "time,lat,lon,range_m,heading_deg\n" + rows))
    coords = nav.describe()["coordinates"]
    assert coords["frame"] == "local" and coords["geographic"]
    assert coords["origin"] == {"lat": lat[0], "lon": lon[0]}
    assert "+proj=aeqd" in coords["crs"]
    got = nav.at(np.arange(50.0))
    back_lat, back_lon = nav.to_latlon(got["x"], got["y"])
    _, _, dist = Geod(ellps="WGS84").inv(lon, lat, back_lon, back_lat)
    assert np.max(np.abs(dist)) < 1e-3
    np.testing.assert_allclose(got["lat"], lat, atol=1e-9)
    # the frame is metric: distances match the geodesic ones
    _, _, d01 = Geod(ellps="WGS84").inv(lon[0], lat[0], lon[1], lat[1])
    assert np.hypot(got["x"][1], got["y"][1]) == pytest.approx(d01, rel=1e-6)
    x, y = nav.from_latlon(lat[:3], lon[:3])
    np.testing.assert_allclose(np.c_[x, y], got[["x", "y"]][:3], atol=1e-6)
    # the reported CRS alone is enough to convert back
    tr = Transformer.from_crs(coords["crs"], "EPSG:4326", always_xy=True)
    np.testing.assert_allclose(tr.transform(got["x"][5], got["y"][5])[::-1], [lat[5], lon[5]],
                               atol=1e-9)


def test_epsg3031_xy(tmp_path):
    to3031 = Transformer.from_crs("EPSG:4326", "EPSG:3031", always_xy=True)
    x0, y0 = to3031.transform(166.67, -77.85)
    path = write(tmp_path, f"time,x,y,heading_deg\n0,{x0},{y0},0\n4,{x0 + 40},{y0},0\n")
    nav = load_nav(path, params=NavParams(crs="EPSG:3031"))
    assert nav.describe()["coordinates"] == {"frame": "projected", "crs": "EPSG:3031",
                                             "geographic": True, "origin": None}
    got = nav.at([1.0])
    assert got["x"].iloc[0] == pytest.approx(x0 + 10)
    lon, lat = Transformer.from_crs("EPSG:3031", "EPSG:4326", always_xy=True).transform(
        x0 + 10, y0)
    assert got["lat"].iloc[0] == pytest.approx(lat, abs=1e-9)
    assert got["lon"].iloc[0] == pytest.approx(lon, abs=1e-9)


def test_latlon_into_a_declared_crs(tmp_path):
    nav = load_nav(write(tmp_path, "time,lat,lon\n0,-77.85,166.67\n1,-77.85,166.68\n"),
                   params=NavParams(crs="EPSG:3031"))
    x, y = Transformer.from_crs("EPSG:4326", "EPSG:3031", always_xy=True).transform(166.67,
                                                                                   -77.85)
    np.testing.assert_allclose([nav.x[0], nav.y[0]], [x, y])
    assert nav.coordinates["frame"] == "projected"


def test_bad_crs_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="nav.crs"):
        load_nav(write(tmp_path, LOCAL), params=NavParams(crs="EPSG:999999"))
    with pytest.raises(ConfigError, match="metres"):
        load_nav(write(tmp_path, LOCAL), params=NavParams(crs="EPSG:2229"))  # US feet


def test_nan_duplicate_and_unordered_rows(tmp_path, caplog):
    text = ("time,x,y,range_m,heading_deg\n"
            "0,0,0,2,0\n"
            "20,20,0,2,0\n"
            "10,10,0,2,0\n"
            "10,99,99,2,0\n"
            "15,,0,2,0\n"
            ",5,5,2,0\n"
            "30,30,0,,0\n")
    with caplog.at_level(logging.WARNING):
        nav = load_nav(write(tmp_path, text))
    desc = nav.describe()
    assert {k: desc[k] for k in ("rows", "rows_used", "dropped_rows", "nan_rows",
                                 "duplicate_rows", "unordered_rows")} == {
        "rows": 7, "rows_used": 4, "dropped_rows": 3, "nan_rows": 2, "duplicate_rows": 1,
        "unordered_rows": 1}
    for word in ("dropped", "sorted", "repeat"):
        assert word in caplog.text
    got = nav.at([5, 10, 25])
    np.testing.assert_allclose(got["x"], [5, 10, 25])  # the first row at t=10 is kept
    np.testing.assert_allclose(got["range_m"], [2, 2, 2])  # a missing range is bridged


def test_every_missing_column_is_reported_at_once(tmp_path):
    with pytest.raises(NavigationError) as exc:
        load_nav(write(tmp_path, "t,east,north\n0,1,2\n"))
    text = one_line(exc)
    assert "a time column: time (time, timestamp, datetime, utc, taken_at, time_s)" in text
    assert ("a position: lat (lat, latitude) with lon (lon, lng, long, longitude), or "
            "x (x, easting) with y (y, northing)") in text
    assert "it has t, east, north" in text and "nav.time" in text
    with pytest.raises(NavigationError) as exc:
        load_nav(write(tmp_path, "time,lat,x\n0,1,2\n"))
    text = one_line(exc)
    assert "time column" not in text and "a position" in text
    # a name set in the config is what is expected
    with pytest.raises(NavigationError) as exc:
        load_nav(write(tmp_path, "time,lat,lon\n0,1,2\n"), params=NavParams(time="clock"))
    assert "a time column: time (nav.time = 'clock')" in one_line(exc)


def test_header_only_log_says_so(tmp_path):
    with pytest.raises(NavigationError) as exc:
        load_nav(write(tmp_path, "timestamp,latitude,longitude,altitude,heading\n"))
    text = one_line(exc)
    assert "has a header (timestamp, latitude, longitude, altitude, heading) but no rows" in text


TWO_FIXES = {"time": ("0", "10"), "lat": ("-77.85", "-77.84"), "lon": ("166.6", "166.6"),
             "x": ("0", "10"), "y": ("0", "-20"), "heading": ("90", "100"),
             "range": ("2", "4"), "depth": ("12", "14"), "draft": ("10", "11")}


def fixes_csv(tmp_path, columns: dict) -> Path:
    """Two fixes with the given ``{column name: role}``; values from TWO_FIXES."""
    rows = [",".join(columns), *(",".join(TWO_FIXES[role][i] for role in columns.values())
                                 for i in range(2))]
    return write(tmp_path, "\n".join(rows) + "\n")


@pytest.mark.parametrize("name", ["time", "timestamp", "datetime", "utc", "taken_at", "time_s",
                                  "Time", "TIMESTAMP", "time (s)"])
def test_time_aliases(tmp_path, name):
    nav = load_nav(fixes_csv(tmp_path, {name: "time", "x": "x", "y": "y"}))
    assert nav.describe()["columns"]["time"] == name
    assert nav.time_range == (0.0, 10.0)


@pytest.mark.parametrize("lat, lon", [("lat", "lon"), ("latitude", "longitude"), ("lat", "lng"),
                                      ("Latitude", "long"), ("lat_deg", "lon_deg")])
def test_latlon_aliases(tmp_path, lat, lon):
    nav = load_nav(fixes_csv(tmp_path, {"time": "time", lat: "lat", lon: "lon"}))
    assert nav.describe()["columns"] == {"time": "time", "lat": lat, "lon": lon}
    np.testing.assert_allclose(nav.at([0.0, 10.0])["lat"], [-77.85, -77.84], atol=1e-9)


@pytest.mark.parametrize("x, y", [("x", "y"), ("easting", "northing"), ("X", "Y"),
                                  ("easting_m", "northing_m")])
def test_xy_aliases(tmp_path, x, y):
    nav = load_nav(fixes_csv(tmp_path, {"time": "time", x: "x", y: "y"}))
    assert nav.describe()["columns"] == {"time": "time", "x": x, "y": y}
    np.testing.assert_allclose(nav.at([5.0])[["x", "y"]].to_numpy(), [[5, -10]])


@pytest.mark.parametrize("name", ["heading", "heading_deg", "yaw", "hdg", "Heading (deg)"])
def test_heading_aliases(tmp_path, name):
    nav = load_nav(fixes_csv(tmp_path, {"time": "time", "x": "x", "y": "y", name: "heading"}))
    assert nav.describe()["columns"]["heading"] == name
    np.testing.assert_allclose(nav.at([5.0])["heading_deg"], [95.0])


@pytest.mark.parametrize("name", ["range_m", "range", "distance_to_ice", "ice_range"])
def test_range_aliases(tmp_path, name):
    nav = load_nav(fixes_csv(tmp_path, {"time": "time", "x": "x", "y": "y", name: "range"}))
    assert nav.describe()["columns"]["range"] == name
    np.testing.assert_allclose(nav.range_m, [2.0, 4.0])


@pytest.mark.parametrize("depth, draft", [("depth_m", "ice_draft_m"), ("depth", "draft"),
                                          ("Depth", "ice_draft")])
def test_depth_and_draft_aliases(tmp_path, depth, draft):
    nav = load_nav(fixes_csv(tmp_path, {"time": "time", "x": "x", "y": "y", depth: "depth",
                                        draft: "draft"}))
    np.testing.assert_allclose(nav.range_m, [2.0, 3.0])  # depth - draft


def test_altitude_is_not_a_range(tmp_path, caplog):
    path = write(tmp_path, "time,x,y,altitude\n0,0,0,3\n1,1,0,3\n")
    with caplog.at_level(logging.INFO):
        nav = load_nav(path)
    assert np.isnan(nav.range_m).all() and "range" not in nav.describe()["columns"]
    assert "'altitude' is height above the sea floor" in caplog.text
    # ... unless the config says it is one
    nav = load_nav(path, params=NavParams(range="altitude"))
    np.testing.assert_allclose(nav.range_m, [3.0, 3.0])


def test_units_in_column_names(tmp_path):
    text = ("time_ms,lat_rad,lon_rad,heading_rad,range_m\n"
            f"0,{np.radians(-77.85):.15f},{np.radians(166.6):.15f},{np.pi / 2:.15f},2\n"
            f"2500,{np.radians(-77.84):.15f},{np.radians(166.6):.15f},{np.pi:.15f},3\n")
    nav = load_nav(write(tmp_path, text))
    assert nav.time_range == (0.0, 2.5)
    np.testing.assert_allclose(nav.heading_deg, [90.0, 180.0])
    np.testing.assert_allclose(nav.at([0.0, 2.5])["lat"], [-77.85, -77.84], atol=1e-9)


def test_radians_warning_only_without_a_unit(tmp_path, caplog):
    rows = "0,0,0,0.1\n1,1,0,0.5\n2,2,0,1.0\n"
    with caplog.at_level(logging.WARNING):
        load_nav(write(tmp_path, "time,x,y,heading\n" + rows))
    assert "radians" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        nav = load_nav(write(tmp_path, "time,x,y,heading_deg\n" + rows))
    assert "radians" not in caplog.text
    np.testing.assert_allclose(nav.heading_deg, [0.1, 0.5, 1.0])


def test_two_candidates_pick_by_precedence_and_warn(tmp_path, caplog):
    text = "time,timestamp,x,y,yaw,heading,hdg\n0,100,0,0,10,20,30\n1,101,1,0,10,20,30\n"
    with caplog.at_level(logging.WARNING):
        nav = load_nav(write(tmp_path, text))
    assert nav.describe()["columns"] == {"time": "time", "x": "x", "y": "y",
                                         "heading": "heading"}
    np.testing.assert_allclose(nav.heading_deg, [20.0, 20.0])
    assert "columns 'time', 'timestamp' all fit nav.time: 'time' is used" in caplog.text
    assert "columns 'heading', 'yaw', 'hdg' all fit nav.heading: 'heading' is used" in \
        caplog.text
    # the config's default name comes first: heading_deg before heading
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        nav = load_nav(write(tmp_path, "time,x,y,heading,heading_deg\n0,0,0,1,2\n1,1,0,1,2\n"))
    assert nav.describe()["columns"]["heading"] == "heading_deg"
    assert "'heading_deg', 'heading' all fit nav.heading" in caplog.text


def test_config_names_win_over_recognised_names(tmp_path, caplog):
    text = "time,t_sys,x,y,heading,true_heading\n0,5,0,0,10,80\n1,6,1,0,10,80\n"
    with caplog.at_level(logging.WARNING):
        nav = load_nav(write(tmp_path, text),
                       params=NavParams(time="t_sys", heading="true_heading"))
    assert nav.time_range == (5.0, 6.0)
    np.testing.assert_allclose(nav.heading_deg, [80.0, 80.0])
    assert "all fit" not in caplog.text


START = "2024-11-02T10:00:00Z"
EPOCH_S = 1730541600.0  # 2024-11-02T10:00:00Z


@pytest.mark.parametrize("scale, kind", [(1, "epoch_s"), (1000, "epoch_ms"),
                                         (1_000_000_000, "epoch_ns")])
def test_unix_epoch_times(tmp_path, scale, kind):
    rows = [f"{int(round((EPOCH_S + t) * scale)) if scale > 1 else EPOCH_S + t!r},{t},0"
            for t in (2.0, 4.5, 7.0)]
    path = write(tmp_path, "timestamp,x,y\n" + "\n".join(rows) + "\n")
    nav = load_nav(path, video_start=START)
    np.testing.assert_allclose(nav.time_s, [2.0, 4.5, 7.0], atol=1e-6)
    assert nav.describe()["time"]["kind"] == kind
    assert nav.describe()["time"]["start_utc"] == "2024-11-02T10:00:02.000Z"
    with pytest.raises(NavigationError) as exc:
        load_nav(path)
    text = one_line(exc)
    assert "Unix epoch" in text and "2024-11-02T10:00:02.000Z to 2024-11-02T10:00:07.000Z" in text
    assert "--video-start" in text


def test_milliseconds_on_the_video_clock(tmp_path):
    nav = load_nav(write(tmp_path, "time_ms,x,y\n0,0,0\n1500,1,0\n"))
    assert nav.time_range == (0.0, 1.5) and nav.describe()["time"]["kind"] == "seconds"
    # ... and epoch milliseconds when the column's name says ms
    nav = load_nav(write(tmp_path, f"time_ms,x,y\n{EPOCH_S * 1000:.0f},0,0\n"
                                   f"{EPOCH_S * 1000 + 1500:.0f},1,0\n"), video_start=START)
    assert nav.time_range == (0.0, 1.5) and nav.describe()["time"]["kind"] == "epoch_ms"


def test_vehicle_log_from_the_issue_needs_no_config(tmp_path):
    text = ("timestamp,latitude,longitude,altitude,heading\n"
            "1730541598.0,-77.8500,166.6700,3.1,90\n"
            "1730541600.0,-77.8500,166.6710,3.2,92\n"
            "1730541602.0,-77.8500,166.6720,3.3,94\n")
    nav = load_nav(write(tmp_path, text), video_start=START)
    assert nav.describe()["columns"] == {"time": "timestamp", "lat": "latitude",
                                         "lon": "longitude", "heading": "heading"}
    assert nav.time_range == (-2.0, 2.0)
    got = nav.at([0.0, 1.0])
    np.testing.assert_allclose(got["heading_deg"], [92, 93])
    np.testing.assert_allclose(got["lon"], [166.671, 166.6715], atol=1e-9)
    assert got["range_m"].isna().all()  # altitude is height above the sea floor


def test_configured_column_names(tmp_path):
    params = NavParams(time="t", x="east", y="north", range="alt", heading="hdg")
    nav = load_nav(write(tmp_path, "t,east,north,alt,hdg\n0,0,0,1,0\n2,2,0,3,0\n"),
                   params=params)
    np.testing.assert_allclose(nav.at([1]).to_numpy(), [[1, 0, 2, 0]])


def test_range_from_depth_minus_draft(tmp_path):
    text = "time,x,y,depth_m,ice_draft_m\n0,0,0,10,7\n1,0,0,12,8\n"
    np.testing.assert_allclose(load_nav(write(tmp_path, text)).range_m, [3, 4])
    text = "time,x,y,depth_m\n0,0,0,10\n1,0,0,12\n"
    nav = load_nav(write(tmp_path, text), params=NavParams(ice_draft_m=8.5))
    np.testing.assert_allclose(nav.range_m, [1.5, 3.5])


def test_non_overlapping_ranges_name_both(tmp_path):
    path = write(tmp_path, "time,x,y\n100,0,0\n200,1,1\n")
    with pytest.raises(NavigationError) as exc:
        load_nav(path, video_times=np.arange(40) / 1.0)
    text = one_line(exc)
    assert "100.000 to 200.000 s" in text and "0.000 to 39.000 s" in text
    assert "--nav-offset" in text
    nav = load_nav(path)
    assert nav.check_overlap([150, 250, 300]) == 2


def test_max_gap_leaves_frames_far_from_fixes_without_position(tmp_path):
    path = write(tmp_path, "time,x,y\n0,0,0\n1,1,0\n100,100,0\n")
    nav = load_nav(path, params=NavParams(max_gap_s=5.0))
    np.testing.assert_allclose(nav.at([0.5, 4, 50, 97])["x"], [0.5, 4, NAN, 97])
    assert load_nav(path).at([50])["x"].iloc[0] == pytest.approx(50)


def test_file_errors(tmp_path):
    with pytest.raises(NavigationError, match="does not exist") as exc:
        load_nav(tmp_path / "missing.csv")
    one_line(exc)
    with pytest.raises(NavigationError, match="empty"):
        load_nav(write(tmp_path, ""))
    with pytest.raises(NavigationError, match="neither seconds nor ISO") as exc:
        load_nav(write(tmp_path, "time,x,y\nnoon,0,0\nlater,1,1\n"))
    one_line(exc)
    with pytest.raises(NavigationError, match="swapped"):
        load_nav(write(tmp_path, "time,lat,lon\n0,166.7,-77.8\n"))


def test_semicolon_csv(tmp_path):
    nav = load_nav(write(tmp_path, "time;x;y\n0;0;0\n2;2;2\n"))
    np.testing.assert_allclose(nav.at([1])[["x", "y"]].to_numpy(), [[1, 1]])


def test_navigation_pickles(tmp_path):
    nav = load_nav(write(tmp_path, BIIGLE), video_start="2016-12-19T12:27:00Z")
    nav.to_latlon([0.0], [0.0])  # builds a transformer
    again = pickle.loads(pickle.dumps(nav))
    pd.testing.assert_frame_equal(again.at([3.0]), nav.at([3.0]))
