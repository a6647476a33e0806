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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from icemap.errors import OutputError
from icemap.io.atomic import write_text
from icemap.report.style import method_colour
from icemap.report.tables import RunTables, lonlat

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
    frame, so that an export leads with the primary's tracks as the tables do.
    """
    n = len(detections)
    if n == 0:
        return pd.Series([], dtype=int, index=detections.index)
    d = detections.copy()
    aid = pd.to_numeric(d["anomaly_id"], errors="coerce") if "anomaly_id" in d else \
        pd.Series(np.nan, index=d.index)
    # Unlinked detections: a unique negative key each, so they never share a track.
    d["_aid"] = aid.where(aid.notna(), -1 - np.arange(n)).astype(float)
    score = pd.to_numeric(d.get("score"), errors="coerce").fillna(0.0) if "score" in d else 0.0
    d["_score"] = score
    d = d.sort_values(["_aid", "method", "frame", "_score"], ascending=[True, True, True, False],
                      kind="stable")
    # The k-th box of a (anomaly, method) in one frame goes to that group's k-th sub-track.
    d["_sub"] = d.groupby(["_aid", "method", "frame"], sort=False).cumcount()
    keys = d[["_aid", "method", "_sub"]].apply(tuple, axis=1)
    first = d.assign(_key=keys).groupby("_key", sort=False)[["frame", "method"]].first()
    rank = {m: k for k, m in enumerate(methods)}
    first["_rank"] = [rank.get(m, len(rank)) for m in first["method"]]
    order = first.sort_values(["_rank", "method", "frame"], kind="stable").index
    ids = {k: i for i, k in enumerate(order)}
    return keys.map(ids).reindex(detections.index).astype(int)


def viame_csv(tables: RunTables, *, fps: float | None = None) -> str:
    """The detections as VIAME CSV text (DIVE's header and ``# metadata,fps: N`` line first).

    Columns: track id, video or image name, frame, TL-x, TL-y, BR-x, BR-y (the half-open box's
    corners), confidence (= score), target length (-1), class (= method), score.
    """
    d = tables.detections
    fps = fps if fps is not None else tables.fps
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_VIAME_HEADER)
    meta = ["# metadata"]
    if fps:
        f = round(float(fps), 6)
        meta.append(f"fps: {int(f) if f.is_integer() else f}")
    meta.append("exported_by: icemap")
    w.writerow(meta)
    if not len(d):
        return buf.getvalue()
    tracks = viame_tracks(d, tables.methods)
    names = _frame_names(tables)
    default = Path(str(tables.source.get("path") or "")).name
    d = d.assign(_track=tracks).sort_values(["frame", "_track"], kind="stable")
    for row in d.to_dict("records"):
        score = _clean(row.get("score"))
        score = 1.0 if score is None else float(score)
        w.writerow([int(row["_track"]), names.get(int(row["frame"]), default), int(row["frame"]),
                    int(row["x0"]), int(row["y0"]), int(row["x1"]), int(row["y1"]),
                    f"{score:.6g}", -1, row["method"], f"{score:.6g}"])
    return buf.getvalue()


COCO_INFO_VERSION = 1


def coco_document(tables: RunTables) -> dict[str, Any]:
    """The detections as a kwcoco-style COCO dictionary (video form).

    One image per frame that has a detection (``frame_index`` = the source's frame index;
    ``file_name`` = the image's file for image folders, ``None`` for a video, whose frames are
    not files); categories = the methods; one track per (anomaly, method) as in ``viame.csv``;
    ``bbox`` = ``[x0, y0, x1 - x0, y1 - y0]`` of the half-open box.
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
    doc: dict[str, Any] = {
        "info": [{"type": "icemap", "version": COCO_INFO_VERSION,
                  "description": "icemap detections (detections.csv) in kwcoco's video form"}],
        "videos": [video], "images": [], "categories": categories, "tracks": [],
        "annotations": [],
    }
    if not len(d):
        return doc
    names = _frame_names(tables)
    is_video = src.get("kind", "video") == "video"
    times = dict(zip(tables.frames["frame"].astype(int), tables.frames["time_s"].astype(float)))
    frames = sorted({int(f) for f in d["frame"]})
    image_id = {f: i + 1 for i, f in enumerate(frames)}
    for f in frames:
        img: dict[str, Any] = {"id": image_id[f], "video_id": 1, "frame_index": f,
                               "name": f"{video_name}:{f:07d}",
                               "file_name": None if is_video else names.get(f)}
        if size:
            img.update(width=size[0], height=size[1])
        if f in times and math.isfinite(times[f]):
            img["timestamp"] = round(times[f], 6)
        doc["images"].append(img)
    tracks = viame_tracks(d, tables.methods)
    aid = pd.to_numeric(d["anomaly_id"], errors="coerce") if "anomaly_id" in d else \
        pd.Series(np.nan, index=d.index)
    seen: dict[int, dict[str, Any]] = {}
    d = d.assign(_track=tracks, _aid=aid).sort_values(["frame", "_track"], kind="stable")
    for n, row in enumerate(d.to_dict("records"), 1):
        t = int(row["_track"])
        if t not in seen:
            a = row["_aid"]
            label = f"anomaly {int(a)}" if pd.notna(a) else "unlinked detection"
            seen[t] = {"id": t + 1, "name": f"{label}, {row['method']} (track {t})"}
        x0, y0, x1, y1 = (int(row[c]) for c in ("x0", "y0", "x1", "y1"))
        score = _clean(row.get("score"))
        ann = {"id": n, "image_id": image_id[int(row["frame"])],
               "category_id": cat[str(row["method"])], "track_id": t + 1,
               "bbox": [x0, y0, x1 - x0, y1 - y0], "area": (x1 - x0) * (y1 - y0),
               "score": 1.0 if score is None else float(score)}
        if pd.notna(row["_aid"]):
            ann["anomaly_id"] = int(row["_aid"])
        doc["annotations"].append(ann)
    doc["tracks"] = sorted(seen.values(), key=lambda t: t["id"])
    return doc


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
    ``None`` when it does; ``render(tables, thumbs)`` gives the file's text; ``text`` is what
    the report's file list says about it.
    """

    file: str
    text: str
    render: Callable[[RunTables, Mapping[int, str]], str | None]
    unavailable: Callable[[RunTables], str | None] = _always


EXPORTS: tuple[Export, ...] = (
    Export("viame.csv", "detections for VIAME / DIVE (one track per anomaly and method, the "
           "method as class)", lambda t, _: viame_csv(t)),
    Export("coco.json", "the same detections as COCO (kwcoco video form) for DIVE and "
           "annotation tools", lambda t, _: _json_text(coco_document(t))),
    Export("anomalies.geojson", "anomalies as WGS84 points for GIS tools",
           lambda t, _: _json_text(anomalies_geojson(t)), _needs_geographic),
    Export("anomalies.kml", "anomalies for Google Earth, with thumbnails",
           lambda t, thumbs: anomalies_kml(t, thumbs=thumbs), _needs_geographic),
)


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
        text = None
        if reason is None:
            try:
                text = export.render(tables, thumbs)
            except Exception as exc:  # noqa: BLE001 - one export's failure must not cost the rest
                reason = (f"{type(exc).__name__}: {exc} (a bug in icemap: please report it "
                          f"with OUT/run.json; the other files are written)")
                log.warning("%s not written: %s", export.file, reason)
            if text is None and reason is None:
                reason = "nothing to write for this run"
        if text is None:
            path.unlink(missing_ok=True)
            written[export.file] = None
            if skipped is not None:
                skipped[export.file] = reason
            continue
        try:
            written[export.file] = _atomic_write(path, text)
        except OSError as exc:
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
    return written
