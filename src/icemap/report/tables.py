"""Read an ``icemap analyze`` output folder back into DataFrames (docs/outputs.md is the contract).

The report never re-analyses: everything it draws comes from these tables and ``run.json``, except
the pixels of the frames of interest, which :mod:`icemap.report.frames` reads from the source.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from icemap.errors import InputError
from icemap.io.tables import parquet_beside, read_output_table
from icemap.methods import default_methods
from icemap.schema import text_columns

log = logging.getLogger(__name__)

_REQUIRED = {
    "frames.csv": ("frame", "time_s", "texture_pct", "nonice_pct"),
    "detections.csv": ("frame", "time_s", "method", "x0", "y0", "x1", "y1"),
    "anomalies.csv": ("anomaly_id",),
    "frames_of_interest.csv": ("rank", "frame", "time_s"),
}


@dataclass(frozen=True, eq=False)
class RunTables:
    """The tables and provenance of one run, as ``icemap analyze`` wrote them."""

    out_dir: Path
    run: dict[str, Any]
    frames: pd.DataFrame
    detections: pd.DataFrame
    anomalies: pd.DataFrame
    foi: pd.DataFrame
    notes: list[str] = field(default_factory=list)

    @property
    def methods(self) -> list[str]:
        """The methods that ran (from the config), the primary first, then any others found in
        the detections."""
        configured = list(self.run.get("config", {}).get("pipeline", {}).get("methods") or [])
        if not configured:
            configured = list(default_methods())
        primary = self.primary
        if primary in configured:
            configured = [primary] + [m for m in configured if m != primary]
        found = [m for m in pd.unique(self.detections["method"].dropna()) if m not in configured]
        return configured + sorted(found)

    @property
    def primary(self) -> str | None:
        """The method the run's outputs lead with (run.json ``anomalies.primary``)."""
        return (self.run.get("anomalies") or {}).get("primary")

    @property
    def has_positions(self) -> bool:
        return _has_xy(self.frames, "x", "y")

    @property
    def coordinates(self) -> dict[str, Any]:
        return self.run.get("coordinates") or {}

    @property
    def geographic(self) -> bool:
        """True when positions can be given as WGS84 lon/lat (lat/lon nav or a declared CRS)."""
        if self.coordinates.get("geographic"):
            return True
        return _has_xy(self.anomalies, "lon", "lat") or _has_xy(self.frames, "lon", "lat")

    @property
    def source(self) -> dict[str, Any]:
        return (self.run.get("inputs") or {}).get("source") or {}

    @property
    def frame_size(self) -> tuple[int, int] | None:
        """(width, height) of the source frames in pixels, when run.json knows them."""
        w, h = self.source.get("width"), self.source.get("height")
        if w and h:
            return int(w), int(h)
        return None

    @property
    def fps(self) -> float | None:
        fps = self.source.get("fps")
        if fps:
            return float(fps)
        t = self.frames["time_s"].to_numpy(float)
        f = self.frames["frame"].to_numpy(float)
        if len(t) >= 2 and np.nanmax(t) > np.nanmin(t):
            return float((f[-1] - f[0]) / (t[-1] - t[0]))
        return None


def _has_xy(df: pd.DataFrame, xcol: str, ycol: str) -> bool:
    if xcol not in df or ycol not in df:
        return False
    x = pd.to_numeric(df[xcol], errors="coerce")
    y = pd.to_numeric(df[ycol], errors="coerce")
    return bool((x.notna() & y.notna()).any())


def _read_table(out_dir: Path, name: str, *, required: bool) -> pd.DataFrame:
    path = out_dir / name
    columns = _REQUIRED[name]
    if not path.is_file() and parquet_beside(path) is None:
        if required:
            raise InputError(f"{path} is missing: {out_dir} is not an icemap output folder "
                             f"(run `icemap analyze INPUT -o {out_dir}` first)")
        log.warning("%s is missing; the report treats it as empty", path)
        return pd.DataFrame({c: pd.Series(dtype=float) for c in columns})
    try:
        df = read_output_table(path, dtype=text_columns())
    except pd.errors.EmptyDataError:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in columns})
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise InputError(f"{path} is not a readable CSV table ({exc}): re-run "
                         f"`icemap analyze` into a fresh folder") from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise InputError(f"{path} lacks column(s) {', '.join(missing)}: it was not written by "
                         f"this icemap version; re-run `icemap analyze`")
    # inf is no measurement (a nav row divided by zero, a hand-edited table): NaN, as a gap
    floats = df.select_dtypes("float").columns
    if len(floats):
        df[floats] = df[floats].replace([np.inf, -np.inf], np.nan)
    if "static" in df:
        df["static"] = df["static"].map(
            lambda v: str(v).strip().lower() in ("true", "1", "yes"))
    return df


def read_json(path: Path, *, remedy: str, name: str | None = None) -> Any:
    """The JSON document in ``path``; an :class:`InputError` naming ``name`` (default: the path)
    and ``remedy`` when it is not valid JSON."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{name or path} is not valid JSON ({exc}): {remedy}") from None


def load_run(out_dir: str | Path, *, detections: bool = True) -> RunTables:
    """Read ``run.json`` and the four tables of an output folder (``detections=False``: all but
    the detections, which a long dive has 10^6 of, for readers that do not need them).

    Raises
    ------
    InputError
        ``out_dir`` is not a folder, or ``run.json`` / ``frames.csv`` is missing or malformed.
    """
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise InputError(f"output folder {out_dir} does not exist: give the OUT folder of "
                         f"`icemap analyze`")
    run_path = out_dir / "run.json"
    if not run_path.is_file():
        raise InputError(f"{run_path} is missing: {out_dir} is not an icemap output folder "
                         f"(run `icemap analyze INPUT -o {out_dir}` first)")
    run = read_json(run_path, remedy="re-run `icemap analyze`")
    if not isinstance(run, dict):
        raise InputError(f"{run_path} must hold a JSON object, got {type(run).__name__}")
    frames = _read_table(out_dir, "frames.csv", required=True).sort_values("frame")
    detections = _read_table(out_dir, "detections.csv", required=False) if detections else \
        pd.DataFrame({c: pd.Series(dtype=float) for c in _REQUIRED["detections.csv"]})
    anomalies = _read_table(out_dir, "anomalies.csv", required=False)
    if "method" in anomalies and "methods" not in anomalies:
        # each anomaly is one method's (per-method linking); readers of ``methods`` lists
        # (``;``-separated, from before) see that one method
        anomalies["methods"] = anomalies["method"]
    foi = _read_table(out_dir, "frames_of_interest.csv", required=False).sort_values("rank")
    return RunTables(out_dir=out_dir, run=run, frames=frames.reset_index(drop=True),
                     detections=detections.reset_index(drop=True),
                     anomalies=anomalies.reset_index(drop=True), foi=foi.reset_index(drop=True))


def lonlat(tables: RunTables, df: pd.DataFrame, *, x: str = "world_x", y: str = "world_y"
           ) -> tuple[np.ndarray, np.ndarray] | None:
    """WGS84 (lon, lat) of the rows of ``df``, or ``None`` when the run has no geographic frame.

    Uses the table's own ``lon``/``lat`` columns where filled, else converts ``x``/``y`` with the
    CRS that run.json records for the local frame.
    """
    lon, lat = _column(df, "lon"), _column(df, "lat")
    todo = ~(np.isfinite(lon) & np.isfinite(lat))
    crs = tables.coordinates.get("crs")
    if todo.any() and crs and x in df and y in df and tables.geographic:
        from pyproj import Transformer  # slow import: only for runs that need it
        from pyproj.exceptions import CRSError

        try:
            to_wgs84 = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
        except CRSError as exc:
            raise InputError(f"run.json coordinates.crs {crs!r} is not a CRS pyproj knows "
                             f"({exc})") from None
        xs, ys = _column(df, x)[todo], _column(df, y)[todo]
        ok = np.isfinite(xs) & np.isfinite(ys)
        if ok.any():
            tlon, tlat = np.full(len(xs), np.nan), np.full(len(xs), np.nan)
            tlon[ok], tlat[ok] = to_wgs84.transform(xs[ok], ys[ok])
            lon[todo], lat[todo] = tlon, tlat
    # a position outside WGS84's range (a wild nav row, a failed transform's inf) is no position
    bad = ~(np.isfinite(lon) & np.isfinite(lat) & (np.abs(lon) <= 180) & (np.abs(lat) <= 90))
    lon[bad] = lat[bad] = np.nan
    if not tables.geographic and not np.isfinite(lon).any():
        return None
    return lon, lat


def _column(df: pd.DataFrame, name: str) -> np.ndarray:
    """``df[name]`` as a writable float array (NaN where missing or not a number; all NaN
    when the column is absent). ``to_numpy`` alone can return a read-only view of the frame's
    data under pandas' copy-on-write."""
    if name not in df:
        return np.full(len(df), np.nan)
    return np.array(pd.to_numeric(df[name], errors="coerce"), dtype=float, copy=True)
