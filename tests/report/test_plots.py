import math

import cv2
import numpy as np
import pandas as pd
import pytest
from report_outputs import make_out

from icemap.report import plots, series
from icemap.report.tables import load_run


def _check_png(path, min_kb=8):
    assert path.is_file(), path
    assert path.stat().st_size > min_kb * 1000, f"{path.name} is suspiciously small"
    img = cv2.imread(str(path))
    assert img is not None and img.shape[0] > 300 and img.shape[1] > 400
    # A figure, not a blank page: many distinct grey levels and real contrast.
    assert img.std() > 15
    return img


@pytest.fixture
def tables(tmp_path):
    return load_run(make_out(tmp_path / "out", nav="geographic", write_source=False))


@pytest.mark.slow
def test_maps_are_written_and_non_trivial(tables, tmp_path):
    f, d, a = tables.frames, tables.detections, tables.anomalies
    _check_png(plots.texture_map(f, tmp_path / "t.png"))
    _check_png(plots.colour_map(f, tmp_path / "c.png"))
    for m in ("points", "hue-peaks", "hue-threshold"):
        _check_png(plots.detection_map(f, d, tmp_path / f"d_{m}.png", method=m,
                                       frame_size=(192, 108)))
    _check_png(plots.anomaly_map(f, a, tmp_path / "a.png", methods=tables.methods))
    _check_png(plots.footprint_map(f, tmp_path / "fp.png"))
    _check_png(series.time_series(f, d, tables.foi, tmp_path / "ts.png",
                                 methods=tables.methods))


def test_time_series_needs_no_navigation(tmp_path):
    t = load_run(make_out(tmp_path / "out", nav=None, write_source=False))
    assert "x" not in t.frames
    _check_png(series.time_series(t.frames, t.detections, t.foi, tmp_path / "ts.png",
                                 methods=t.methods))


def test_plots_survive_empty_tables(tmp_path):
    f = pd.DataFrame({"frame": [0, 1, 2], "time_s": [0.0, 1.0, 2.0], "texture_pct": [1.0, 2, 3],
                      "nonice_pct": [0.0, 0, 0], "x": [0.0, 1, 2], "y": [0.0, 0, 1]})
    d = pd.DataFrame({c: [] for c in ("frame", "time_s", "method", "x0", "y0", "x1", "y1")})
    foi = pd.DataFrame({"rank": [], "frame": [], "time_s": []})
    plots.detection_map(f, d, tmp_path / "d.png", method="points")
    series.time_series(f, d, foi, tmp_path / "ts.png", methods=["points"])
    assert (tmp_path / "d.png").stat().st_size > 1000


def test_footprint_polygons_follow_heading_and_mounting():
    # Heading east, 4 m wide x 2 m high footprint; image top = forward (east),
    # image right = port (north when heading east).
    f = pd.DataFrame({"x": [10.0], "y": [5.0], "heading_deg": [90.0], "footprint_w_m": [4.0],
                      "footprint_h_m": [2.0]})
    poly = plots.footprint_polygons(f)[0]
    # corners: top-left, top-right, bottom-right, bottom-left of the image
    expected = np.array([[11.0, 3.0], [11.0, 7.0], [9.0, 7.0], [9.0, 3.0]])
    np.testing.assert_allclose(poly, expected, atol=1e-9)
    # Heading north with the right side starboard: image right is east.
    f["heading_deg"] = 0.0
    poly = plots.footprint_polygons(f, image_right="starboard")[0]
    np.testing.assert_allclose(poly, [[8.0, 6.0], [12.0, 6.0], [12.0, 4.0], [8.0, 4.0]],
                               atol=1e-9)


@pytest.mark.parametrize("span, length", [(17.0, 2.0), (4.5, 0.5), (1200.0, 200.0),
                                          (0.3, 0.05)])
def test_scale_bar_length_is_a_round_fifth(span, length):
    assert math.isclose(plots._nice_length(span), length)
