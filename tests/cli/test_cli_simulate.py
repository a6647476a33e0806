"""``icemap simulate`` through the command line, on a tiny mission."""

import json

import av
import cv2
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from pyproj import Transformer

from icemap.cli.main import cli
from icemap.config import load_config

pytestmark = pytest.mark.slow  # the simulator renders whole missions

FRAMES, W, H = 12, 320, 180


@pytest.fixture(scope="module")
def mission(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "mission"
    result = CliRunner().invoke(cli, ["simulate", str(out), "--frames", str(FRAMES),
                                      "--size", f"{W}x{H}", "--seed", "1", "--vehicle-mask",
                                      "-q"])
    assert result.exit_code == 0, result.output
    return out


def test_writes_every_file(mission):
    for name in ("mission.mp4", "nav.csv", "camera.toml", "truth.json", "truth_map.png",
                 "vehicle_mask.png"):
        assert (mission / name).stat().st_size > 0, name
    assert not list(mission.glob("*.part"))


def test_video_has_the_frames_asked_for(mission):
    with av.open(str(mission / "mission.mp4")) as container:
        stream = container.streams.video[0]
        frames = [f.to_ndarray(format="bgr24") for f in container.decode(stream)]
        assert float(stream.average_rate) == 10.0
    assert len(frames) == FRAMES and frames[0].shape == (H, W, 3)


def test_camera_config_loads_with_the_sim_geometry(mission):
    cam = load_config(mission / "camera.toml").camera
    assert (cam.model, cam.hfov_deg, cam.vfov_deg, cam.image_top, cam.image_right) == (
        "up", 80.0, 50.0, "forward", "port")


def test_nav_has_local_and_geographic_positions(mission):
    nav = pd.read_csv(mission / "nav.csv")
    assert list(nav.columns) == ["time", "x", "y", "lat", "lon", "range_m", "heading_deg"]
    assert len(nav) == FRAMES
    assert nav.loc[0, ["x", "y"]].tolist() == [0.0, 0.0]
    assert nav.loc[0, ["lat", "lon"]].tolist() == [-77.85, 166.67]
    np.testing.assert_allclose(nav["time"], np.arange(FRAMES) / 10)
    # an analysis that centres an azimuthal equidistant frame on the first fix gets x/y back
    to_local = Transformer.from_crs("EPSG:4326", "+proj=aeqd +lat_0=-77.85 +lon_0=166.67 "
                                    "+datum=WGS84", always_xy=True)
    x, y = to_local.transform(nav["lon"].to_numpy(), nav["lat"].to_numpy())
    np.testing.assert_allclose(x, nav["x"], atol=1e-3)
    np.testing.assert_allclose(y, nav["y"], atol=1e-3)


def test_truth_describes_every_frame_and_anomaly(mission):
    truth = json.loads((mission / "truth.json").read_text())
    assert truth["frame_size"] == [W, H]
    assert len(truth["anomalies"]) == 24
    assert sum(a["color_class"] == "non-blue" for a in truth["anomalies"]) == 20
    assert [f["frame"] for f in truth["frames"]] == list(range(FRAMES))
    mask = cv2.imread(str(mission / "vehicle_mask.png"), cv2.IMREAD_GRAYSCALE)
    assert mask.shape == (H, W)
    for f in truth["frames"]:
        assert f["valid_px"] == np.count_nonzero(mask)
        assert f["ice_type"] == max(f["ice_fractions"], key=f["ice_fractions"].get)
        for a in f["anomalies"]:
            x0, y0, x1, y1 = a["box"]
            assert 0 <= x0 < x1 <= W and 0 <= y0 < y1 <= H
            assert sum(a["rle"]) == (x1 - x0) * (y1 - y0)
        assert {"x", "y", "lat", "lon", "range_m", "heading_deg"} <= set(f["pose"])


def test_same_seed_same_mission(mission, tmp_path):
    out = tmp_path / "again"
    result = CliRunner().invoke(cli, ["simulate", str(out), "--frames", str(FRAMES),
                                      "--size", f"{W}x{H}", "--seed", "1", "--vehicle-mask",
                                      "-q"])
    assert result.exit_code == 0, result.output
    for name in ("truth.json", "nav.csv", "mission.mp4"):
        assert (out / name).read_bytes() == (mission / name).read_bytes(), name


def test_non_empty_out_is_refused_in_one_line(mission):
    result = CliRunner().invoke(cli, ["simulate", str(mission), "--frames", "2",
                                      "--size", f"{W}x{H}"])
    assert result.exit_code == 2
    assert "--overwrite" in result.output and "Traceback" not in result.output


def test_bad_size_is_a_usage_error(tmp_path):
    result = CliRunner().invoke(cli, ["simulate", str(tmp_path / "x"), "--size", "big"])
    assert result.exit_code == 2 and "WIDTHxHEIGHT" in result.output


def test_print_config_needs_no_out_but_a_mission_does(tmp_path):
    shown = CliRunner().invoke(cli, ["simulate", "--preset", "hard", "--print-config"])
    assert shown.exit_code == 0 and "[water]" in shown.output and "keyint = 250" in shown.output
    missing = CliRunner().invoke(cli, ["simulate", "--frames", "2"])
    assert missing.exit_code == 2 and "missing OUT" in missing.output
    assert [ln for ln in missing.output.splitlines() if ln.startswith("Error")] == [
        "Error: missing OUT: name the folder to write the mission into"]
