"""The time `icemap analyze` prints covers every stage, the report's share included (issue 23)."""

from icemap.cli.analyze import _timing_line


def test_the_printed_time_adds_up_to_the_whole_command():
    # 24.2 s taken: 9.2 s analysis, 0.4 s linking and tables (wall 9.6 s), 14.0 s report
    line = _timing_line(24.2, {"analysis_s": 9.2, "wall_s": 9.6}, 14.0)
    assert line == ("took 24.2 s: analysis 9.2 s, linking and tables 0.4 s, report 14.0 s "
                    "(58 %), start-up and waiting 0.6 s")
    # --no-report: no report part, nothing left over
    assert _timing_line(9.6, {"analysis_s": 9.2, "wall_s": 9.6}, None) == \
        "took 9.6 s: analysis 9.2 s, linking and tables 0.4 s"
