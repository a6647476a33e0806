"""Tables that grow while a live run goes on: each row is appended with one ``write`` of whole
lines, so that a reader (pandas, the report) never sees half a row and a killed process leaves
a readable file; ``sync`` pushes them to the disk.

Numbers are written with Python's ``repr`` (exact: reading a row back gives the same float), so
the finished run is computed from what is on disk.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["AppendTable", "read_table"]


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "True" if value else "False"
    if isinstance(value, (float, np.floating)):
        return "" if not math.isfinite(float(value)) else repr(float(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return str(value)


class AppendTable:
    """A CSV file with fixed ``columns``, rows appended as they come (see module doc)."""

    def __init__(self, path: str | Path, columns: Sequence[str]):
        self.path = Path(path)
        self.columns = list(columns)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        self.size = 0   # bytes written: whole lines up to here
        self._write([self.columns])
        self.rows = 0

    def append(self, rows: Iterable[Mapping[str, Any]]) -> None:
        lines = [[_cell(row.get(c)) for c in self.columns] for row in rows]
        if lines:
            self._write(lines)
            self.rows += len(lines)

    def _write(self, lines: list[list[str]]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows(lines)
        data = buf.getvalue().encode()
        self.size += len(data)
        while data:  # a regular file takes it in one write; loop for the rare short write
            n = os.write(self._fd, data)
            data = data[n:]

    def sync(self) -> None:
        if self._fd >= 0:
            os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.fsync(self._fd)
            os.close(self._fd)
            self._fd = -1


def read_table(path: str | Path, *, size: int | None = None, ints: Sequence[str] = (),
               text: Sequence[str] = ()):
    """A growing table as pandas reads it: its first ``size`` bytes (whole rows, as
    :attr:`AppendTable.size` said), ``ints`` as integers where every row has one, ``text``
    columns as strings, ``skipped`` as bool."""
    import pandas as pd

    with open(path, "rb") as f:
        data = f.read() if size is None else f.read(size)
    df = pd.read_csv(io.BytesIO(data), dtype={c: str for c in text}, keep_default_na=True)
    for c in ints:
        if c in df and df[c].notna().all():
            df[c] = df[c].astype("int64")
    if "skipped" in df:
        df["skipped"] = df["skipped"].astype(bool)
    return df
