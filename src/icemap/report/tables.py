"""Read an ``icemap analyze`` output folder back into DataFrames (docs/outputs.md is the contract).

The report never re-analyses: everything it draws comes from these tables and ``run.json``, except
the pixels of the frames of interest, which :mod:`icemap.report.frames` reads from the source.
"""

from __future__ import annotations

from icemap.io.tables import RunTables, load_run, lonlat, read_json

__all__ = ["RunTables", "load_run", "lonlat", "read_json"]
