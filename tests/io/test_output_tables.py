"""Tables of an output folder read back from Parquet when it is at least as new as the CSV."""

import logging
import os

import numpy as np
import pandas as pd

from icemap.io.tables import read_output_table


def write_both(tmp_path, csv_rows, parquet_rows, *, parquet_newer):
    csv = tmp_path / "frames.csv"
    pd.DataFrame({"frame": range(csv_rows), "label": "x"}).to_csv(csv, index=False)
    pq = tmp_path / "frames.parquet"
    pd.DataFrame({"frame": range(parquet_rows), "label": ["", *["x"] * (parquet_rows - 1)]}
                 ).to_parquet(pq, index=False)
    t = os.stat(csv).st_mtime_ns
    os.utime(pq, ns=(t + 10**9, t + 10**9) if parquet_newer else (t - 10**9, t - 10**9))
    return csv


def test_the_parquet_copy_is_read_when_current(tmp_path):
    df = read_output_table(write_both(tmp_path, 3, 5, parquet_newer=True))
    assert len(df) == 5
    assert np.isnan(df["label"][0])  # an empty text cell is missing, as in the CSV


def test_a_csv_appended_after_the_parquet_wins(tmp_path):
    # a killed live run appends frames.csv after the last Parquet copy
    assert len(read_output_table(write_both(tmp_path, 7, 5, parquet_newer=False))) == 7


def test_an_unreadable_parquet_falls_back_to_the_csv(tmp_path, caplog):
    csv = write_both(tmp_path, 3, 5, parquet_newer=True)
    (tmp_path / "frames.parquet").write_bytes(b"PAR1 truncated")
    os.utime(tmp_path / "frames.parquet", ns=(os.stat(csv).st_mtime_ns + 10**9,) * 2)
    # the level is set here: an earlier test's CLI run leaves the root logger at its -q level
    with caplog.at_level(logging.WARNING, logger="icemap"):
        assert len(read_output_table(csv)) == 3
    assert "unreadable" in caplog.text
