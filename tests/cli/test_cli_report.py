"""``icemap report`` on an output folder: rebuilt from the tables, quiet, refused in one line."""

import pytest
from click.testing import CliRunner
from report_outputs import fast_features, make_out  # noqa: F401  (a fixture)

from icemap.cli.main import cli


@pytest.mark.slow
def test_report_command_rebuilds_from_the_tables(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="geographic")
    result = CliRunner().invoke(cli, ["report", str(out), "--max-gallery", "3"])
    assert result.exit_code == 0, result.output
    assert f"report: {out / 'report.html'}" in result.output
    assert (out / "report.html").is_file() and (out / "viame.csv").is_file()
    assert len(list((out / "assets" / "foi").glob("frame_???????_thumb.jpg"))) == 3


@pytest.mark.slow
def test_report_command_quiet_prints_nothing(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="local", write_source=False)
    result = CliRunner().invoke(cli, ["report", str(out), "-q"])
    assert result.exit_code == 0 and result.output == ""


def test_report_command_on_a_folder_that_is_not_out(tmp_path):
    (tmp_path / "x").mkdir()
    result = CliRunner().invoke(cli, ["report", str(tmp_path / "x")])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("icemap: error:")
    assert "run.json is missing" in lines[0] and "icemap analyze" in lines[0]
    assert "Traceback" not in result.output
