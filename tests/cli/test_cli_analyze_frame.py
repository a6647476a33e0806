"""``icemap analyze-frame`` prints the four results as JSON; bad input is one line, exit 2."""

import json

import cv2
import numpy as np
from click.testing import CliRunner

from icemap.cli.main import cli


def write_frame(path):
    frame = np.zeros((120, 200, 3), np.uint8)
    frame[:] = (200, 90, 20)
    frame[40:70, 80:120] = (0, 220, 230)
    cv2.imwrite(str(path), frame)


def test_prints_json(tmp_path):
    write_frame(tmp_path / "f.png")
    result = CliRunner().invoke(cli, ["analyze-frame", str(tmp_path / "f.png")])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["width"] == 200 and data["height"] == 120
    assert data["nonice_pct"] == 100 * 1200 / 24000
    assert len(data["detections"]["hue-threshold"]) == 1
    assert data["detections"]["hue-threshold"][0]["x0"] == 80
    assert data["texture_spread"] is None or data["texture_spread"] >= 0


def test_missing_image_is_one_line_exit_2(tmp_path):
    result = CliRunner().invoke(cli, ["analyze-frame", str(tmp_path / "nope.png")])
    assert result.exit_code == 2
    assert result.output.strip().count("\n") == 0
    assert "does not exist" in result.output and "Traceback" not in result.output


def test_not_an_image(tmp_path):
    (tmp_path / "x.png").write_text("hello")
    result = CliRunner().invoke(cli, ["analyze-frame", str(tmp_path / "x.png")])
    assert result.exit_code == 2 and "not a readable image" in result.output


def test_bad_config_value(tmp_path):
    write_frame(tmp_path / "f.png")
    (tmp_path / "c.toml").write_text("[texture]\nradius_px = -3\n")
    result = CliRunner().invoke(cli, ["analyze-frame", str(tmp_path / "f.png"),
                                      "--config", str(tmp_path / "c.toml")])
    assert result.exit_code == 2
    assert "texture.radius_px = -3 is out of range" in result.output


def test_mask_of_wrong_size(tmp_path):
    write_frame(tmp_path / "f.png")
    cv2.imwrite(str(tmp_path / "m.png"), np.full((10, 10), 255, np.uint8))
    result = CliRunner().invoke(cli, ["analyze-frame", str(tmp_path / "f.png"),
                                      "--mask", str(tmp_path / "m.png")])
    assert result.exit_code == 2 and "mask" in result.output


def test_help_offers_no_quiet_flag_it_has_no_bar_for():
    result = CliRunner().invoke(cli, ["analyze-frame", "--help"])
    assert result.exit_code == 0
    assert "-q" not in result.output and "--quiet" not in result.output
    assert "-v, --verbose" in result.output
    assert CliRunner().invoke(cli, ["analyze-frame", "x.png", "-q"]).exit_code == 2


def test_analyze_of_one_image_says_one_frame(tmp_path):
    write_frame(tmp_path / "f.png")
    result = CliRunner().invoke(cli, ["analyze", str(tmp_path / "f.png"), "-o",
                                      str(tmp_path / "out"), "--workers", "1", "--no-report"])
    assert result.exit_code == 0, result.output
    assert "analysed 1 frame (0 skipped)" in result.output
