"""A season: one page over the dives of a batch folder (``icemap analyze a.mp4 b.mp4 -o SEASON``).

:func:`build_season` writes ``SEASON/season.html``: one row per dive (date, duration, frames,
unique anomalies of its primary method, frames of interest, median texture and colour, the
thumbnail of its best frame of interest, a link to its report), every track on one map
(``season_assets/tracks.png``; ``season.geojson`` too when the positions are geographic) and the
season's best frames of interest across dives.  Each dive's row is kept in
``SEASON/.season/<dive>.json`` with the sizes and times of the files it was made from, so a
re-run after one more dive reads only that dive (and any whose tables changed).
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from icemap.errors import InputError, OutputError
from icemap.io.atomic import write_text
from icemap.io.tables import RunTables, load_run, lonlat

log = logging.getLogger(__name__)

SEASON_PAGE = "season.html"
SEASON_GEOJSON = "season.geojson"
CACHE = ".season"
ASSETS = "season_assets"
#: Points of a dive's track kept for the season's map and GeoJSON (evenly thinned).
TRACK_POINTS = 2000
#: Frames of interest the season page shows across its dives, best score first.
TOP_FOI = 24
#: Rows a dive's row is made from: its record changes when one of them does.
_STAMPED = ("run.json", "frames.csv", "frames.parquet", "anomalies.csv", "anomalies.parquet",
            "frames_of_interest.csv", "frames_of_interest.parquet", "report.html")


def dive_folders(folder: str | Path) -> list[Path]:
    """The dives of a batch folder: its sub-folders that hold a ``run.json``, by name."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.is_dir() and (p / "run.json").is_file())


def is_season(folder: str | Path) -> bool:
    """A batch folder (dives in sub-folders), not one run's output folder."""
    folder = Path(folder)
    return not (folder / "run.json").is_file() and bool(dive_folders(folder))


def _stamp(dive: Path) -> list:
    out = []
    for name in _STAMPED:
        p = dive / name
        if p.is_file():
            st = p.stat()
            out.append([name, st.st_size, st.st_mtime_ns])
    return out


def _date(tables: RunTables) -> str | None:
    """When the dive started: the video's start time, the source's creation time, or the first
    UTC in frames.csv; ``None`` when nothing says."""
    run = tables.run
    for v in ((run.get("time") or {}).get("video_start_utc"),
              tables.source.get("creation_time"), tables.source.get("start_time")):
        if v:
            return str(v)
    f = tables.frames
    if "utc" in f and f["utc"].notna().any():
        return str(f["utc"].dropna().iloc[0])
    return None


def _median(f: pd.DataFrame, column: str) -> float | None:
    if column not in f:
        return None
    v = pd.to_numeric(f[column], errors="coerce").median()
    return None if not math.isfinite(v) else round(float(v), 3)


def _thumb(dive: Path, frame: int) -> str | None:
    """The dive report's thumbnail of ``frame``, relative to the season folder."""
    p = dive / "assets" / "foi" / f"frame_{frame:07d}_thumb.jpg"
    return f"{dive.name}/assets/foi/{p.name}" if p.is_file() else None


def dive_record(dive: Path) -> dict[str, Any]:
    """What the season page shows of one dive (its row, its track, its best frames)."""
    from icemap.report.html import n_analysed

    tables = load_run(dive, tables=("frames", "anomalies", "foi"))
    f, an, foi = tables.frames, tables.anomalies, tables.foi
    primary = tables.primary
    t = pd.to_numeric(f["time_s"], errors="coerce") if len(f) else pd.Series(dtype=float)
    n_primary = int((an["method"] == primary).sum()) if primary and "method" in an else len(an)
    track: list[list[float]] = []
    geographic = False
    if tables.has_positions and len(f):
        ll = lonlat(tables, f, x="x", y="y") if tables.geographic else None
        if ll is not None and np.isfinite(ll[0]).any():
            xy, geographic = np.c_[ll[0], ll[1]], True
        else:
            xy = np.c_[pd.to_numeric(f["x"], errors="coerce"),
                       pd.to_numeric(f["y"], errors="coerce")]
        xy = xy[np.isfinite(xy).all(axis=1)]
        step = max(1, math.ceil(len(xy) / TRACK_POINTS))
        keep = np.r_[np.arange(0, len(xy), step), len(xy) - 1] if len(xy) else []
        track = [[round(float(a), 8), round(float(b), 8)] for a, b in xy[keep]]
    best = []
    for r in foi.head(TOP_FOI).to_dict("records"):
        frame = int(r["frame"])
        score = pd.to_numeric(r.get("score"), errors="coerce")
        best.append(dict(frame=frame, rank=int(r["rank"]), time_s=float(r["time_s"]),
                         score=None if not math.isfinite(score) else float(score),
                         reason=str(r.get("reason") or ""), thumb=_thumb(dive, frame)))
    return dict(
        dive=dive.name, date=_date(tables), stamp=_stamp(dive),
        duration_s=float(t.max() - t.min()) if t.notna().any() else None,
        frames=n_analysed(f), primary=primary, anomalies=n_primary, foi=len(foi),
        texture_pct=_median(f, "texture_pct"), nonice_pct=_median(f, "nonice_pct"),
        thumb=best[0]["thumb"] if best else None,
        report=f"{dive.name}/report.html" if (dive / "report.html").is_file() else None,
        geographic=geographic, track=track, best=best)


def _records(folder: Path, dives: list[Path], progress) -> tuple[list[dict], int]:
    """Each dive's record, from the cache when its files have not changed; and how many were
    read anew."""
    cache = folder / CACHE
    records, fresh = [], 0
    for k, dive in enumerate(dives):
        path = cache / f"{dive.name}.json"
        rec = None
        if path.is_file():
            try:
                rec = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                rec = None
            if rec is not None and rec.get("stamp") != _stamp(dive):
                rec = None
        if rec is None:
            rec = dive_record(dive)
            fresh += 1
            try:
                cache.mkdir(exist_ok=True)
                write_text(path, json.dumps(rec))
            except OSError as exc:
                raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
        records.append(rec)
        if progress:
            progress("dives", k + 1, len(dives))
    return records, fresh


def _local_xy(records: list[dict]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The tracks in metres: geographic ones east/north of the season's centre (an
    equirectangular projection, good to a few metres over a season's tens of kilometres),
    local ones as they are (each dive's own frame: the map says so)."""
    geo = [r for r in records if r["geographic"] and r["track"]]
    if geo:
        allll = np.concatenate([np.asarray(r["track"]) for r in geo])
        lon0, lat0 = np.median(allll[:, 0]), np.median(allll[:, 1])
        k = 6371008.8 * math.pi / 180
        return {r["dive"]: ((np.asarray(r["track"])[:, 0] - lon0) * k * math.cos(math.radians(lat0)),
                            (np.asarray(r["track"])[:, 1] - lat0) * k) for r in geo}
    return {r["dive"]: (np.asarray(r["track"])[:, 0], np.asarray(r["track"])[:, 1])
            for r in records if r["track"]}


def season_geojson(records: list[dict]) -> dict[str, Any] | None:
    """The dives' tracks as WGS84 LineStrings (RFC 7946), or None without geographic ones."""
    feats = []
    for r in records:
        if not (r["geographic"] and len(r["track"]) >= 2):
            continue
        props = {k: r[k] for k in ("dive", "date", "duration_s", "frames", "primary",
                                   "anomalies", "foi", "texture_pct", "nonice_pct", "report")}
        feats.append({"type": "Feature", "id": r["dive"], "properties": props,
                      "geometry": {"type": "LineString", "coordinates": r["track"]}})
    return {"type": "FeatureCollection", "features": feats} if feats else None


def build_season(folder: str | Path, *, progress: Callable[[str, int, int], None] | None = None
                 ) -> Path:
    """Write ``season.html`` (and ``season.geojson``, ``season_assets/``) into a batch folder.

    Returns the page's path.

    Raises
    ------
    InputError
        ``folder`` holds no dive (no sub-folder with a run.json).
    OutputError
        ``folder`` cannot be written.
    """
    from icemap.report.html import _env
    from icemap.report.plots import tracks_map

    folder = Path(folder)
    dives = dive_folders(folder)
    if not dives:
        raise InputError(f"{folder} holds no dive: a season folder has one sub-folder per dive "
                         f"with its run.json (icemap analyze a.mp4 b.mp4 -o {folder})")
    records, fresh = _records(folder, dives, progress)
    records.sort(key=lambda r: (r["date"] is None, r["date"] or "", r["dive"]))
    assets = folder / ASSETS
    notes = []
    tracks = _local_xy(records)
    map_src = None
    if tracks:
        try:
            assets.mkdir(exist_ok=True)
            geo = any(r["geographic"] for r in records)
            title = ("Every dive's track, metres east/north of the season's centre" if geo else
                     "Every dive's track, each in its own local frame (no geographic positions)")
            tracks_map(tracks, assets / "tracks.png", title=title)
            map_src = f"{ASSETS}/tracks.png"
        except OSError as exc:
            raise OutputError(f"cannot write {assets}: {exc.strerror or exc}") from None
    else:
        notes.append("No map: no dive has navigation (icemap analyze --nav NAV.csv).")
    gj = season_geojson(records)
    gj_path = folder / SEASON_GEOJSON
    if gj is not None:
        write_text(gj_path, json.dumps(gj, indent=1, allow_nan=False) + "\n")
    else:
        gj_path.unlink(missing_ok=True)
        if tracks:
            notes.append("No season.geojson: the dives' positions are local only (GeoJSON needs "
                         "WGS84 longitude/latitude).")
    best = sorted(((b, r) for r in records for b in r["best"]),
                  key=lambda br: (-(br[0]["score"] if br[0]["score"] is not None else -1),
                                  br[1]["dive"], br[0]["rank"]))[:TOP_FOI]
    total = dict(dives=len(records), frames=sum(r["frames"] for r in records),
                 anomalies=sum(r["anomalies"] for r in records),
                 foi=sum(r["foi"] for r in records),
                 duration_s=sum(r["duration_s"] or 0.0 for r in records))
    from icemap import __version__

    text = _env().get_template("season.html").render(
        title=folder.resolve().name, records=records, best=best, total=total, map_src=map_src,
        geojson=SEASON_GEOJSON if gj is not None else None, notes=notes, fresh=fresh,
        version=__version__,
        built=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"))
    page = folder / SEASON_PAGE
    try:
        write_text(page, text)
    except OSError as exc:
        raise OutputError(f"cannot write {page}: {exc.strerror or exc}") from None
    log.info("season page written to %s (%d dives, %d read anew)", page, len(records), fresh)
    return page
