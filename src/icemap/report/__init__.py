"""Pictures, an offline HTML report and exports, rebuilt from the tables of an output folder.

:func:`build_report` writes into OUT: ``report.html`` and its ``assets/`` (maps, time series,
frames of interest, anomaly thumbnails), ``viame.csv``, ``coco.json``, ``anomalies.geojson`` /
``anomalies.kml`` when positions are geographic and the GeoTIFFs ``maps/*.tif`` when they are
in a known CRS.  It reads the tables ``icemap analyze`` wrote
(docs/outputs.md) and, for the pictures of single frames only, the run's source video or images.
"""

from __future__ import annotations

import logging
import math
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from icemap.errors import InputError, OutputError
from icemap.io.atomic import write_text
from icemap.report import exports as _exports
from icemap.report import plots
from icemap.report.series import time_series
from icemap.report.frames import Gallery, render_frames
from icemap.report.html import (
    BOXES_SCRIPT,
    Artifacts,
    Figure,
    boxes_script,
    load_evaluation,
    primary_first,
    render_report,
)
from icemap.report.style import method_label
from icemap.io.tables import RunTables, load_run

__all__ = ["RunTables", "build_report", "load_run", "review_precision", "write_exports"]

log = logging.getLogger(__name__)

Progress = Callable[[str, int, int], None]
T = TypeVar("T")


def _stage(what: str, fn: Callable[..., T], *args, notes: list[str], default: T | None = None,
           **kwargs) -> T | None:
    """``fn(*args, **kwargs)``, one part of the report; when it fails the report is built
    without that part: one warning and one note name it, and ``default`` stands in.

    A folder that cannot be written (:class:`OutputError`) still stops the report: nothing after
    it could be written either.
    """
    try:
        return fn(*args, **kwargs)
    except OutputError:
        raise
    except Exception as exc:  # noqa: BLE001 - one part's failure must not cost the rest
        why = (f"{type(exc).__name__}: {exc} (a bug in icemap: please report it with "
               f"OUT/run.json; the rest of the report is written)")
        log.warning("%s not written: %s", what, why)
        notes.append(f"{what[0].upper()}{what[1:]} could not be drawn: {why}.")
        return default


def _mapframe(tables: RunTables) -> plots.MapFrame:
    """North's grid angle and axis names for the run's x/y frame."""
    coords = tables.coordinates
    crs = coords.get("crs")
    frame = coords.get("frame", "local")
    north = 0.0
    if crs:
        f = tables.frames
        from pyproj import Transformer
        from pyproj.exceptions import CRSError, ProjError

        try:
            xc, yc = float(f["x"].median()), float(f["y"].median())
            to_ll = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
            to_xy = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
            lon, lat = to_ll.transform(xc, yc)
            x2, y2 = to_xy.transform(lon, min(lat + 0.001, 89.999))
            if all(map(math.isfinite, (x2, y2))) and (x2, y2) != (xc, yc):
                north = math.degrees(math.atan2(x2 - xc, y2 - yc))
        except (CRSError, ProjError) as exc:  # a map with a plain arrow beats no map
            log.warning("north arrow assumes +y is north: CRS %r not usable (%s)", crs, exc)
    if frame == "projected" and crs and abs(north) >= 0.5:
        return plots.MapFrame(north_deg=north, xlabel=f"x, {crs} (m)", ylabel=f"y, {crs} (m)")
    return plots.MapFrame(north_deg=north)


def _truth_json(truth: str | Path | None, out_dir: Path, evaluation) -> Path | None:
    """The simulator's ``truth.json``: given, beside what was given, or named by
    evaluation.json."""
    candidates: list[Path] = []
    if truth is not None:
        t = Path(truth)
        candidates += [t] if t.suffix.lower() == ".json" else []
        candidates.append((t if t.is_dir() else t.parent) / "truth.json")
    ref = (evaluation or {}).get("truth") if isinstance(evaluation, dict) else None
    ref = ref.get("path") if isinstance(ref, dict) else None
    if isinstance(ref, str) and ref.lower().endswith(".json"):
        candidates += [Path(ref), out_dir / ref]
    return next((c for c in candidates if c.is_file()), None)


def _truth_anomalies(path: Path, tables: RunTables) -> list[dict] | None:
    """The truth anomalies of a simulator ``truth.json``, their x/y in the run's frame."""
    import json

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != "icemap-sim-truth":
        return None
    out = []
    for a in doc.get("anomalies") or []:
        try:
            out.append(dict(id=int(a["id"]), kind=str(a.get("kind", "")),
                            color_class=str(a.get("color_class", "")), x=float(a["x"]),
                            y=float(a["y"]), outline_xy=[[float(u), float(v)]
                                                         for u, v in a.get("outline_xy") or []]))
        except (KeyError, TypeError, ValueError):
            return None
    src = ((doc.get("coordinates") or {}).get("crs"))
    dst = tables.coordinates.get("crs")
    if src and dst and src != dst:
        from pyproj import Transformer

        try:
            tr = Transformer.from_crs(src, dst, always_xy=True)
        except Exception as exc:  # noqa: BLE001 - without the transform, no truth map
            log.warning("truth map not drawn: cannot transform %s to %s (%s)", src, dst, exc)
            return None
        for a in out:
            a["x"], a["y"] = (float(v) for v in tr.transform(a["x"], a["y"]))
            if a["outline_xy"]:
                u, v = tr.transform(*zip(*a["outline_xy"]))
                a["outline_xy"] = [[float(p), float(q)] for p, q in zip(u, v)]
    return out


def _truth_map(truth: str | Path | None, out_dir: Path, evaluation) -> Path | None:
    """A ``truth_map.png`` given, beside the truth file, named by evaluation.json, or in OUT."""
    candidates: list[Path] = []
    if truth is not None:
        t = Path(truth)
        if t.suffix.lower() == ".png":
            candidates.append(t)
        candidates.append((t if t.is_dir() else t.parent) / "truth_map.png")
    if isinstance(evaluation, dict):
        ref = evaluation.get("truth")
        if isinstance(ref, dict):
            ref = ref.get("path")
        if isinstance(ref, str):
            candidates.append(Path(ref).parent / "truth_map.png")
            candidates.append(out_dir / Path(ref).parent / "truth_map.png")
    candidates.append(out_dir / "truth_map.png")
    return next((c for c in candidates if c.is_file()), None)


def _make_plots(tables: RunTables, assets: Path, notes: list[str], progress: Progress | None
                ) -> tuple[list[Figure], Figure | None, Figure | None]:
    maps: list[Figure] = []
    overview = None
    (assets / "maps").mkdir(parents=True, exist_ok=True)
    methods = tables.methods
    steps = 4 + len(methods) if tables.has_positions else 1
    done = 0

    def tick():
        nonlocal done
        done += 1
        if progress:
            progress("maps and plots", done, steps)

    series = None
    if len(tables.frames) and _stage(
            "the time series", time_series, tables.frames, tables.detections, tables.foi,
            assets / "maps" / "time_series.png", methods=methods, notes=notes) is not None:
        series = Figure("assets/maps/time_series.png",
                        "Texture (point cover) and non-ice colour of every analysed frame; "
                        "triangles and numbers mark the frames of interest by rank; ticks below "
                        "are detections per method (cf. paper Fig. 9 right, Fig. 16 left).")
    tick()
    if not tables.has_positions:
        notes.append("No maps: no navigation was given (`icemap analyze --nav NAV.csv` maps "
                     "the dive).")
        return maps, overview, series
    mf = _mapframe(tables)
    f = tables.frames
    if len(tables.anomalies) and "world_x" in tables.anomalies and _stage(
            "the anomaly map", plots.anomaly_map, f, tables.anomalies,
            assets / "maps" / "anomalies.png", methods=methods, mapframe=mf,
            notes=notes) is not None:
        overview = Figure("assets/maps/anomalies.png",
                          "Unique anomalies at their mean position on the ice, numbered as in "
                          "the tiles and the table; colour = method (thick edge: found by "
                          "several methods).")
    tick()
    if _stage("the texture map", plots.texture_map, f, assets / "maps" / "texture.png",
              mapframe=mf, notes=notes) is not None:
        maps.append(Figure("assets/maps/texture.png",
                           "Texture estimate along the trajectory: bright = textured ice "
                           "(platelet, frazil), dark = smooth (first-year); cf. paper Fig. 9."))
    if _stage("the colour map", plots.colour_map, f, assets / "maps" / "colour.png",
              mapframe=mf, notes=notes) is not None:
        maps.append(Figure("assets/maps/colour.png",
                           "Non-ice colour along the trajectory: bright = more non-blue pixels "
                           "(green ice, animals); cf. paper Fig. 16."))
    tick()
    for m in methods:
        name = f"detections_{re.sub(r'[^A-Za-z0-9_-]+', '_', m)}.png"
        if _stage(f"the detection map of {m}", plots.detection_map, f, tables.detections,
                  assets / "maps" / name, method=m, frame_size=tables.frame_size,
                  mapframe=mf, notes=notes) is not None:
            maps.append(Figure(f"assets/maps/{name}",
                               f"Detections by {method_label(m)}: green = frame with a "
                               f"detection, red = none, blue = detections on the ice; cf. "
                               f"paper Fig. 10, 14."))
        tick()
    camera = (tables.run.get("config") or {}).get("camera") or {}
    if camera.get("model", "up") in ("up", "down") \
            and {"footprint_w_m", "footprint_h_m"} <= set(f) \
            and f["footprint_w_m"].notna().any():
        if _stage("the footprint map", plots.footprint_map, f,
                  assets / "maps" / "footprints.png",
                  image_top=camera.get("image_top", "forward"),
                  image_right=camera.get("image_right", "port"), mapframe=mf,
                  notes=notes) is not None:
            maps.append(Figure("assets/maps/footprints.png",
                               "Where the camera looked: each frame's footprint on the "
                               "surface it faces (from the range and field of view), coloured "
                               "by time."))
    else:
        notes.append("No footprint map: the camera looks forward, or the range to the ice is "
                     "unknown (no range in the navigation and no camera.default_range_m), so "
                     "frames are mapped at the vehicle position only.")
    tick()
    return maps, overview, series


def _replace_dir(new: Path, dest: Path) -> None:
    old = dest.with_name(dest.name + ".old")
    if old.exists():
        shutil.rmtree(old)
    if dest.exists():
        dest.rename(old)
    new.rename(dest)
    if old.exists():
        shutil.rmtree(old, ignore_errors=True)


def build_report(out_dir: str | Path, *, truth: str | Path | None = None,
                 max_gallery: int = 24, progress: Progress | None = None,
                 review: str | Path | None = None, max_tiles: int | None = None,
                 tiles_for: tuple[str, ...] = ()) -> Path:
    """Build ``report.html``, its ``assets/`` and the exports in ``out_dir``; return the page.

    Parameters
    ----------
    out_dir : path
        An output folder of ``icemap analyze`` (run.json and the tables of docs/outputs.md).
    truth : path, optional
        The truth of a simulated mission (its folder, its JSON, or a ``truth_map.png``); its
        ``truth_map.png`` is shown beside the maps.  ``OUT/evaluation.json``, when
        ``icemap evaluate`` wrote one, is shown whether or not ``truth`` is given.
    max_gallery : int
        Frames of interest drawn in the gallery, best ranks first.
    progress : callable, optional
        Called as ``progress(stage, done, total)`` while the report is built.
    review : path, optional
        A ``decisions.json`` exported from the report's review: the report shows each method's
        precision against it, and the page starts from these decisions.
    max_tiles : int, optional
        Anomaly thumbnails and chips drawn per method, best score first (default: the run's
        ``report.max_tiles``); the others are listed without a picture.
    tiles_for : tuple of str
        Methods whose every anomaly gets its thumbnail and chip.

    Returns
    -------
    Path of ``report.html``.

    Raises
    ------
    InputError
        ``out_dir`` is not an icemap output folder or a table is malformed.
    OutputError
        ``out_dir`` cannot be written.
    """
    if not isinstance(max_gallery, int) or max_gallery < 0:
        raise InputError(f"max_gallery must be a non-negative integer, got {max_gallery!r}")
    tables = load_run(out_dir)
    unknown = [m for m in tiles_for if m not in tables.methods]
    if unknown:
        raise InputError(f"--tiles-for {unknown[0]}: the run has no method of that name; it "
                         f"ran {', '.join(tables.methods)}")
    out = tables.out_dir
    review_doc = None
    if review is not None:
        from icemap.report.review import load_decisions

        review_doc = load_decisions(review)
    work = out / ".report-build"
    try:
        if work.exists():
            shutil.rmtree(work)
        assets = work / "assets"
        assets.mkdir(parents=True)
    except OSError as exc:
        raise OutputError(f"cannot write the report into {out}: {exc.strerror}") from None
    # what the run itself warned of (a mask that leaves out much of the frame, a sample too
    # small to learn a background from), where the analyst reads the report
    notes: list[str] = [f"The run warned: {w}" for w in
                        (tables.run.get("adaptive_model") or {}).get("warnings") or ()]
    maps, overview, series = _make_plots(tables, assets, notes, progress)
    gallery: Gallery = _stage("the frames of interest and anomaly thumbnails", render_frames,
                              tables, assets, prefix="assets", max_gallery=max_gallery,
                              progress=progress, max_tiles=max_tiles,
                              tiles_for=tuple(tiles_for), notes=notes, default=Gallery())
    left = {m: n for m, (_drawn, n) in gallery.tiles.items() if n}
    if left:
        budget = max(d for d, _n in gallery.tiles.values())
        notes.append(
            f"Anomaly tiles are drawn for the {budget} best of each method by score "
            f"(report.max_tiles); " + ", ".join(f"{n} more of {m or 'the anomalies'}" for m, n in left.items())
            + f" are listed in the table without a picture. `icemap report {out.name} "
            f"--tiles-for METHOD` draws every one of a method's.")
    evaluation, evaluation_md = load_evaluation(out)
    truth_fig = None
    tj = _truth_json(truth, out, evaluation)
    truth_an = _truth_anomalies(tj, tables) if tj is not None and tables.has_positions else None
    tm = _truth_map(truth, out, evaluation)
    if truth_an is not None and _stage(
            "the truth map", plots.truth_map, tables.frames, truth_an,
            assets / "maps" / "truth_map.png", anomalies=tables.anomalies,
            mapframe=_mapframe(tables), notes=notes) is not None:
        truth_fig = Figure("assets/maps/truth_map.png",
                           "Ground truth of the simulated mission in the frame and extent of "
                           "the other maps (east to the right): numbers are truth ids, coloured "
                           "by colour class; blue dots are icemap's anomalies; cf. paper Fig. 6. "
                           "The table under Evaluation pairs the ids.")
    elif tm is not None:
        shutil.copyfile(tm, assets / "maps" / "truth_map.png")
        truth_fig = Figure("assets/maps/truth_map.png",
                           "Ground truth as the simulator drew it: seen from below, so east is "
                           "to the LEFT, unlike the other maps (cf. paper Fig. 6).")
    elif truth is not None:
        notes.append(f"No truth_map.png was found beside {Path(truth).name}, so the maps are "
                     f"shown without the truth map.")
    if progress:
        progress("exports", 0, 1)
    skipped: dict[str, str] = {}
    exported = _exports.write_exports(tables, thumbs=gallery.anomaly_thumbs, skipped=skipped)
    rasters = _stage("the GeoTIFFs of maps/", _write_rasters, tables, notes, notes=notes,
                     default={})
    if progress:
        progress("exports", 1, 1)
    by_reason: dict[str, list[str]] = {}
    for name, reason in skipped.items():
        by_reason.setdefault(reason, []).append(name)
    for reason, names in by_reason.items():
        notes.append(f"No {' or '.join(names)}: {reason}.")
    primary = tables.primary or ((tables.run.get("config") or {}).get("pipeline")
                                 or {}).get("primary")
    methods = primary_first(tables.methods, primary)
    summary = None
    if review_doc is not None:
        from icemap.report.review import review_summary

        summary = review_summary(tables, review_doc, methods)
    from icemap.report.svgmap import interactive_map

    svg = _stage("the interactive map", interactive_map, tables, methods, _mapframe(tables),
                 marked=_tiled(tables, max_tiles, tiles_for),
                 notes=notes) if tables.has_positions else None
    static_mask = "static_mask.png" if (out / "static_mask.png").is_file() else None
    optics = ((tables.run.get("adaptive_model") or {}).get("optics_mask") or {}).get("path")
    optics_mask = optics if optics and (out / optics).is_file() else None
    art = Artifacts(maps=maps, overview=overview, truth_map=truth_fig, series=series,
                    gallery=gallery, exports=exported, evaluation=evaluation,
                    evaluation_md=evaluation_md, notes=notes, review=summary,
                    review_doc=review_doc, rasters=rasters, svg_map=svg,
                    static_mask=static_mask, optics_mask=optics_mask)
    text = render_report(tables, art)
    page = out / "report.html"
    write_text(work / BOXES_SCRIPT, boxes_script(tables))
    try:
        _replace_dir(assets, out / "assets")
        write_text(page, text)
        shutil.rmtree(work, ignore_errors=True)
    except OSError as exc:
        raise OutputError(f"cannot write the report into {out}: {exc.strerror}") from None
    if progress:
        progress("report", 1, 1)
    log.info("report written to %s", page)
    return page


def _tiled(tables: RunTables, max_tiles: int | None, tiles_for) -> set[int]:
    """The anomalies the tile budget draws (whether or not the source's pixels are there)."""
    from icemap.report.frames import run_max_tiles, tile_budget

    chosen, _counts = tile_budget(tables.anomalies, max_tiles=run_max_tiles(tables, max_tiles),
                                  tiles_for=tuple(tiles_for))
    return chosen


def _write_rasters(tables: RunTables, notes: list[str]) -> dict[str, Path]:
    """The GeoTIFFs of OUT/maps, or a note saying why there are none."""
    from icemap.report.rasters import raster_crs, write_rasters

    cell = ((tables.run.get("config") or {}).get("report") or {}).get("raster_cell_m")
    try:
        written = write_rasters(tables, tables.out_dir / "maps", cell_m=cell)
    except OSError as exc:
        raise OutputError(f"cannot write the GeoTIFFs into {tables.out_dir / 'maps'}: "
                          f"{exc.strerror or exc}") from None
    if not written and tables.has_positions and raster_crs(tables) is None:
        notes.append("No GeoTIFFs in maps/: the positions are in a local frame without a CRS. "
                     "Give geographic navigation (lat/lon) or nav.crs to get rasters for GIS.")
    elif not written and tables.has_positions and "footprint_w_m" in tables.frames:
        notes.append("No GeoTIFFs in maps/: no frame has a known footprint and heading, so "
                     "where each frame looked on the ice is not known well enough to grid it.")
    return written


def write_exports(out_dir: str | Path) -> dict[str, Path | None]:
    """Write ``viame.csv`` and, with geographic positions, ``anomalies.geojson``/``.kml``.

    Anomaly thumbnails already in ``OUT/assets/anomalies`` (from an earlier report) are used in
    the KML balloons.  Returns the paths by file name, ``None`` for an export that does not
    apply to this run.
    """
    tables = load_run(out_dir)
    thumbs = {}
    folder = tables.out_dir / "assets" / "anomalies"
    if folder.is_dir():
        for p in folder.glob("anomaly_*.jpg"):
            m = re.fullmatch(r"anomaly_(\d+)\.jpg", p.name)
            if m:
                thumbs[int(m.group(1))] = f"assets/anomalies/{p.name}"
    return _exports.write_exports(tables, thumbs=thumbs)


def review_precision(out_dir: str | Path, review: str | Path) -> list[dict]:
    """Each method's precision against the decisions in ``review`` (a ``decisions.json``)."""
    from icemap.report.review import load_decisions, review_summary

    tables = load_run(out_dir)
    primary = tables.primary or ((tables.run.get("config") or {}).get("pipeline")
                                 or {}).get("primary")
    return review_summary(tables, load_decisions(review),
                          primary_first(tables.methods, primary))["precision"]
