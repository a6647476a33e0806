"""Files other tools open, one :class:`Export` each in :data:`EXPORTS`:

* ``anomalies.geojson``: RFC 7946 FeatureCollection of Points, WGS84 lon/lat (RFC 7946 allows no
  other CRS, so it is written only when the run's positions are geographic).
* ``anomalies.kml``: the same placemarks for Google Earth, the best frame's thumbnail in each
  balloon.
* ``viame.csv``: VIAME CSV as DIVE reads and writes it, one track per (anomaly, method) and
  never two boxes of one track in one frame.
* ``coco.json``: the same detections and tracks as a COCO file in kwcoco's video form (a
  ``videos`` table, ``images`` with ``video_id`` and ``frame_index``, ``tracks``), which DIVE
  and most annotation tools import.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from icemap.errors import OutputError
from icemap.io.atomic import write_text
from icemap.report.style import method_colour
from icemap.io.tables import RunTables, lonlat

log = logging.getLogger(__name__)

KML_NS = "http://www.opengis.net/kml/2.2"

VIAME_COLUMNS = ["track_id", "video_or_image", "frame", "tl_x", "tl_y", "br_x", "br_y",
                 "confidence", "target_length", "class", "score"]
# DIVE's own header comment (dive_utils/serializers/viame.py), then its metadata line.
_VIAME_HEADER = ["# 1: Detection or Track-id", "2: Video or Image Identifier",
                 "3: Unique Frame Identifier", "4-7: Img-bbox(TL_x", "TL_y", "BR_x", "BR_y)",
                 "8: Detection or Length Confidence", "9: Target Length (0 or -1 if invalid)",
                 "10-11+: Repeated Species", "Confidence Pairs or Attributes"]


def _clean(value: Any) -> Any:
    """A JSON-safe scalar: NaN -> None, numpy scalars -> Python."""
    if value is None:
        return None
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        if not math.isfinite(f):
            return None
        return int(f) if f.is_integer() and abs(f) < 2**53 else f
    if isinstance(value, str):
        return value
    if pd.isna(value):
        return None
    return value


def _methods(value) -> list[str]:
    return [m for m in str(value).split(";") if m and m != "nan"] if pd.notna(value) else []


def _atomic_write(path: Path, text: str) -> Path:
    write_text(path, text, newline="")
    return path


# export property <- anomalies.csv column, in the order the exports list them
_PROPERTY_COLUMNS = tuple((c, c) for c in (
    "n_detections", "n_frames", "first_frame", "last_frame", "best_frame", "first_time_s",
    "last_time_s", "best_time_s", "size_m")) + (("world_x_m", "world_x"), ("world_y_m", "world_y"))


def anomaly_properties(row: Mapping[str, Any], *, utc: str | None = None) -> dict[str, Any]:
    """The properties every export gives an anomaly (GeoJSON properties, KML ExtendedData)."""
    props = {"anomaly_id": _clean(row.get("anomaly_id")), "methods": _methods(row.get("methods"))}
    props |= {name: _clean(row.get(column)) for name, column in _PROPERTY_COLUMNS}
    props["static"] = bool(row.get("static")) if pd.notna(row.get("static")) else False
    if utc:
        props["best_utc"] = utc
    return props


def _best_utc(tables: RunTables) -> dict[int, str]:
    f = tables.frames
    if "utc" not in f:
        return {}
    return {int(k): str(v) for k, v in zip(f["frame"], f["utc"]) if pd.notna(v) and str(v)}


def _geo_rows(tables: RunTables):
    """(row dict, lon, lat) for each anomaly with a finite WGS84 position."""
    an = tables.anomalies
    ll = lonlat(tables, an) if len(an) else None
    if ll is None:
        return []
    lon, lat = ll
    out = []
    for i, row in enumerate(an.to_dict("records")):
        if np.isfinite(lon[i]) and np.isfinite(lat[i]):
            out.append((row, float(lon[i]), float(lat[i])))
    return out


def anomalies_geojson(tables: RunTables) -> dict[str, Any] | None:
    """RFC 7946 FeatureCollection of the anomalies, or ``None`` when positions are local only."""
    if not tables.geographic:
        return None
    utc = _best_utc(tables)
    features = []
    for row, lon, lat in _geo_rows(tables):
        best = _clean(row.get("best_frame"))
        features.append({
            "type": "Feature",
            "id": _clean(row.get("anomaly_id")),
            "geometry": {"type": "Point", "coordinates": [round(lon, 8), round(lat, 8)]},
            "properties": anomaly_properties(row, utc=utc.get(best) if best is not None
                                             else None),
        })
    return {"type": "FeatureCollection", "features": features}


def _kml_colour(hex_colour: str) -> str:
    c = hex_colour.lstrip("#")
    return f"ff{c[4:6]}{c[2:4]}{c[0:2]}".lower()  # KML colours are aabbggrr


def anomalies_kml(tables: RunTables, *, thumbs: Mapping[int, str] | None = None) -> str | None:
    """KML 2.2 document of the anomalies (``None`` when positions are local only).

    ``thumbs`` maps anomaly id to an image path relative to the KML file; Google Earth shows it
    in the placemark's balloon.
    """
    if not tables.geographic:
        return None
    thumbs = thumbs or {}
    utc = _best_utc(tables)
    ET.register_namespace("", KML_NS)
    q = f"{{{KML_NS}}}"
    kml = ET.Element(f"{q}kml")
    doc = ET.SubElement(kml, f"{q}Document")
    name = Path(str(tables.source.get("path") or "icemap run")).name
    ET.SubElement(doc, f"{q}name").text = f"icemap anomalies: {name}"
    ET.SubElement(doc, f"{q}description").text = (
        "Unique anomalies found by icemap; positions are the mean world positions of their "
        "detections (anomalies.csv has all columns).")
    for m in tables.methods:
        style = ET.SubElement(doc, f"{q}Style", id=f"method-{m}")
        icon = ET.SubElement(style, f"{q}IconStyle")
        ET.SubElement(icon, f"{q}color").text = _kml_colour(method_colour(m))
        ET.SubElement(icon, f"{q}scale").text = "1.1"
    for row, lon, lat in _geo_rows(tables):
        aid = int(row["anomaly_id"])
        best = _clean(row.get("best_frame"))
        props = anomaly_properties(row, utc=utc.get(best) if best is not None else None)
        pm = ET.SubElement(doc, f"{q}Placemark", id=f"anomaly-{aid}")
        ET.SubElement(pm, f"{q}name").text = f"Anomaly {aid}"
        ET.SubElement(pm, f"{q}description").text = _balloon(props, thumbs.get(aid))
        if props.get("best_utc"):
            ts = ET.SubElement(pm, f"{q}TimeStamp")
            ET.SubElement(ts, f"{q}when").text = props["best_utc"]
        if props["methods"]:
            ET.SubElement(pm, f"{q}styleUrl").text = f"#method-{props['methods'][0]}"
        ext = ET.SubElement(pm, f"{q}ExtendedData")
        for key, value in props.items():
            data = ET.SubElement(ext, f"{q}Data", name=key)
            text = ";".join(value) if isinstance(value, list) else ("" if value is None
                                                                     else str(value))
            ET.SubElement(data, f"{q}value").text = text
        point = ET.SubElement(pm, f"{q}Point")
        ET.SubElement(point, f"{q}coordinates").text = f"{lon:.8f},{lat:.8f},0"
    ET.indent(kml, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(kml, encoding="unicode") + "\n"


def _balloon(props: dict[str, Any], thumb: str | None) -> str:
    # HTML inside <description>; ElementTree escapes it and Google Earth unescapes it again.
    from html import escape

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.3f}"
        return escape(str(v))

    rows = [("methods", ", ".join(props["methods"])),
            ("frames", (f"{props['first_frame']}–{props['last_frame']} "
                        f"(best {props['best_frame']})")),
            ("best time", f"{fmt(props['best_time_s'])} s"),
            ("size", "" if props["size_m"] is None else f"{fmt(props['size_m'])} m"),
            ("detections", props["n_detections"])]
    if props.get("best_utc"):
        rows.append(("UTC", props["best_utc"]))
    table = "".join(f"<tr><th align='left'>{escape(k)}</th><td>{escape(str(v))}</td></tr>"
                    for k, v in rows)
    img = f"<img src='{escape(thumb)}' width='320'/><br/>" if thumb else ""
    return f"{img}<table>{table}</table>"


def viame_tracks(detections: pd.DataFrame, methods: Sequence[str] = ()) -> pd.Series:
    """Track id of each detection: one track per (anomaly, method), split so that no track has
    two boxes in one frame; detections of no anomaly each get a track of their own.

    Ids are 0, 1, ... method by method in the order of ``methods`` (the primary first; methods
    not named there after them, by name), and within a method in order of each track's first
    frame, so that an export leads with the primary's tracks as the tables do.  Vectorised
    (sorts, no Python loop over rows): a 2-hour dive has 10^6 detections.
    """
    n = len(detections)
    if n == 0:
        return pd.Series([], dtype=int, index=detections.index)
    aid = pd.to_numeric(detections["anomaly_id"], errors="coerce").to_numpy(float) \
        if "anomaly_id" in detections else np.full(n, np.nan)
    # Unlinked detections: a unique negative key each, so they never share a track.
    aid = np.where(np.isfinite(aid), aid, -1.0 - np.arange(n))
    score = pd.to_numeric(detections["score"], errors="coerce").fillna(0.0).to_numpy(float) \
        if "score" in detections else np.zeros(n)
    codes, names = pd.factorize(detections["method"].astype(str), sort=True)
    frame = detections["frame"].to_numpy(np.int64)
    # by anomaly, method, frame, best score first (stable: ties keep the table's order)
    order = np.lexsort((-score, frame, codes, aid))
    a_s, c_s, f_s = aid[order], codes[order], frame[order]
    new = np.r_[True, (a_s[1:] != a_s[:-1]) | (c_s[1:] != c_s[:-1]) | (f_s[1:] != f_s[:-1])]
    start = np.flatnonzero(new)
    # the k-th box of an (anomaly, method) in one frame goes to that pair's k-th sub-track
    sub = np.arange(n) - np.repeat(start, np.diff(np.r_[start, n]))
    pair = np.r_[True, (a_s[1:] != a_s[:-1]) | (c_s[1:] != c_s[:-1])]
    pair_id = np.cumsum(pair) - 1
    key = pair_id * (int(sub.max()) + 1) + sub  # (anomaly, method, sub) in sorted order
    uniq, first_row, inverse = np.unique(key, return_index=True, return_inverse=True)
    rank = {m: k for k, m in enumerate(methods)}
    m_rank = np.array([rank.get(m, len(rank)) for m in names])
    k_code, k_frame = c_s[first_row], f_s[first_row]
    key_order = np.lexsort((k_frame, k_code, m_rank[k_code]))
    track_of_key = np.empty(len(uniq), np.int64)
    track_of_key[key_order] = np.arange(len(uniq))
    tracks = np.empty(n, np.int64)
    tracks[order] = track_of_key[inverse]
    return pd.Series(tracks, index=detections.index)


#: Rows formatted and written at a time by the streaming exports: memory stays flat with length.
CHUNK_ROWS = 50_000


def _viame_header(fps: float | None) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_VIAME_HEADER)
    meta = ["# metadata"]
    if fps:
        f = round(float(fps), 6)
        meta.append(f"fps: {int(f) if f.is_integer() else f}")
    meta.append("exported_by: icemap")
    w.writerow(meta)
    return buf.getvalue()


def _sorted_detections(tables: RunTables) -> pd.DataFrame:
    """The detections with their track (``_track``) and anomaly (``_aid``), by frame, track."""
    d = tables.detections
    aid = pd.to_numeric(d["anomaly_id"], errors="coerce") if "anomaly_id" in d else \
        pd.Series(np.nan, index=d.index)
    score = pd.to_numeric(d["score"], errors="coerce") if "score" in d else \
        pd.Series(np.nan, index=d.index)
    d = pd.DataFrame({"frame": d["frame"].astype(np.int64), "method": d["method"].astype(str),
                      "x0": d["x0"], "y0": d["y0"], "x1": d["x1"], "y1": d["y1"],
                      "_score": score, "_aid": aid, "_track": viame_tracks(d, tables.methods)})
    return d.sort_values(["frame", "_track"], kind="stable")


def viame_chunks(tables: RunTables, *, fps: float | None = None) -> Iterator[str]:
    """The detections as VIAME CSV text, a chunk of rows at a time (DIVE's header and
    ``# metadata,fps: N`` line first).

    Columns: track id, video or image name, frame, TL-x, TL-y, BR-x, BR-y (the half-open box's
    corners), confidence (= score), target length (-1), class (= method), score.
    """
    yield _viame_header(fps if fps is not None else tables.fps)
    if not len(tables.detections):
        return
    d = _sorted_detections(tables)
    names = _frame_names(tables)
    default = Path(str(tables.source.get("path") or "")).name
    for lo in range(0, len(d), CHUNK_ROWS):
        c = d.iloc[lo:lo + CHUNK_ROWS]
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        score = c["_score"].fillna(1.0).to_numpy(float).tolist()
        box = c[["x0", "y0", "x1", "y1"]].to_numpy(np.int64).tolist()
        for t, f, (x0, y0, x1, y1), m, s in zip(c["_track"].tolist(), c["frame"].tolist(), box,
                                                 c["method"].tolist(), score):
            w.writerow([t, names.get(f, default), f, x0, y0, x1, y1, f"{s:.6g}", -1, m,
                        f"{s:.6g}"])
        yield buf.getvalue()


def viame_csv(tables: RunTables, *, fps: float | None = None) -> str:
    """:func:`viame_chunks` as one text."""
    return "".join(viame_chunks(tables, fps=fps))


COCO_INFO_VERSION = 1


def _coco_list(key: str, rows: Iterator[list[dict[str, Any]]], *, last: bool = False
               ) -> Iterator[str]:
    """``"key": [...]`` of a COCO document, one compact JSON object per line."""
    yield f' "{key}": ['
    first = True
    for chunk in rows:
        if not chunk:
            continue
        text = ",\n  ".join(json.dumps(r, allow_nan=False) for r in chunk)
        yield ("\n  " if first else ",\n  ") + text
        first = False
    yield ("]" if first else "\n ]") + ("\n" if last else ",\n")


def coco_chunks(tables: RunTables) -> Iterator[str]:
    """The detections as a kwcoco-style COCO document (video form), a chunk at a time.

    One image per frame that has a detection (``frame_index`` = the source's frame index;
    ``file_name`` = the image's file for image folders, ``None`` for a video, whose frames are
    not files); categories = the methods; one track per (anomaly, method) as in ``viame.csv``;
    ``bbox`` = ``[x0, y0, x1 - x0, y1 - y0]`` of the half-open box.  Images, tracks and
    annotations are one JSON object per line (icemap's choice: a 2-hour dive has 10^6
    annotations, which are then written a chunk at a time, and the file stays greppable).
    """
    d = tables.detections
    src = tables.source
    size = tables.frame_size
    video_name = Path(str(src.get("path") or tables.out_dir.name)).name or "video"
    video: dict[str, Any] = {"id": 1, "name": video_name}
    if size:
        video.update(width=size[0], height=size[1])
    if tables.fps:
        video["target_fps"] = round(float(tables.fps), 6)
    if src.get("frame_count"):
        video["num_frames"] = int(src["frame_count"])
    methods = list(tables.methods) + sorted(set(map(str, d["method"])) - set(tables.methods)) \
        if len(d) else list(tables.methods)
    categories = [{"id": i + 1, "name": m} for i, m in enumerate(methods)]
    cat = {m: i + 1 for i, m in enumerate(methods)}
    info = [{"type": "icemap", "version": COCO_INFO_VERSION,
             "description": "icemap detections (detections.csv) in kwcoco's video form"}]
    yield "{\n"
    yield from _coco_list("info", iter([info]))
    yield from _coco_list("videos", iter([[video]]))
    s = _sorted_detections(tables) if len(d) else None
    frames = np.unique(s["frame"].to_numpy()) if s is not None else np.zeros(0, np.int64)
    names = _frame_names(tables)
    is_video = src.get("kind", "video") == "video"
    times = pd.Series(pd.to_numeric(tables.frames["time_s"], errors="coerce").to_numpy(float),
                      index=tables.frames["frame"].astype(np.int64).to_numpy())
    times = times[~times.index.duplicated()].reindex(frames).to_numpy(float)

    def images():
        for lo in range(0, len(frames), CHUNK_ROWS):
            chunk = []
            for k, f in enumerate(frames[lo:lo + CHUNK_ROWS].tolist(), lo):
                img: dict[str, Any] = {"id": k + 1, "video_id": 1, "frame_index": f,
                                       "name": f"{video_name}:{f:07d}",
                                       "file_name": None if is_video else names.get(f)}
                if size:
                    img.update(width=size[0], height=size[1])
                if math.isfinite(times[k]):
                    img["timestamp"] = round(float(times[k]), 6)
                chunk.append(img)
            yield chunk

    yield from _coco_list("images", images())
    yield from _coco_list("categories", iter([categories]))

    def tracks():
        if s is None:
            return
        t = s.drop_duplicates("_track").sort_values("_track")
        chunk = []
        for tr, a, m in zip(t["_track"].tolist(), t["_aid"].tolist(), t["method"].tolist()):
            label = f"anomaly {int(a)}" if math.isfinite(a) else "unlinked detection"
            chunk.append({"id": tr + 1, "name": f"{label}, {m} (track {tr})"})
            if len(chunk) == CHUNK_ROWS:
                yield chunk
                chunk = []
        yield chunk

    yield from _coco_list("tracks", tracks())

    def annotations():
        if s is None:
            return
        for lo in range(0, len(s), CHUNK_ROWS):
            c = s.iloc[lo:lo + CHUNK_ROWS]
            image = (np.searchsorted(frames, c["frame"].to_numpy()) + 1).tolist()
            box = c[["x0", "y0", "x1", "y1"]].to_numpy(np.int64).tolist()
            chunk = []
            for n, (im, m, t, (x0, y0, x1, y1), sc, a) in enumerate(zip(
                    image, c["method"].tolist(), c["_track"].tolist(), box,
                    c["_score"].fillna(1.0).to_numpy(float).tolist(), c["_aid"].tolist()),
                    lo + 1):
                ann = {"id": n, "image_id": im, "category_id": cat[m], "track_id": t + 1,
                       "bbox": [x0, y0, x1 - x0, y1 - y0], "area": (x1 - x0) * (y1 - y0),
                       "score": sc}
                if math.isfinite(a):
                    ann["anomaly_id"] = int(a)
                chunk.append(ann)
            yield chunk

    yield from _coco_list("annotations", annotations(), last=True)
    yield "}\n"


def coco_document(tables: RunTables) -> dict[str, Any]:
    """:func:`coco_chunks` read back as one dictionary (for code that wants the document)."""
    return json.loads("".join(coco_chunks(tables)))


def _frame_names(tables: RunTables) -> dict[int, str]:
    """Image name per frame for image folders (frames.csv ``image`` column, when present)."""
    for col in ("image", "image_name", "file"):
        if col in tables.frames:
            f = tables.frames
            return {int(k): Path(str(v)).name for k, v in zip(f["frame"], f[col]) if pd.notna(v)}
    return {}


def _needs_geographic(tables: RunTables) -> str | None:
    """Why the GeoJSON and KML do not apply to ``tables`` (``None`` when they do)."""
    if tables.geographic:
        return None
    why = ("the positions are in a local metric frame only" if tables.has_positions
           else "the run has no navigation")
    return (f"{why}, and GeoJSON (RFC 7946) and KML need WGS84 longitude/latitude; the "
            f"anomalies, with their x/y in metres where known, are in anomalies.csv. Give "
            f"geographic navigation (lat/lon columns, or x/y with nav.crs such as EPSG:3031) "
            f"to get them")


def _always(tables: RunTables) -> str | None:
    return None


def _json_text(doc: dict[str, Any] | None) -> str | None:
    return None if doc is None else json.dumps(doc, indent=1, allow_nan=False) + "\n"


@dataclass(frozen=True)
class Export:
    """One file other tools open, written into OUT from the tables.

    ``unavailable(tables)`` says why the export does not apply to a run (and how to get it), or
    ``None`` when it does; ``render(tables, thumbs)`` gives the file's text, whole or as an
    iterable of pieces that are written as they come (the big exports stream, so a 2-hour dive
    never holds a whole file in memory); ``text`` is what the report's file list says about it.
    """

    file: str
    text: str
    render: Callable[[RunTables, Mapping[int, str]], str | Iterable[str] | None]
    unavailable: Callable[[RunTables], str | None] = _always


EXPORTS: tuple[Export, ...] = (
    Export("viame.csv", "detections for VIAME / DIVE (one track per anomaly and method, the "
           "method as class)", lambda t, _: viame_chunks(t)),
    Export("coco.json", "the same detections as COCO (kwcoco video form) for DIVE and "
           "annotation tools", lambda t, _: coco_chunks(t)),
    Export("anomalies.geojson", "anomalies as WGS84 points for GIS tools",
           lambda t, _: _json_text(anomalies_geojson(t)), _needs_geographic),
    Export("anomalies.kml", "anomalies for Google Earth, with thumbnails",
           lambda t, thumbs: anomalies_kml(t, thumbs=thumbs), _needs_geographic),
)


def _write_pieces(path: Path, pieces: str | Iterable[str]) -> Path:
    from icemap.io.atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        for piece in [pieces] if isinstance(pieces, str) else pieces:
            fh.write(piece)
    return path


def export_text(file: str) -> str:
    """What the report says about the export written to ``file`` ("" for an unknown name)."""
    return next((e.text for e in EXPORTS if e.file == file), "")


def write_exports(tables: RunTables, *, thumbs: Mapping[int, str] | None = None,
                  skipped: dict[str, str] | None = None) -> dict[str, Path | None]:
    """Write every export of :data:`EXPORTS` that applies to the run.

    Returns the written paths by file name (``None`` for an export that does not apply or
    could not be made; a stale one from an earlier build is removed so OUT never contradicts
    itself).  ``skipped``, when given, receives the reason for each ``None``.  An export that
    fails is one warning and no file; the others are still written.

    Raises
    ------
    OutputError
        OUT cannot be written.
    """
    out = tables.out_dir
    thumbs = thumbs or {}
    written: dict[str, Path | None] = {}
    for export in EXPORTS:
        path = out / export.file
        reason = export.unavailable(tables)
        done = None
        if reason is None:
            try:
                body = export.render(tables, thumbs)
                if body is None:
                    reason = "nothing to write for this run"
                else:
                    done = _write_pieces(path, body)
            except OSError as exc:
                raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
            except Exception as exc:  # noqa: BLE001 - one export's failure must not cost the rest
                reason = (f"{type(exc).__name__}: {exc} (a bug in icemap: please report it "
                          f"with OUT/run.json; the other files are written)")
                log.warning("%s not written: %s", export.file, reason)
        if done is None:
            path.unlink(missing_ok=True)
            if skipped is not None:
                skipped[export.file] = reason
        written[export.file] = done
    return written
