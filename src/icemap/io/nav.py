"""Navigation logs: read a CSV of fixes, put it on the video's clock, interpolate it to frames.

Positions come as local x/y (metres, x east, y north), as WGS84 lat/lon, or as x/y in a declared
projected CRS (e.g. EPSG:3031). Geographic fixes are projected to a local azimuthal equidistant
frame centred on the first fix (or to the configured CRS), whose definition is reported so that
every world position can be turned back into lat/lon.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from icemap.config import NavParams
from icemap.errors import ConfigError, NavigationError
from icemap.io.navcolumns import (NAMES, Column, as_utc, clean, find_columns, listing, numeric,
                                  read_table, seconds_of)

logger = logging.getLogger(__name__)

_WGS84 = "EPSG:4326"


_TIME_SLACK_S = 1e-6


def load_nav(path, *, params: NavParams | None = None, video_start=None,
             nav_offset_s: float = 0.0, video_times=None,
             altitude_as_range: bool = False) -> Navigation:
    """Read a navigation CSV and put its fixes on the video's clock.

    Parameters
    ----------
    path : str or Path
        CSV with a time column, a position (``x``/``y`` or ``lat``/``lon``), and optionally
        range to ice (or depth and ice draft) and heading; column names from ``params``.
    params : NavParams, optional
        Column names, the CRS of x/y, the constant ice draft, ``max_gap_s`` (default: icemap's).
    video_start : datetime or str, optional
        UTC time of the video's first frame (``--video-start``, else the file's
        ``creation_time``). Needed when the nav times are ISO timestamps.
    nav_offset_s : float
        Seconds added to every nav time (``--nav-offset``): a fix stamped ``t`` describes the
        frame at video time ``t + nav_offset_s``.
    video_times : array of float, optional
        The frames' ``time_s``; when given, a log that does not overlap them is an error.
    altitude_as_range : bool
        A downward camera (``camera.model = "down"``): the log's altitude above the sea floor
        is the camera's range, where the log has no range column.

    Returns
    -------
    Navigation

    Examples
    --------
    >>> nav = load_nav("dive_nav.csv", video_start="2024-11-02T10:00:00Z")  # doctest: +SKIP
    >>> nav.at([0.0, 0.5, 1.0])                                             # doctest: +SKIP
    """
    params = NavParams() if params is None else params
    if not isinstance(params, NavParams):
        raise NavigationError(f"params must be a NavParams, got {type(params).__name__}")
    try:
        nav_offset_s = float(nav_offset_s)
    except (TypeError, ValueError):
        raise NavigationError(f"--nav-offset must be a number of seconds, got {nav_offset_s!r}"
                              ) from None
    if not np.isfinite(nav_offset_s):
        raise NavigationError(f"--nav-offset must be finite, got {nav_offset_s!r}")
    path = Path(path)
    table = read_table(path)
    nav = Navigation._from_table(path, table, params=params, video_start=as_utc(video_start),
                                 nav_offset_s=nav_offset_s,
                                 altitude_as_range=altitude_as_range)
    if video_times is not None:
        nav.check_overlap(video_times)
    return nav


class Navigation:
    """Fixes of one navigation log on the video's clock, interpolated to any frame time.

    Attributes
    ----------
    path : Path
    time_s : (N,) float array
        Video time of each fix, s, increasing.
    x, y : (N,) float arrays
        Position in the run's metric frame, m (local, or the declared projected CRS).
    range_m, heading_deg : (N,) float arrays
        Range camera-to-ice, m, and heading, degrees clockwise from north (NaN when unknown).
    video_start : datetime or None
        UTC of video time 0, when known.
    table : DataFrame
        The cleaned log with every original column, plus ``time_s``.
    """

    def __init__(self, *, path, time_s, x, y, range_m, heading_deg, table, coordinates,
                 video_start, nav_offset_s, stats, columns, time_kind, max_gap_s=None):
        self.path = Path(path)
        self.time_s = time_s
        self.x, self.y = x, y
        self.range_m, self.heading_deg = range_m, heading_deg
        self.table = table
        self.video_start = video_start
        self.nav_offset_s = nav_offset_s
        self.max_gap_s = max_gap_s
        self._coordinates = coordinates
        self._stats = stats
        self._columns = columns
        self._time_kind = time_kind
        self._transformers: dict = {}
        self._digest = None
        self.source_info: dict = {}  # where the fixes come from, when not a CSV (a bag topic)

    # ------------------------------------------------------------------ building
    @classmethod
    def _from_table(cls, path: Path, raw: pd.DataFrame, *, params: NavParams, video_start,
                    nav_offset_s: float, altitude_as_range: bool = False) -> Navigation:
        if raw.empty:
            raise NavigationError(f"nav {path} has a header ({listing(raw.columns)}) but no "
                                  f"rows: give a log with one row per fix")
        cols = find_columns(raw.columns, params, path)
        table = raw.copy()
        date = table[cols["date"].name] if "date" in cols else None
        seconds, kind = seconds_of(table[cols["time"].name], cols["time"], path, video_start,
                                   date=date, timezone=params.timezone)
        table["time_s"] = seconds + nav_offset_s
        numbers = {role: col.values(table[col.name]) for role, col in cols.items()
                   if role not in ("time", "date")}
        table, numbers, stats = clean(table, numbers, path)
        coordinates, x, y = _positions(numbers, params, path)
        return cls(path=path, time_s=table["time_s"].to_numpy(float), x=x, y=y,
                   range_m=_range(numbers, params, path, altitude_as_range),
                   heading_deg=_heading(numbers, cols.get("heading"), path), table=table,
                   coordinates=coordinates, video_start=video_start,
                   nav_offset_s=nav_offset_s, stats=stats,
                   columns={role: col.name for role, col in cols.items()
                            if role != "altitude" or (altitude_as_range and "range" not in cols)},
                   time_kind=kind, max_gap_s=params.max_gap_s)

    @classmethod
    def from_fixes(cls, path, table: pd.DataFrame, *, params: NavParams | None = None,
                   video_start=None, nav_offset_s: float = 0.0, digest: str | None = None,
                   source_info: dict | None = None) -> Navigation:
        """Fixes that come from another kind of file than a CSV (a ROS bag's topic, the EXIF
        tags of images), already in a table with the default column names; of ``params`` only
        the CRS, ice draft and gap limit apply. ``digest`` identifies the file for resume."""
        params = NavParams() if params is None else params
        defaults = NavParams(crs=params.crs, ice_draft_m=params.ice_draft_m,
                             max_gap_s=params.max_gap_s)
        nav = cls._from_table(Path(path), table, params=defaults,
                              video_start=as_utc(video_start), nav_offset_s=float(nav_offset_s))
        nav._digest = digest
        nav.source_info = dict(source_info or {})
        return nav

    # ------------------------------------------------------------------ queries
    @property
    def geographic(self) -> bool:
        """True when positions can be turned into lat/lon (lat/lon nav or a declared CRS)."""
        return bool(self._coordinates["geographic"])

    @property
    def coordinates(self) -> dict:
        """The metric frame: ``{"frame", "crs", "geographic", "origin"}`` (see ``describe``)."""
        return dict(self._coordinates)

    @property
    def time_range(self) -> tuple[float, float]:
        """First and last fix, video time, s."""
        return float(self.time_s[0]), float(self.time_s[-1])

    def at(self, times_s, *, extra: bool | Sequence[str] = False) -> pd.DataFrame:
        """The vehicle's state at each video time, interpolated between fixes.

        Linear in x, y and range; heading along the shorter arc. Times outside the log (or
        farther than ``nav.max_gap_s`` from every fix) get NaN.

        Parameters
        ----------
        times_s : array of float
            Video times, s.
        extra : bool or list of str
            Also interpolate the log's other numeric columns (all of them with True).

        Returns
        -------
        DataFrame
            One row per time: ``x``, ``y``, ``range_m``, ``heading_deg``; ``lat``, ``lon``
            when geographic; ``utc`` (UTC datetimes) when the video's start is known.
        """
        t = np.asarray(times_s, dtype=float).reshape(-1)
        inside = self.has_position(t)
        out = {
            "x": _interp(t, self.time_s, self.x, inside),
            "y": _interp(t, self.time_s, self.y, inside),
            "range_m": _interp(t, self.time_s, self.range_m, inside),
            "heading_deg": _interp_angle(t, self.time_s, self.heading_deg, inside),
        }
        if self.geographic:
            out["lat"], out["lon"] = self.to_latlon(out["x"], out["y"])
        frame = pd.DataFrame(out)
        if self.video_start is not None:
            frame["utc"] = pd.Timestamp(self.video_start) + pd.to_timedelta(t, unit="s")
        for name in self._extra_columns(extra):
            frame[name] = _interp(t, self.time_s, numeric(self.table[name]), inside)
        return frame

    def has_position(self, times_s) -> np.ndarray:
        """True for each video time that lies within the log (and ``max_gap_s`` of a fix)."""
        t = np.asarray(times_s, dtype=float).reshape(-1)
        ts = self.time_s
        # Frame times come from pts x time_base and carry rounding (29.900000000000002): a
        # microsecond of slack keeps the last frame of a log that ends on it.
        inside = np.isfinite(t) & (t >= ts[0] - _TIME_SLACK_S) & (t <= ts[-1] + _TIME_SLACK_S)
        if self.max_gap_s is not None and len(t):
            i = np.searchsorted(ts, t)  # ts[i - 1] < t <= ts[i]
            before = np.abs(t - ts[np.clip(i - 1, 0, len(ts) - 1)])
            after = np.abs(ts[np.clip(i, 0, len(ts) - 1)] - t)
            inside &= np.minimum(before, after) <= self.max_gap_s
        return inside

    def check_overlap(self, times_s) -> int:
        """Raise NavigationError when no frame time lies in the log; else return how many don't."""
        t = np.asarray(times_s, dtype=float).reshape(-1)
        t = t[np.isfinite(t)]
        if not len(t):
            return 0
        inside = self.has_position(t)
        if not inside.any():
            a, b = self.time_range
            nav_txt = f"video time {a:.3f} to {b:.3f} s"
            vid_txt = f"{t.min():.3f} to {t.max():.3f} s"
            if self.video_start is not None:
                nav_txt += f" ({self._utc(a)} to {self._utc(b)})"
                vid_txt += f" ({self._utc(t.min())} to {self._utc(t.max())})"
            raise NavigationError(
                f"navigation {self.path.name} covers {nav_txt} but the frames span {vid_txt}: "
                f"they do not overlap; check --nav-offset, --video-start or the nav's time column")
        outside = int(np.count_nonzero(~inside))
        if outside:
            logger.warning("%d of %d frames lie outside the navigation (or too far from a fix) "
                           "and get no position", outside, len(t))
        return outside

    def to_latlon(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """WGS84 latitude and longitude, degrees, of positions in the run's metric frame."""
        if not self.geographic:
            raise NavigationError(
                "positions are local x/y without a CRS, so lat/lon are unknown: give lat/lon "
                "in the nav or declare the CRS of x/y with nav.crs")
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        lon, lat = self._transformer("inverse").transform(x, y)
        return np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)

    def from_latlon(self, lat, lon) -> tuple[np.ndarray, np.ndarray]:
        """Positions in the run's metric frame of WGS84 latitudes and longitudes."""
        if not self.geographic:
            raise NavigationError("the run's frame is local x/y without a CRS: lat/lon cannot "
                                  "be placed in it; declare the CRS of x/y with nav.crs")
        x, y = self._transformer("forward").transform(np.asarray(lon, float),
                                                      np.asarray(lat, float))
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def describe(self, *, hash: bool = True) -> dict:
        """Provenance for ``run.json``: file, rows used and dropped, time range, coordinates."""
        from icemap.io.sources import sha256_file

        if hash and self._digest is None:
            self._digest = sha256_file(self.path)
        files = [self.path] if self.path.is_file() else list(self.path.rglob("*"))
        a, b = self.time_range
        time = {"kind": self._time_kind, "start_s": a, "end_s": b,
                "nav_offset_s": self.nav_offset_s,
                "video_start_utc": None if self.video_start is None
                else self.video_start.isoformat()}
        if self.video_start is not None:
            time.update(start_utc=self._utc(a), end_utc=self._utc(b))
        return {"path": str(self.path), **self.source_info,
                "size_bytes": sum(f.stat().st_size for f in files if f.is_file()),
                "sha256": self._digest if hash else None, **self._stats,
                "columns": dict(self._columns), "time": time,
                "max_gap_s": self.max_gap_s, "coordinates": self.coordinates}

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_transformers"] = {}
        return state

    def __repr__(self):
        a, b = self.time_range
        return (f"<Navigation {self.path.name}: {len(self.time_s)} fixes, {a:.3f}..{b:.3f} s, "
                f"{self._coordinates['frame']} frame>")

    # ------------------------------------------------------------------ helpers
    def _utc(self, seconds: float) -> str:
        stamp = pd.Timestamp(self.video_start) + pd.to_timedelta(seconds, unit="s")
        return stamp.strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"

    def _transformer(self, direction: str):
        if direction not in self._transformers:
            from pyproj import Transformer

            crs = self._coordinates["crs"]
            if direction == "inverse":
                self._transformers[direction] = Transformer.from_crs(crs, _WGS84, always_xy=True)
            else:
                self._transformers[direction] = Transformer.from_crs(_WGS84, crs, always_xy=True)
        return self._transformers[direction]

    def _extra_columns(self, extra) -> list[str]:
        if extra is False or extra is None:
            return []
        used = set(self._columns.values()) | {"time_s"}
        numeric_columns = [c for c in self.table.columns
                           if c not in used and numeric(self.table[c]).size
                           and np.isfinite(numeric(self.table[c])).any()]
        if extra is True:
            return numeric_columns
        missing = [c for c in extra if c not in self.table.columns]
        if missing:
            raise NavigationError(f"nav {self.path.name} has no column {missing[0]!r}: it has "
                                  f"{listing(self.table.columns)}")
        return list(extra)


# ---------------------------------------------------------------------------- positions
def _positions(numbers: dict, params: NavParams, path: Path):
    """``(coordinates, x, y)`` in the run's metric frame."""
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    mode = "xy" if "x" in numbers else "latlon"
    crs = None
    if params.crs is not None:
        try:
            crs = CRS.from_user_input(params.crs)
        except CRSError:
            raise ConfigError(f"nav.crs = {params.crs!r} is not a known coordinate reference "
                              f"system: give e.g. 'EPSG:3031'") from None
    if mode == "xy" and crs is not None and crs.is_geographic:
        # x/y declared in degrees: they are longitude and latitude
        mode, numbers = "latlon", {**numbers, "lon": numbers["x"], "lat": numbers["y"]}
        crs = None
    if mode == "xy" and crs is None:
        return ({"frame": "local", "crs": None, "geographic": False, "origin": None},
                numbers["x"], numbers["y"])
    if crs is not None:
        unit = crs.axis_info[0].unit_name if crs.axis_info else ""
        if unit not in ("metre", "meter"):
            raise ConfigError(f"nav.crs = {params.crs!r} has units {unit or 'unknown'}: use a "
                              f"projected CRS in metres (e.g. EPSG:3031)")
    if mode == "xy":
        return ({"frame": "projected", "crs": params.crs, "geographic": True, "origin": None},
                numbers["x"], numbers["y"])
    lat, lon = numbers["lat"], numbers["lon"]
    if np.abs(lat).max() > 90 or np.abs(lon).max() > 360:
        raise NavigationError(f"nav {path}: latitudes must lie within +-90 and longitudes within "
                              f"+-180 degrees: check that lat and lon are not swapped or in "
                              f"another unit")
    from pyproj import Transformer

    if crs is not None:
        coords = {"frame": "projected", "crs": params.crs, "geographic": True, "origin": None}
        target = crs
    else:
        lon0 = float(lon[0])
        if not -180.0 <= lon0 <= 180.0:  # wrap only when needed: the modulo adds float noise
            lon0 = ((lon0 + 180.0) % 360.0) - 180.0
        lat0 = float(lat[0])
        target = (f"+proj=aeqd +lat_0={lat0!r} +lon_0={lon0!r} +x_0=0 +y_0=0 +datum=WGS84 "
                  f"+units=m +no_defs +type=crs")
        coords = {"frame": "local", "crs": target, "geographic": True,
                  "origin": {"lat": lat0, "lon": lon0}}
    x, y = Transformer.from_crs(_WGS84, target, always_xy=True).transform(lon, lat)
    return coords, np.asarray(x, dtype=float), np.asarray(y, dtype=float)


def _range(numbers: dict, params: NavParams, path: Path, altitude_as_range: bool = False
           ) -> np.ndarray:
    n = len(next(iter(numbers.values())))
    if "range" in numbers:
        rng = numbers["range"].copy()
    elif altitude_as_range and "altitude" in numbers:
        rng = numbers["altitude"].copy()
        logger.info("nav %s: range to the floor = altitude (downward camera)", path.name)
    elif "depth" in numbers and ("draft" in numbers or params.ice_draft_m is not None):
        draft = numbers.get("draft", params.ice_draft_m)
        rng = numbers["depth"] - draft
        logger.info("nav %s: range to ice = depth - ice draft", path.name)
    elif altitude_as_range:
        logger.warning("nav %s has no altitude column (altitude, alt, distance_to_ground) "
                       "for the downward camera's range: it comes from camera.default_range_m, "
                       "if set", path.name)
        return np.full(n, np.nan)
    else:
        logger.info("nav %s has no range column ('%s') nor depth and ice draft: the range comes "
                    "from camera.default_range_m, if set", path.name, params.range)
        return np.full(n, np.nan)
    bad = np.isfinite(rng) & (rng <= 0)
    if bad.any():
        logger.warning("nav %s: %d range value(s) <= 0 m ignored", path.name,
                       int(np.count_nonzero(bad)))
        rng[bad] = np.nan
    return rng


def _heading(numbers: dict, column: Column | None, path: Path) -> np.ndarray:
    """Headings, degrees clockwise from north in [0, 360); NaN without a heading column."""
    heading = numbers.get("heading")
    if heading is None or not np.isfinite(heading).any():
        logger.warning("nav %s has no heading (nav.heading: %s): detections are placed at "
                       "the vehicle's position and footprints drawn unoriented", path.name,
                       ", ".join(dict.fromkeys([NavParams.heading, *NAMES["heading"]])))
        return np.full(len(next(iter(numbers.values()))), np.nan)
    finite = heading[np.isfinite(heading)]
    if column.unit is None and len(finite) > 2 and np.abs(finite).max() <= 2 * np.pi + 1e-9 \
            and np.ptp(finite) > 0:
        logger.warning("nav %s: all headings lie within +-6.3: icemap reads degrees, not "
                       "radians (name the column heading_rad if they are radians)", path.name)
    return np.mod(heading, 360.0)


# ---------------------------------------------------------------------------- interpolation
def _interp(t: np.ndarray, ts: np.ndarray, values: np.ndarray, inside: np.ndarray) -> np.ndarray:
    out = np.full(t.shape, np.nan)
    ok = np.isfinite(values)
    if ok.any() and inside.any():
        out[inside] = np.interp(t[inside], ts[ok], values[ok])
    return out


def _interp_angle(t, ts, degrees, inside) -> np.ndarray:
    """Interpolate headings along the shorter arc between fixes (350 -> 10 passes 0)."""
    out = np.full(t.shape, np.nan)
    ok = np.isfinite(degrees)
    if ok.any() and inside.any():
        unwrapped = np.unwrap(degrees[ok], period=360.0)
        out[inside] = np.mod(np.interp(t[inside], ts[ok], unwrapped), 360.0)
    return out
