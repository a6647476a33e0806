"""The tables of an output folder read back: the Parquet copy when it is at least as new as the
CSV (faster, exact types), else the CSV (a killed live run may have appended only CSVs)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd

log = logging.getLogger(__name__)


def parquet_beside(csv_path: Path) -> Path | None:
    """``NAME.parquet`` beside ``NAME.csv`` when it exists and is at least as new as the CSV."""
    pq = csv_path.with_suffix(".parquet")
    try:
        if pq.is_file() and (not csv_path.is_file()
                             or pq.stat().st_mtime_ns >= csv_path.stat().st_mtime_ns):
            return pq
    except OSError:
        return None
    return None


def read_output_table(csv_path: str | Path, *, dtype=None) -> pd.DataFrame:
    """The table of ``csv_path`` (``OUT/detections.csv``, ...), from its Parquet copy when that
    is current.

    Raises the reader's own errors (``FileNotFoundError``, pandas' parser errors) for the
    caller to turn into a message; an unreadable Parquet copy falls back to the CSV.
    """
    csv_path = Path(csv_path)
    pq = parquet_beside(csv_path)
    if pq is not None:
        try:
            return _as_csv_reads_it(pd.read_parquet(pq))
        except (OSError, ValueError) as exc:  # a truncated copy: the CSV is the record
            log.warning("%s is unreadable (%s): reading %s", pq.name, exc, csv_path.name)
    return pd.read_csv(csv_path, dtype=dtype, keep_default_na=True)


def _as_csv_reads_it(df: pd.DataFrame) -> pd.DataFrame:
    """Empty text cells as missing values, as the CSV reader gives them."""
    for c in df.select_dtypes(include=["object", "string"]).columns:
        col = df[c].astype(object)
        df[c] = col.where(col.notna() & (col != ""), np.nan)
    return df
