"""Live navigation: a CSV followed as it grows, NMEA 0183 sentences over UDP (127.0.0.1)."""

from __future__ import annotations

import socket
import threading
import time
from datetime import UTC, datetime, timedelta

import cv2
import pandas as pd
import pytest
from conftest import scene

from icemap.config import AnalysisConfig, NavParams
from icemap.live import LiveOptions, LiveRun
from icemap.live.nav import NavFollower, parse_nmea

PAPER = AnalysisConfig().with_values(pipeline__methods=("points", "hue-peaks", "hue-threshold"))


def _nmea(body: str) -> str:
    check = 0
    for ch in body:
        check ^= ord(ch)
    return f"${body}*{check:02X}"


def test_parse_nmea_sentences():
    assert parse_nmea(_nmea("GPGGA,101500,7751.000,S,16640.200,E,1,08,0.9,0.0,M,,,,")) == {
        "lat": -77.85, "lon": 166.67}
    rmc = parse_nmea(_nmea("GPRMC,101500,A,7751.500,S,16640.800,E,0.5,54.7,251226,,"))
    assert rmc == {"lat": pytest.approx(-77.858333333), "lon": pytest.approx(166.68)}
    assert parse_nmea(_nmea("GPRMC,101500,V,,,,,,,251226,,")) == {}   # no valid fix
    assert parse_nmea(_nmea("HEHDT,274.5,T")) == {"heading_deg": 274.5}
    # magnetic 350 + deviation 2 E + variation 15 E = 367 -> 7
    assert parse_nmea(_nmea("HCHDG,350.0,2.0,E,15.0,E")) == {"heading_deg": pytest.approx(7.0)}
    assert parse_nmea(_nmea("SDDBT,10.2,f,3.1,M,1.7,F")) == {"range_m": 3.1}
    assert parse_nmea(_nmea("SDDPT,3.0,0.2")) == {"range_m": pytest.approx(3.2)}
    assert parse_nmea("$HEHDT,274.5,T*00") == {}                       # bad checksum
    assert parse_nmea("garbage") == {}


def test_growing_csv_is_followed(tmp_path):
    out = tmp_path / "out"
    (out / ".icemap").mkdir(parents=True)
    nav = tmp_path / "nav.csv"
    nav.write_text("time,x,y,heading_deg,range_m\n0.0,0.0,0.0,90,2.0\n1.0,1.0,0.0,90,2.0\n2.0,2.")
    follower = NavFollower(str(nav), out, params=NavParams())
    follower.refresh()
    assert follower.nav is None                     # nothing before the run's clock starts
    follower.video_start = datetime(2026, 1, 1, tzinfo=UTC)
    follower.refresh()
    assert follower.nav.time_range == (0.0, 1.0)    # the half-written row is not read
    with open(nav, "a") as f:
        f.write("0,0.0,90,2.0\n3.0,3.0,0.0,90,2.0\n")
    follower.refresh()
    assert follower.nav.time_range == (0.0, 3.0)
    assert follower.nav.at([2.5])["x"].iloc[0] == pytest.approx(2.5)
    assert follower.final().path == nav


def test_live_rows_get_positions_from_nmea(tmp_path):
    """NMEA positions and heading sent to a UDP port while images arrive: the rows get them."""
    incoming = tmp_path / "incoming"
    incoming.mkdir()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    opts = LiveOptions(nav=f"udp://127.0.0.1:{port}", idle_timeout_s=2.5, workers=1,
                       checkpoint_s=1.0)
    run = LiveRun(str(incoming), out, config=PAPER, options=opts)
    run.start()
    run.nav_follower.poll_s = 0.2
    stop = threading.Event()

    def vehicle():
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            k = 0
            while not stop.is_set() and k < 200:
                minutes = 51.0 + 0.0001 * k
                tx.sendto((_nmea(f"GPGGA,101500,77{minutes:06.3f},S,16640.200,E,1,08,0.9,0,M,,,,")
                           + "\r\n" + _nmea("HEHDT,45.0,T") + "\r\n").encode(),
                          ("127.0.0.1", port))
                k += 1
                time.sleep(0.05)

    tx = threading.Thread(target=vehicle)
    tx.start()
    try:
        time.sleep(0.6)
        for i in range(4):
            cv2.imwrite(str(incoming / f"img{i}.png"), scene(i))
            time.sleep(0.4)
        run.wait()
    finally:
        stop.set()
        tx.join()
    info = run.finish()
    frames = pd.read_csv(out / "frames.csv")
    assert len(frames) == 4
    got = frames.dropna(subset=["lat"])
    assert len(got) >= 3
    assert got["lat"].between(-77.86, -77.84).all() and got["lon"].round(4).eq(166.67).all()
    assert got["heading_deg"].eq(45.0).all()
    fixes = pd.read_csv(out / "nav_nmea.csv")
    assert len(fixes) >= 10 and set(fixes.columns) >= {"utc", "lat", "lon", "heading_deg"}
    assert info["inputs"]["nav"]["path"].endswith("nav_nmea.csv")
    first = datetime.fromisoformat(fixes["utc"].iloc[0])
    assert abs(first - datetime.now(UTC)) < timedelta(minutes=5)
