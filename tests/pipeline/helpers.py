"""Helpers shared by the pipeline tests: run ``icemap analyze``, read and compare its tables."""

from __future__ import annotations

import pandas as pd
from click.testing import CliRunner

from icemap.cli.main import cli

TABLES = ("frames.csv", "detections.csv", "anomalies.csv", "frames_of_interest.csv")


def run(args, env=None):
    """``icemap analyze ARGS`` through click's runner."""
    return CliRunner().invoke(cli, ["analyze", *map(str, args)], env=env,
                              catch_exceptions=False)


def tables(out):
    return {name: pd.read_csv(out / name) for name in TABLES}


def assert_same_tables(a, b):
    ta, tb = tables(a), tables(b)
    for name in TABLES:
        pd.testing.assert_frame_equal(ta[name], tb[name], obj=name)


def one_line_error(result, *needles):
    """The run failed with exit status 2 and one line that names each of ``needles``."""
    assert result.exit_code == 2, result.output
    text = result.output.strip()
    assert "\n" not in text and "Traceback" not in text, text
    for needle in needles:
        assert needle in text, text
