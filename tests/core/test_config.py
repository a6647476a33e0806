"""Configuration: paper defaults, TOML round trip, and errors that name the key and the range."""

import dataclasses

import pytest

from icemap.config import AnalysisConfig, ColorParams, describe_defaults, load_config
from icemap.errors import ConfigError


def test_paper_defaults():
    c = AnalysisConfig()
    assert c.texture.radius_px == 20 and c.texture.combine == "and"
    assert c.points.corners_per_cluster == 20 and c.points.pct_per_cluster == 0.8
    assert c.points.box_px == 30 and c.points.rule == "paper"
    assert (c.color.hue_low, c.color.hue_high) == (82, 151)
    assert (c.hue.stop_low, c.hue.stop_high) == (82, 150)
    assert (c.hue.max_peak_fraction, c.hue.min_peak_fraction) == (0.1, 0.0001)
    assert c.hue.morph_iterations == 4 and c.hue.min_area_fraction == 0.0003


def test_every_default_names_its_source():
    rows = describe_defaults()
    assert rows and all(r["source"] and r["doc"] for r in rows)


def test_toml_round_trip(tmp_path):
    c = AnalysisConfig().with_values(points__rule="ratio", camera__hfov_deg=70.0,
                                     nav__crs="EPSG:3031")
    path = tmp_path / "c.toml"
    path.write_text(c.to_toml())
    assert load_config(path) == c
    assert c.differences() == {"points.rule": ("paper", "ratio"),
                               "camera.hfov_deg": (80.0, 70.0),
                               "nav.crs": (None, "EPSG:3031")}


def test_ints_are_accepted_for_floats_and_lists_for_tuples():
    c = load_config({"gftt": {"min_distance": 12}, "points": {"detectors": ["surf"]}})
    assert c.gftt.min_distance == 12.0 and c.points.detectors == ("surf",)


@pytest.mark.parametrize("data, message", [
    ({"hue": {"min_area": 1}}, r"unknown configuration key hue\.min_area: \[hue\] has"),
    ({"colour": {}}, r"unknown configuration section \[colour\]"),
    ({"hue": {"min_area_fraction": 1.5}}, r"hue\.min_area_fraction = 1\.5 is out of range: "
                                          r"allowed 0\.0 <= value <= 1\.0"),
    ({"texture": {"radius_px": 0}}, r"texture\.radius_px = 0 is out of range"),
    ({"texture": {"radius_px": 2.5}}, r"texture\.radius_px must be an integer"),
    ({"texture": {"combine": "xor"}}, r"texture\.combine = 'xor' is not allowed: choose one of "
                                      r"and, or, gftt, surf"),
    ({"gftt": {"quality_level": 0}}, r"gftt\.quality_level = 0\.0 is out of range: allowed "
                                     r"0\.0 < value <= 1\.0"),
    ({"color": {"hue_low": 160}}, r"color\.hue_low \(160\) must be <= color\.hue_high"),
    ({"points": {"detectors": ["sift"]}}, r"points\.detectors contains \['sift'\]"),
    ({"gftt": {"max_corners": "many"}}, r"gftt\.max_corners must be a number"),
    ({"hue": 3}, r"\[hue\] must be a table"),
])
def test_bad_values_name_key_and_range(data, message):
    with pytest.raises(ConfigError, match=message):
        load_config(data)


def test_dataclasses_validate_on_construction_and_are_frozen():
    with pytest.raises(ConfigError, match="color.min_value"):
        ColorParams(min_value=300)
    with pytest.raises(dataclasses.FrozenInstanceError):
        ColorParams().hue_low = 3


def test_bad_toml_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[hue\nx=")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_config(path)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.toml")
    path.write_text("[hue]\nmin_area_fraction = -1\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: hue\.min_area_fraction"):
        load_config(path)


def test_docs_configuration_table_is_current():
    from pathlib import Path

    from icemap.config import defaults_markdown

    doc = (Path(__file__).parents[2] / "docs" / "configuration.md").read_text()
    assert defaults_markdown() in doc, "regenerate with: icemap config --markdown"


def test_defaults_toml_loads_back_to_the_defaults():
    import tomllib

    from icemap.config import defaults_toml

    assert load_config(tomllib.loads(defaults_toml())) == AnalysisConfig()
