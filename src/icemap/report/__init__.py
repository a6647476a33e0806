"""Pictures, an offline HTML report and exports, rebuilt from the tables of an output folder.

:func:`build_report` writes into OUT: ``report.html`` and its ``assets/`` (maps, time series,
frames of interest, anomaly thumbnails), ``viame.csv``, and ``anomalies.geojson`` /
``anomalies.kml`` when positions are geographic.  It reads the tables ``icemap analyze`` wrote
(docs/outputs.md) and, for the pictures of single frames only, the run's source video or images.
"""

from __future__ import annotations

import logging
import math
import re
import shutil
from collections.abc import Callable
from pathlib import Path

from icemap.errors import InputError, OutputError
from icemap.io.atomic import write_text
from icemap.report import exports as _exports
from icemap.report import plots
from icemap.report.frames import Gallery, render_frames
from icemap.report.html import Artifacts, Figure, load_evaluation, render_report
from icemap.report.style import method_label
from icemap.report.tables import RunTables, load_run

__all__ = ["RunTables", "build_report", "load_run", "write_exports"]

log = logging.getLogger(__name__)

Progress = Callable[[str, int, int], None]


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
    if len(tables.frames):
        plots.time_series(tables.frames, tables.detections, tables.foi,
                          assets / "maps" / "time_series.png", methods=methods)
        series = Figure("assets/maps/time_series.png",
                        "Texture (point cover) and non-ice colour of every analysed frame; "
                        "triangles and numbers mark the frames of interest by rank; ticks below "
                        "are detections per method (cf. paper Fig. 9 right, Fig. 16 left).")
    tick()
    if not tables.has_positions:
        notes.append("No navigation was given, so there are no maps: the time series and the "
                     "frames of interest below still show where in the video to look. Run "
                     "`icemap analyze --nav NAV.csv` to map the dive.")
        return maps, overview, series
    mf = _mapframe(tables)
    f = tables.frames
    if len(tables.anomalies) and "world_x" in tables.anomalies:
        plots.anomaly_map(f, tables.anomalies, assets / "maps" / "anomalies.png",
                          methods=methods, mapframe=mf)
        overview = Figure("assets/maps/anomalies.png",
                          "Unique anomalies at their mean position on the ice, numbered as in "
                          "the tiles and the table; colour = method (thick edge: found by "
                          "several methods).")
    tick()
    plots.texture_map(f, assets / "maps" / "texture.png", mapframe=mf)
    maps.append(Figure("assets/maps/texture.png",
                       "Texture estimate along the trajectory: bright = textured ice "
                       "(platelet, frazil), dark = smooth (first-year); cf. paper Fig. 9."))
    plots.colour_map(f, assets / "maps" / "colour.png", mapframe=mf)
    maps.append(Figure("assets/maps/colour.png",
                       "Non-ice colour along the trajectory: bright = more non-blue pixels "
                       "(green ice, animals); cf. paper Fig. 16."))
    tick()
    for m in methods:
        name = f"detections_{re.sub(r'[^A-Za-z0-9_-]+', '_', m)}.png"
        plots.detection_map(f, tables.detections, assets / "maps" / name, method=m,
                            frame_size=tables.frame_size, mapframe=mf)
        maps.append(Figure(f"assets/maps/{name}",
                           f"Detections by {method_label(m)}: green = frame with a detection, "
                           f"red = none, blue = detections on the ice; cf. paper Fig. 10, 14."))
        tick()
    camera = (tables.run.get("config") or {}).get("camera") or {}
    if camera.get("model", "up") == "up" and {"footprint_w_m", "footprint_h_m"} <= set(f) \
            and f["footprint_w_m"].notna().any():
        plots.footprint_map(f, assets / "maps" / "footprints.png",
                            image_top=camera.get("image_top", "forward"),
                            image_right=camera.get("image_right", "port"), mapframe=mf)
        maps.append(Figure("assets/maps/footprints.png",
                           "Where the camera looked: each frame's footprint on the ice "
                           "(from range to the ice and field of view), coloured by time."))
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
                 max_gallery: int = 24, progress: Progress | None = None) -> Path:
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
    out = tables.out_dir
    work = out / ".report-build"
    try:
        if work.exists():
            shutil.rmtree(work)
        assets = work / "assets"
        assets.mkdir(parents=True)
    except OSError as exc:
        raise OutputError(f"cannot write the report into {out}: {exc.strerror}") from None
    notes: list[str] = []
    maps, overview, series = _make_plots(tables, assets, notes, progress)
    gallery: Gallery = render_frames(tables, assets, prefix="assets", max_gallery=max_gallery,
                                     progress=progress)
    evaluation, evaluation_md = load_evaluation(out)
    truth_fig = None
    tm = _truth_map(truth, out, evaluation)
    if tm is not None:
        shutil.copyfile(tm, assets / "maps" / "truth_map.png")
        truth_fig = Figure("assets/maps/truth_map.png",
                           "Ground truth of the simulated mission (cf. paper Fig. 6).")
    elif truth is not None:
        notes.append(f"No truth_map.png was found beside {Path(truth).name}, so the maps are "
                     f"shown without the truth map.")
    if progress:
        progress("exports", 0, 1)
    exported = _exports.write_exports(tables, thumbs=gallery.anomaly_thumbs)
    if progress:
        progress("exports", 1, 1)
    if not tables.geographic:
        why = ("the positions are in a local metric frame only" if tables.has_positions
               else "the run has no navigation")
        notes.append(f"No anomalies.geojson or anomalies.kml: {why}, and GeoJSON (RFC 7946) "
                     f"and KML need WGS84 longitude/latitude. The anomalies, with their x/y "
                     f"in metres where known, are in anomalies.csv. Give geographic "
                     f"navigation (lat/lon columns, or x/y with nav.crs such as EPSG:3031) to "
                     f"get them.")
    art = Artifacts(maps=maps, overview=overview, truth_map=truth_fig, series=series,
                    gallery=gallery, exports=exported, evaluation=evaluation,
                    evaluation_md=evaluation_md, notes=notes)
    text = render_report(tables, art)
    page = out / "report.html"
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
