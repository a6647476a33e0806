"""``icemap demo`` runs the whole chain on a tiny mission and says where to look."""

import json

import pytest
from click.testing import CliRunner

from icemap.cli.main import cli

pytestmark = pytest.mark.slow  # the whole chain: simulate, analyse, evaluate, report


def test_demo_on_a_tiny_mission(tmp_path):
    out = tmp_path / "demo"
    args = ["demo", str(out), "--frames", "16", "--size", "320x180", "--workers", "1"]
    result = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    for path in ("mission/mission.mp4", "mission/truth.json", "run/frames.csv",
                 "run/evaluation.json", "run/evaluation.md", "run/report.html"):
        assert (out / path).exists(), path
    evaluation = json.loads((out / "run" / "evaluation.json").read_text())
    assert evaluation["frames"]["evaluated"] == 16
    assert str(out / "run" / "report.html") in result.output
    # the headline leads with the primary method, then the others as evaluated
    found = [line.split()[0] for line in result.output.splitlines() if " found " in line]
    assert found == ["adaptive", *[m for m in evaluation["methods"] if m != "adaptive"]]
    # A second demo into the same folder replaces the first.
    again = CliRunner().invoke(cli, [*args, "-q"], catch_exceptions=False)
    assert again.exit_code == 0, again.output


def test_demo_refuses_a_folder_that_is_not_a_demo(tmp_path):
    (tmp_path / "notes.txt").write_text("keep me")
    result = CliRunner().invoke(cli, ["demo", str(tmp_path)])
    assert result.exit_code == 2 and "not empty" in result.output
    assert (tmp_path / "notes.txt").read_text() == "keep me"
