"""The tables of an output folder read back: one :class:`RunTables` and one reader of a folder
(:func:`load_run`) for the report, the evaluation, the review and the season page; each table
from its Parquet copy when that is at least as new as the CSV (faster, exact types), else the
CSV (a killed live run may have appended only CSVs)."""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from icemap.errors import InputError
from icemap.methods import default_methods
from icemap.schema import text_columns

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


_REQUIRED = {
    "frames.csv": ("frame", "time_s", "texture_pct", "nonice_pct"),
    "detections.csv": ("frame", "time_s", "method", "x0", "y0", "x1", "y1"),
    "anomalies.csv": ("anomaly_id",),
    "frames_of_interest.csv": ("rank", "frame", "time_s"),
}


@dataclass(frozen=True, eq=False)
class RunTables:
    """The tables of one run and its provenance: what ``icemap analyze`` writes
    (:func:`icemap.pipeline.outputs.write_tables`) and every reader gets back (:func:`load_run`:
    the report, the evaluation, the review and the season page)."""

    frames: pd.DataFrame
    detections: pd.DataFrame
    anomalies: pd.DataFrame
    foi: pd.DataFrame
    out_dir: Path | None = None
    run: dict[str, Any] = field(default_factory=dict)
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


#: The tables of an output folder, as :func:`load_run` names them.
TABLES = ("frames", "detections", "anomalies", "foi")


def load_run(out_dir: str | Path, *, tables: tuple[str, ...] = TABLES, run_json: bool = True
             ) -> RunTables:
    """Read ``run.json`` and the four tables of an output folder: the one reader of an output
    folder (report, evaluation, review, season page).

    ``tables``: the tables to read (``frames`` always is); the others are empty, for readers
    that do not need them (the season page leaves out the detections, which a long dive has
    10^6 of; the evaluation needs only frames and detections); ``run_json=False``: a folder without ``run.json`` is read too
    (``icemap evaluate`` scores tables written by other tools, whose provenance is unknown).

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
    if not run_path.is_file() and run_json:
        raise InputError(f"{run_path} is missing: {out_dir} is not an icemap output folder "
                         f"(run `icemap analyze INPUT -o {out_dir}` first)")
    run = read_json(run_path, remedy="re-run `icemap analyze`") if run_path.is_file() else {}
    if not isinstance(run, dict):
        raise InputError(f"{run_path} must hold a JSON object, got {type(run).__name__}")
    frames = _read_table(out_dir, "frames.csv", required=True).sort_values("frame")
    unknown = set(tables) - set(TABLES)
    if unknown:
        raise ValueError(f"tables {sorted(unknown)} are not of an output folder: {TABLES}")

    def read(name, file):
        if name in tables:
            return _read_table(out_dir, file, required=False)
        return pd.DataFrame({c: pd.Series(dtype=float) for c in _REQUIRED[file]})

    detections = read("detections", "detections.csv")
    anomalies = read("anomalies", "anomalies.csv")
    if "method" in anomalies and "methods" not in anomalies:
        # each anomaly is one method's (per-method linking); readers of ``methods`` lists
        # (``;``-separated, from before) see that one method
        anomalies["methods"] = anomalies["method"]
    foi = read("foi", "frames_of_interest.csv").sort_values("rank")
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
