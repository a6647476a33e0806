"""A navigation CSV read and its columns recognised: which column holds time, position, range,
heading, depth or draft, in which unit; times put on the video's clock; unusable rows dropped.

:class:`~icemap.io.nav.Navigation` builds on these; other sources of fixes (ROS bags, EXIF
tags) hand it a table with these column names.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

from icemap.config import NavParams
from icemap.errors import NavigationError

__all__ = ["NAMES", "Column", "as_utc", "clean", "find_columns", "listing", "numeric",
           "read_table", "seconds_of"]

logger = logging.getLogger(__name__)


# ---------------------------------------------------------------------------- reading
def read_table(path: Path) -> pd.DataFrame:
    if not path.exists():
        raise NavigationError(f"nav file {path} does not exist: check the --nav path")
    if path.is_dir() or path.stat().st_size == 0:
        raise NavigationError(f"nav file {path} is empty or not a file: give a CSV of fixes")
    try:
        table = pd.read_csv(path, skipinitialspace=True)
        if table.shape[1] == 1:
            header = str(table.columns[0])
            for sep in (";", "\t"):
                if sep in header:
                    table = pd.read_csv(path, sep=sep, skipinitialspace=True)
                    break
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise NavigationError(f"nav file {path} is not a readable CSV ({reason}): give a "
                              f"comma-separated table with a header row") from None
    table.columns = [str(c).strip() for c in table.columns]
    return table


def listing(columns) -> str:
    cols = [str(c) for c in columns]
    return ", ".join(cols) if cols else "(no columns)"


def numeric(series: pd.Series) -> np.ndarray:
    return pd.to_numeric(series, errors="coerce").to_numpy(dtype=float, na_value=np.nan)


# ---------------------------------------------------------------------------- columns
# Names recognised for each role without a config, in precedence order: when several columns
# fit one role, the config's default name comes first, then this order (a warning names them).
# A unit may follow a name (time_ms, heading_rad, range_m); without one, degrees, metres and
# seconds. BIIGLE metadata CSVs (taken_at, lng, lat, yaw) fit as they are; `altitude` (and
# BIIGLE's distance_to_ground) is height above the sea floor on most vehicles, not a range to
# the ice, so it is never taken as one.
NAMES = {
    "time": ("time", "timestamp", "datetime", "utc", "taken_at"),
    "lat": ("lat", "latitude"),
    "lon": ("lon", "lng", "long", "longitude"),
    "x": ("x", "easting"),
    "y": ("y", "northing"),
    "heading": ("heading", "yaw", "hdg"),
    "range": ("range", "distance_to_ice", "ice_range"),
    "depth": ("depth",),
    "draft": ("ice_draft", "draft"),
    "altitude": ("altitude", "alt", "distance_to_ground"),
    "date": ("date",),
}
_SECONDS = {None: 1.0, "s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_DEGREES = {None: 1.0, "deg": 1.0, "rad": 180.0 / np.pi}
_METRES = {None: 1.0, "m": 1.0}
_UNITS = {"time": _SECONDS, "lat": _DEGREES, "lon": _DEGREES, "heading": _DEGREES,
          "x": _METRES, "y": _METRES, "range": _METRES, "depth": _METRES, "draft": _METRES,
          "altitude": _METRES, "date": {None: 1.0}}


@dataclass(frozen=True)
class Column:
    """A log column taken for one role, with the unit its name gives (None: the default)."""

    role: str
    name: str
    unit: str | None = None

    def values(self, series: pd.Series) -> np.ndarray:
        """The column's numbers in degrees, metres or seconds."""
        return numeric(series) * _UNITS[self.role][self.unit]


def _normalised(name: str) -> str:
    """``'Heading (deg)'`` -> ``'heading_deg'``: lower case, runs of other characters -> ``_``."""
    return re.sub(r"[^0-9a-z]+", "_", str(name).lower()).strip("_")


def _split_unit(name: str, role: str) -> tuple[str, str | None]:
    """``('heading', 'rad')`` for ``heading_rad``; the name itself when no unit of ``role``."""
    base, _, unit = _normalised(name).rpartition("_")
    if base and unit in _UNITS[role]:
        return base, unit
    return _normalised(name), None


def _candidates(found: Sequence[str], role: str, wanted: str) -> list[Column]:
    """Columns that fit ``role``, best first; only ``wanted`` itself when it is not the default."""
    default = getattr(NavParams, role, None)
    if wanted != default:  # named in the config: that column or none
        exact = [c for c in found if c == wanted] or [
            c for c in found if c.lower() == wanted.lower()]
        return [Column(role, c, _split_unit(c, role)[1]) for c in exact[:1]]
    ranked = []
    for c in found:
        base, unit = _split_unit(c, role)
        if base in NAMES[role]:
            ranked.append(((_normalised(c) != _normalised(default), NAMES[role].index(base),
                            unit is not None), Column(role, c, unit)))
    return [col for _, col in sorted(ranked, key=lambda r: r[0])]


def find_columns(found: Sequence[str], params: NavParams, path: Path) -> dict[str, Column]:
    """The column of each role present in the log; every missing required one at once."""
    found = [str(c) for c in found]
    options = {role: _candidates(found, role, getattr(params, role, None)) for role in NAMES}
    for role, cands in options.items():
        if len(cands) > 1:
            logger.warning("nav %s: columns %s all fit nav.%s: '%s' is used (name another "
                           "with nav.%s in the config)", path.name,
                           ", ".join(f"'{c.name}'" for c in cands), role, cands[0].name, role)
    has = {role for role, cands in options.items() if cands}
    if {"x", "y"} <= has and (params.crs is not None or not {"lat", "lon"} <= has):
        position = ("x", "y")
    elif {"lat", "lon"} <= has:
        position = ("lat", "lon")
    else:
        position = ()
    missing = [] if "time" in has else [f"a time column: {_expected('time', params)}"]
    if not position:
        missing.append(f"a position: {_expected('lat', params)} with {_expected('lon', params)}"
                       f", or {_expected('x', params)} with {_expected('y', params)}")
    if missing:
        raise NavigationError(
            f"nav {path} lacks {' and '.join(missing)}; it has {listing(found)}: name them "
            f"with nav.time, nav.lat/nav.lon or nav.x/nav.y in the config")
    roles = ("time", *position, "range", "heading", "depth", "draft", "altitude", "date")
    cols = {role: options[role][0] for role in roles if options[role]}
    if "range" not in cols and "altitude" in cols:
        logger.info("nav %s: '%s' is height above the sea floor: the range of a downward "
                    "camera (camera.model = 'down'), never the range to the ice", path.name,
                    cols["altitude"].name)
    return cols


def _expected(role: str, params: NavParams) -> str:
    """``"time (time, timestamp, ...)"``: what a role's column may be called."""
    wanted = getattr(params, role)
    if wanted != getattr(NavParams, role):
        return f"{role} (nav.{role} = '{wanted}')"
    extra = ("time_s",) if role == "time" else ()
    names = list(dict.fromkeys([wanted, *NAMES[role], *extra]))
    return f"{role} ({', '.join(names)})"


# ---------------------------------------------------------------------------- times
# Numbers this large are not seconds on the video's clock but Unix epoch times (UTC): seconds
# above 1e9 (2001-09-09 onwards), milliseconds above 1e12, nanoseconds above 1e17.
_EPOCH = (("ns", 1e17), ("ms", 1e12), ("s", 1e9))


def seconds_of(series: pd.Series, column: Column, path: Path, video_start, *,
               date: pd.Series | None = None, timezone: str | None = None):
    """Each fix's video time, s, and the kind of times the log holds.

    Numbers are seconds on the video's clock (in the unit the column's name gives), or Unix
    epoch times; text is ISO 8601, or times of day (``11:32:30``) joined with a ``date``
    column, or - without one - on the video's date, rolling over midnight where the time of
    day steps back by more than 12 h. Text without an offset is in ``timezone`` (IANA name or
    ``+HH:MM``; UTC when None). Absolute times are put on the video's clock with its start.
    """
    tz = _zone(timezone, path)
    if _times_of_day(series):
        if date is not None:
            joined = date.astype("string").str.strip() + "T" + series.astype("string").str.strip()
            stamps, kind = _iso_stamps(joined, path, f"{date.name} + {series.name}", tz), "iso"
        else:
            stamps, kind = _time_of_day_stamps(series, path, video_start, tz), "time_of_day"
        return _on_video_clock(stamps, kind, path, video_start), kind
    numbers = pd.to_numeric(series, errors="coerce")
    present = int((series.notna() & (series.astype(str).str.strip() != "")).sum())
    if numbers.notna().sum() and numbers.notna().sum() >= 0.5 * present:
        values = numbers.to_numpy(dtype=float, na_value=np.nan)
        unit = _epoch_unit(values, column.unit)
        if unit is None:
            return values * _SECONDS[column.unit], "seconds"
        stamps, kind = pd.to_datetime(numbers, unit=unit, utc=True), f"epoch_{unit}"
    else:
        stamps, kind = _iso_stamps(series, path, column.name, tz), "iso"
    return _on_video_clock(stamps, kind, path, video_start), kind


def _on_video_clock(stamps: pd.Series, kind: str, path: Path, video_start) -> np.ndarray:
    if video_start is None:
        raise NavigationError(
            f"nav {path} has absolute times ({_KIND_TEXT[kind]}, {_span(stamps)}) but the "
            f"video's start time is unknown: pass --video-start with the UTC time of the "
            f"video's first frame")
    return (stamps - pd.Timestamp(video_start)).dt.total_seconds().to_numpy(float)


_TIME_OF_DAY = r"^\d{1,2}:\d{2}(?::\d{2}(?:[.,]\d+)?)?$"
_OFFSET = r"(?:Z|[+-]\d{2}(?::?\d{2})?)$"


def _times_of_day(series: pd.Series) -> bool:
    """True when every time is a bare time of day (``11:32:30``, ``9:05:00.25``)."""
    text = series.dropna().astype(str).str.strip()
    text = text[text != ""]
    return bool(len(text)) and bool(text.str.match(_TIME_OF_DAY).all())


def _zone(timezone: str | None, path: Path):
    """A tzinfo for ``nav.timezone`` (None: UTC)."""
    from datetime import timedelta
    from datetime import timezone as fixed
    from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

    if timezone is None or str(timezone).strip().upper() in ("", "UTC", "Z"):
        return UTC
    text = str(timezone).strip()
    m = re.fullmatch(r"(?:UTC)?([+-])(\d{1,2}):?(\d{2})?", text)
    if m:
        minutes = int(m.group(2)) * 60 + int(m.group(3) or 0)
        return fixed(timedelta(minutes=minutes if m.group(1) == "+" else -minutes))
    try:
        return ZoneInfo(text)
    except (ZoneInfoNotFoundError, ValueError):
        raise NavigationError(f"nav time zone {text!r} (nav.timezone / --nav-timezone) is not a "
                              f"time zone: give an IANA name such as 'America/Los_Angeles' or "
                              f"an offset such as '-07:00'") from None


def _localised(naive: pd.Series, tz) -> pd.Series:
    """Naive stamps read in ``tz``, as UTC (a time that does not exist or is ambiguous in a
    daylight-saving change is NaT and its row dropped, with the other unreadable ones)."""
    if tz is UTC:
        return naive.dt.tz_localize(UTC)
    return naive.dt.tz_localize(tz, ambiguous="NaT", nonexistent="NaT").dt.tz_convert(UTC)


def _time_of_day_stamps(series: pd.Series, path: Path, video_start, tz) -> pd.Series:
    """Times of day on the video's date (in ``tz``), a day added at each step back over
    midnight."""
    if video_start is None:
        raise NavigationError(
            f"nav {path} has times of day only ({series.name}, e.g. "
            f"{next(str(v) for v in series if pd.notna(v))!r}) and no date column: pass "
            f"--video-start with the UTC time of the video's first frame (its date places "
            f"them), or add a date column")
    sod = pd.to_timedelta(series.astype("string").str.strip().str.replace(",", "."),
                          errors="coerce")
    s = sod.dt.total_seconds().to_numpy(float)
    ok = np.isfinite(s)
    steps = np.zeros(len(s))
    if ok.sum() > 1:
        back = np.diff(s[ok]) < -12 * 3600  # 23:59:59 -> 00:00:01
        steps[np.flatnonzero(ok)[1:]] = np.cumsum(back)
    start = pd.Timestamp(video_start).tz_convert(tz)
    midnight = pd.Timestamp(start.date())
    first = float(s[ok][0]) if ok.any() else 0.0

    def distance(days: int) -> float:
        t = (midnight + pd.Timedelta(days=days, seconds=first)).tz_localize(
            tz, ambiguous="NaT", nonexistent="NaT")
        return np.inf if pd.isna(t) else abs((t - start).total_seconds())

    # the day that puts the first fix nearest the video's start
    offset_days = min((-1, 0, 1), key=distance)
    naive = pd.Series(midnight + pd.to_timedelta(offset_days + steps, unit="D")
                      + pd.to_timedelta(s, unit="s"), index=series.index)
    return _localised(naive, tz)


_KIND_TEXT = {"iso": "ISO 8601", "epoch_s": "Unix epoch seconds", "time_of_day": "times of day",
              "epoch_ms": "Unix epoch milliseconds", "epoch_ns": "Unix epoch nanoseconds"}


def _epoch_unit(values: np.ndarray, unit: str | None) -> str | None:
    """The epoch unit of numeric times (``'s'``, ``'ms'``, ``'ns'``), or None for seconds."""
    finite = np.abs(values[np.isfinite(values)])
    if not len(finite):
        return None
    typical = float(np.median(finite))
    if unit is not None:
        return unit if typical * _SECONDS[unit] > 1e9 else None
    return next((u for u, above in _EPOCH if typical > above), None)


def _iso_stamps(series: pd.Series, path: Path, column: str, tz=UTC) -> pd.Series:
    """ISO 8601 text as UTC: with an offset as it says, without one in ``tz``."""
    text = series.astype("string").str.strip()
    has_offset = text.str.contains(_OFFSET, regex=True).fillna(False).astype(bool)
    stamps = pd.Series(pd.NaT, index=series.index, dtype="datetime64[ns, UTC]")
    for part, naive in ((has_offset, False), (~has_offset, True)):
        if not part.any():
            continue
        try:
            got = pd.to_datetime(text[part], utc=not naive, format="ISO8601", errors="coerce")
        except (ValueError, TypeError):
            continue
        if naive:
            got = _localised(got, tz)
        stamps[part] = got
    if int(stamps.notna().sum()) == 0:
        example = next((str(v) for v in series if pd.notna(v)), "")
        raise NavigationError(
            f"nav {path}: column {column} holds neither seconds nor ISO 8601 times (e.g. "
            f"{example!r}): give seconds since the video start, Unix epoch times or times "
            f"like 2024-11-02T10:00:00Z")
    return stamps


def _span(stamps: pd.Series) -> str:
    ok = stamps.dropna()
    fmt = "%Y-%m-%dT%H:%M:%S.%f"
    return f"{ok.min().strftime(fmt)[:-3]}Z to {ok.max().strftime(fmt)[:-3]}Z"


# ---------------------------------------------------------------------------- cleaning
def clean(table: pd.DataFrame, numbers: dict, path: Path):
    """Drop rows without time or position, sort by time, drop repeated times (warning each)."""
    n_rows = len(table)
    position = ("x", "y") if "x" in numbers else ("lat", "lon")
    keep = np.isfinite(table["time_s"].to_numpy(float))
    for role in position:
        keep &= np.isfinite(numbers[role])
    nan_rows = int(n_rows - keep.sum())
    if nan_rows:
        logger.warning("nav %s: %d row(s) with a missing or unreadable time or position "
                       "dropped", path.name, nan_rows)
    t = table["time_s"].to_numpy(float)[keep]
    unordered = int(np.count_nonzero(np.diff(t) < 0))
    if unordered:
        logger.warning("nav %s: times are not in order (%d step(s) back): rows sorted by "
                       "time", path.name, unordered)
    rows = np.flatnonzero(keep)[np.argsort(t, kind="stable")]
    t = table["time_s"].to_numpy(float)[rows]
    first = np.r_[True, np.diff(t) > 0] if len(t) else np.ones(0, bool)
    duplicate_rows = int(np.count_nonzero(~first))
    if duplicate_rows:
        logger.warning("nav %s: %d row(s) repeat an earlier time: the first of each is kept",
                       path.name, duplicate_rows)
    rows = rows[first]
    if len(rows) == 0:
        raise NavigationError(f"nav {path} has no usable row (time and position): check its "
                              f"columns {listing(table.columns[:-1])}")
    if len(rows) == 1:
        logger.warning("nav %s has a single usable fix: only frames at its time get a "
                       "position", path.name)
    stats = {"rows": n_rows, "rows_used": len(rows), "dropped_rows": nan_rows + duplicate_rows,
             "nan_rows": nan_rows, "duplicate_rows": duplicate_rows,
             "unordered_rows": unordered}
    return (table.iloc[rows].reset_index(drop=True), {k: v[rows] for k, v in numbers.items()},
            stats)


def as_utc(value) -> datetime | None:
    if value is None:
        return None
    if isinstance(value, str):
        try:
            value = pd.Timestamp(value.strip())
        except ValueError:
            raise NavigationError(f"--video-start {value!r} is not an ISO 8601 time: give e.g. "
                                  f"2024-11-02T10:00:00Z") from None
    if isinstance(value, pd.Timestamp):
        value = value.to_pydatetime()
    if not isinstance(value, datetime):
        raise NavigationError(f"video start must be a datetime or ISO 8601 text, got {value!r}")
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)
