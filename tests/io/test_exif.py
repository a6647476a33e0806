"""EXIF times and GPS tags of JPEGs written in the tests with Pillow."""

from __future__ import annotations

import json
import logging
from datetime import UTC, datetime

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from icemap.cli.main import cli
from icemap.errors import InputError
from icemap.io.exif import exif_navigation, parse_utc_offset, read_exif
from icemap.io.sources import open_source


def write_jpeg(path, i, *, taken=None, subsec=None, offset=None, gps=None, direction=None):
    rng = np.random.default_rng(i)
    image = Image.fromarray(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8))
    exif = Image.Exif()
    tags = exif.get_ifd(0x8769)
    if taken is not None:
        tags[36867] = taken
    if subsec is not None:
        tags[37521] = subsec
    if offset is not None:
        tags[36881] = offset
    if gps is not None:
        (lat, lat_ref), (lon, lon_ref) = gps
        g = exif.get_ifd(0x8825)
        g[1], g[2], g[3], g[4] = lat_ref, lat, lon_ref, lon
        if direction is not None:
            g[16], g[17] = "T", direction
    image.save(path, exif=exif, quality=95)
    return path


def dms(value):
    d = int(value)
    m = int((value - d) * 60)
    return (float(d), float(m), round((value - d - m / 60) * 3600, 4))


def folder(tmp_path, n=4, *, offset="+13:00", gps=True):
    root = tmp_path / "stills"
    root.mkdir(parents=True)
    for i in range(n):
        lat, lon = 77.85 + 0.0001 * i, 166.67 + 0.0002 * i
        write_jpeg(root / f"IMG_{i + 1:04d}.JPG", i, taken=f"2024-11-03 00:00:{10 + 2 * i:02d}"
                   .replace("-", ":"), subsec="50", offset=offset,
                   gps=((dms(lat), "S"), (dms(lon), "E")) if gps else None,
                   direction=90.0 + i)
    return root


def test_exif_times_with_their_offset_are_utc(tmp_path):
    src = open_source(folder(tmp_path))
    np.testing.assert_allclose(src.frame_times(), [0, 2, 4, 6])
    # 00:00:10.5 at +13:00 is 11:00:10.5 UTC the day before
    assert src.creation_time == datetime(2024, 11, 2, 11, 0, 10, 500000, tzinfo=UTC)
    assert (src.start_time, src.start_time_from) == (src.creation_time, "exif")
    assert src.fps == pytest.approx(0.5)


def test_local_exif_times_need_an_offset(tmp_path, caplog):
    root = folder(tmp_path, offset=None)
    with caplog.at_level(logging.WARNING):
        src = open_source(root)
    np.testing.assert_allclose(src.frame_times(), [0, 2, 4, 6])
    assert src.creation_time is None and "--exif-utc-offset" in caplog.text
    src = open_source(root, exif_utc_offset="-03:30")
    assert src.creation_time == datetime(2024, 11, 3, 3, 30, 10, 500000, tzinfo=UTC)
    # --fps and --times still win over EXIF
    np.testing.assert_allclose(open_source(root, fps=10).frame_times(), [0, 0.1, 0.2, 0.3])


def test_images_without_exif_keep_the_index_times(tmp_path, caplog):
    root = tmp_path / "plain"
    root.mkdir()
    for i in range(3):
        write_jpeg(root / f"a{i}.jpg", i)
    with caplog.at_level(logging.WARNING):
        src = open_source(root)
    np.testing.assert_allclose(src.frame_times(), [0, 1, 2])
    assert "no --fps or --times" in caplog.text


def test_gps_tags_are_navigation(tmp_path):
    src = open_source(folder(tmp_path))
    tags = read_exif(src.files[1])
    assert tags["lat"] == pytest.approx(-77.8501, abs=1e-7)
    assert tags["lon"] == pytest.approx(166.6702, abs=1e-7)
    nav = exif_navigation(src, video_start=src.creation_time)
    got = nav.at([0.0, 1.0, 6.0])
    np.testing.assert_allclose(got["lat"], [-77.85, -77.85005, -77.8503], atol=1e-7)
    np.testing.assert_allclose(got["heading_deg"], [90.0, 90.5, 93.0])
    assert nav.describe()["from"] == "exif-gps"
    assert exif_navigation(open_source(folder(tmp_path / "b", gps=False))) is None


@pytest.mark.parametrize("text, minutes", [("+13:00", 780), ("-0330", -210), ("+5", 300),
                                           ("Z", 0), ("UTC+01:00", 60)])
def test_utc_offsets(text, minutes):
    assert parse_utc_offset(text).utcoffset(None).total_seconds() == 60 * minutes


def test_bad_utc_offset_is_an_error():
    with pytest.raises(InputError, match="not one"):
        parse_utc_offset("13 hours")


def test_analyze_maps_a_folder_by_its_exif(tmp_path):
    out = tmp_path / "out"
    result = CliRunner().invoke(cli, ["analyze", str(folder(tmp_path)), "-o", str(out), "-q",
                                      "--workers", "1", "--no-report"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    import pandas as pd

    frames = pd.read_csv(out / "frames.csv")
    np.testing.assert_allclose(frames["lat"], [-77.85, -77.8501, -77.8502, -77.8503], atol=1e-7)
    assert frames["utc"].iloc[0] == "2024-11-02T11:00:10.500+00:00"
    run = json.loads((out / "run.json").read_text())
    assert run["inputs"]["nav"]["from"] == "exif-gps"
