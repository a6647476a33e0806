"""Every export and ``icemap report`` on the tables real runs produce: positions for some, none
or all rows, NaN and inf where a position should be, empty tables, one frame (issue 23).

Each case is checked against what the tables say: a GeoJSON feature and a KML placemark for
exactly the anomalies with a finite position, a VIAME row and a COCO annotation for every
detection, a GeoTIFF only where a frame has a finite position and footprint - and no warning
that a stage failed.
"""

from __future__ import annotations

import json
import logging
import math
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from report_outputs import make_out
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from icemap.cli.main import cli
from icemap.report import write_exports
from icemap.report.exports import KML_NS

POSITION_COLUMNS = ("x", "y", "lat", "lon", "world_x", "world_y", "range_m", "heading_deg",
                    "footprint_w_m", "footprint_h_m", "size_m")
TABLES = ("frames.csv", "detections.csv", "anomalies.csv", "frames_of_interest.csv")


@st.composite
def run_shapes(draw):
    return dict(
        nav=draw(st.sampled_from(["geographic", "epsg3031", "local", None])),
        n=draw(st.sampled_from([30, 48])),
        one_frame=draw(st.booleans()),
        positioned=draw(st.sampled_from(["all", "some", "none"])),
        poison=draw(st.sampled_from([math.nan, math.inf, -math.inf, ""])),
        empty=draw(st.sets(st.sampled_from(["detections.csv", "anomalies.csv",
                                            "frames_of_interest.csv"]))),
        seed=draw(st.integers(0, 2**16)))


def build(root: Path, shape: dict, *, write_source: bool = False) -> Path:
    """An OUT of ``shape``: make_out's run with positions blanked or poisoned, tables
    emptied."""
    out = make_out(root / "out", nav=shape["nav"], n=shape["n"], write_source=write_source)
    rng = np.random.default_rng(shape["seed"])
    keep = None
    if shape["one_frame"]:  # the frame with the most detections (a one-image run)
        det = pd.read_csv(out / "detections.csv")
        keep = int(det["frame"].mode().iloc[0])
    for name in TABLES:
        df = pd.read_csv(out / name)
        if keep is not None and name != "anomalies.csv":
            df = df[df["frame"] == keep]
        elif keep is not None:
            df = df[df["anomaly_id"].isin(pd.read_csv(out / "detections.csv")["anomaly_id"])]
        if name in shape["empty"]:
            df = df.iloc[0:0]
        cols = [c for c in POSITION_COLUMNS if c in df]
        if shape["positioned"] == "none":
            rows = np.ones(len(df), bool)
        elif shape["positioned"] == "some":
            rows = rng.random(len(df)) < 0.5
        else:
            rows = np.zeros(len(df), bool)
        if cols and rows.any():
            df[cols] = df[cols].astype(object)
            df.loc[rows, cols] = shape["poison"]
        df.to_csv(out / name, index=False)
    return out


def finite_positions(out: Path) -> int:
    an = pd.read_csv(out / "anomalies.csv")
    if not len(an) or "lon" not in an and "world_x" not in an:
        return 0
    cols = ["lon", "lat"] if "lon" in an else ["world_x", "world_y"]
    v = an[cols].apply(pd.to_numeric, errors="coerce").to_numpy(float)
    return int(np.isfinite(v).all(axis=1).sum())


def check_exports(out: Path, shape: dict) -> None:
    det = pd.read_csv(out / "detections.csv")
    rows = [ln for ln in (out / "viame.csv").read_text(encoding="utf-8").splitlines()
            if ln and not ln.startswith("#")]
    assert len(rows) == len(det)
    coco = json.loads((out / "coco.json").read_text(encoding="utf-8"))
    assert len(coco["annotations"]) == len(det)
    geographic = shape["nav"] in ("geographic", "epsg3031")
    if not geographic:
        assert not (out / "anomalies.geojson").exists()
        assert not (out / "anomalies.kml").exists()
        return
    gj = json.loads((out / "anomalies.geojson").read_text(encoding="utf-8"))
    expected = finite_positions(out)
    assert len(gj["features"]) == expected
    for f in gj["features"]:
        lon, lat = f["geometry"]["coordinates"]
        assert -180 <= lon <= 180 and -90 <= lat <= 90
    root = ET.parse(out / "anomalies.kml").getroot()
    assert len(root.findall(f".//{{{KML_NS}}}Placemark")) == expected


def no_failed_stage(caplog) -> None:
    failed = [r.getMessage() for r in caplog.records
              if r.levelno >= logging.WARNING and "not written" in r.getMessage()]
    assert not failed, failed


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(shape=run_shapes())
def test_every_export_on_any_tables(shape, caplog):
    root = Path(tempfile.mkdtemp(prefix="icemap-any-"))
    try:
        caplog.clear()
        out = build(root, shape)
        written = write_exports(out)
        assert written["viame.csv"] and written["coco.json"]
        check_exports(out, shape)
        from icemap.report.rasters import write_rasters
        from icemap.report.tables import load_run

        tifs = write_rasters(load_run(out), out / "maps")
        if shape["positioned"] == "none" or shape["nav"] in ("local", None):
            assert not tifs
        no_failed_stage(caplog)
    finally:
        shutil.rmtree(root, ignore_errors=True)


@pytest.mark.slow
@settings(max_examples=6, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(shape=run_shapes())
def test_icemap_report_on_any_tables(shape, caplog, fast_features):
    root = Path(tempfile.mkdtemp(prefix="icemap-any-"))
    try:
        caplog.clear()
        out = build(root, shape, write_source=True)
        result = CliRunner().invoke(cli, ["report", str(out), "-q"])
        assert result.exit_code == 0, result.output
        page = (out / "report.html").read_text(encoding="utf-8")
        assert "Traceback" not in page
        check_exports(out, shape)
        no_failed_stage(caplog)
    finally:
        shutil.rmtree(root, ignore_errors=True)
