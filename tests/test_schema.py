"""The output schema: every written column is declared, in the written order, and
docs/outputs.md shows the declarations."""

from __future__ import annotations

from pathlib import Path

import pytest

from icemap.methods import methods_markdown
from icemap.schema import (TABLES, Column, chunk_columns, count_column, output_columns,
                           table_columns, table_markdown, text_columns)

DOC = Path(__file__).parents[1] / "docs" / "outputs.md"


@pytest.mark.parametrize("table", TABLES)
def test_docs_outputs_tables_are_current(table):
    assert table_markdown(table) in DOC.read_text(), \
        "regenerate with: icemap config --outputs-markdown"


def test_docs_outputs_methods_are_current():
    assert methods_markdown() in DOC.read_text(), \
        "regenerate with: icemap config --outputs-markdown"


def test_count_column_and_order():
    assert count_column("hue-threshold") == "n_hue_threshold_anomalies"
    names = output_columns("frames", ["lat", "n_points_anomalies", "frame", "x", "extra",
                                      "n_hue_peaks_anomalies"], ["hue-peaks", "points"])
    # counts follow the order the methods ran in; undeclared columns are not written
    assert names == ["frame", "n_hue_peaks_anomalies", "n_points_anomalies", "x", "lat"]


def test_chunk_columns_are_what_a_frame_alone_gives():
    assert chunk_columns("frames", ["points"]) == [
        "frame", "time_s", "texture_px", "texture_pct", "texture_spread", "n_gftt", "n_surf",
        "nonice_pct"]
    assert chunk_columns("detections", ["points"]) == [
        "frame", "time_s", "method", "x0", "y0", "x1", "y1", "cx", "cy", "area_px", "score",
        "n_box_points", "cluster_size", "mean_hue", "sources", "reason", "mean_l", "mean_a",
        "mean_b"]


def test_names_are_unique_and_text_columns_known():
    for table in TABLES:
        names = [c.name for c in table_columns(table)]
        assert len(names) == len(set(names)), table
    assert {"method", "reason", "anomaly_ids", "utc", "sources"} <= set(text_columns())
    assert "frame" not in text_columns()


def test_bad_declarations_are_refused():
    with pytest.raises(ValueError, match="type must be"):
        Column("x", "double", "", "")
    with pytest.raises(ValueError, match="table must be one of"):
        table_columns("frame")
