"""GeoTIFF rasters of a run for GIS tools: per-cell means of the frame values over the footprints.

Each frame's footprint on the ice (:func:`icemap.report.plots.footprint_polygons`) is burnt into a
grid in the run's CRS; a cell's value is the mean over the frames whose footprint covers its
centre, and ``coverage`` counts those frames.  Cells no frame saw are NaN (the nodata value), so
QGIS and rasterio show them as transparent.

Written to ``OUT/maps/<name>.tif`` (float32, NaN nodata, one band, north-up grid of the CRS)
whenever the run's positions are in a known CRS: a geographic run's local azimuthal-equidistant
frame, or a declared projected CRS such as EPSG:3031.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from icemap.errors import OutputError
from icemap.io.atomic import atomic_path
from icemap.report.plots import footprint_polygons
from icemap.io.tables import RunTables

log = logging.getLogger(__name__)

# name -> (frames.csv column, band description); coverage is counted, not a column
RASTERS = {
    "texture_pct": ("texture_pct", "texture: point cover, % of valid image area"),
    "nonice_pct": ("nonice_pct", "non-ice colour, % of valid image area"),
    "colour_novelty_pct": ("colour_novelty_pct",
                           "adaptive method: colour novelty, % of valid pixels"),
}
COVERAGE = "coverage"
MAX_CELLS = 25_000_000  # 100 MB of float32 per raster: a finer grid is refused


@dataclass(frozen=True)
class Grid:
    """A north-up grid in the run's CRS: top-left corner, cell size and shape."""

    x0: float  # west edge, CRS units
    y1: float  # north edge
    cell: float
    width: int
    height: int

    @property
    def transform(self):
        from affine import Affine

        return Affine(self.cell, 0.0, self.x0, 0.0, -self.cell, self.y1)

    def to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """Map x/y to (column, row) as floats, cell corners at integers."""
        return np.stack([(xy[..., 0] - self.x0) / self.cell, (self.y1 - xy[..., 1]) / self.cell],
                        axis=-1)


def default_cell(frames: pd.DataFrame) -> float:
    """A quarter of the median footprint's short side (4 cells across the narrowest view)."""
    w = pd.to_numeric(frames.get("footprint_w_m"), errors="coerce")
    h = pd.to_numeric(frames.get("footprint_h_m"), errors="coerce")
    short = np.nanmedian(np.minimum(w.to_numpy(float), h.to_numpy(float)))
    return float(short) / 4 if np.isfinite(short) and short > 0 else 1.0


def raster_crs(tables: RunTables) -> str | None:
    """The CRS the run's x/y are in, or None when they are in an undeclared local frame."""
    crs = tables.coordinates.get("crs")
    return str(crs) if crs and tables.geographic else None


def _footprinted(tables: RunTables) -> pd.DataFrame:
    """Frames whose footprint is known: position, size and heading (its turn on the ice)."""
    f = tables.frames
    need = ("x", "y", "footprint_w_m", "footprint_h_m", "heading_deg")
    if not set(need) <= set(f.columns):
        return f.iloc[0:0]
    ok = np.ones(len(f), bool)
    for c in need:
        ok &= np.isfinite(pd.to_numeric(f[c], errors="coerce").to_numpy(float))
    return f[ok]


def grid_for(polys: np.ndarray, cell: float) -> Grid:
    """The grid of ``cell`` aligned on multiples of ``cell`` that holds every polygon."""
    xs, ys = polys[..., 0], polys[..., 1]
    x0 = math.floor(np.min(xs) / cell) * cell
    y1 = math.ceil(np.max(ys) / cell) * cell
    width = max(1, math.ceil((np.max(xs) - x0) / cell))
    height = max(1, math.ceil((y1 - np.min(ys)) / cell))
    return Grid(x0=x0, y1=y1, cell=cell, width=width, height=height)


def accumulate(polys: np.ndarray, values: dict[str, np.ndarray], grid: Grid
               ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Per-cell means of each value over the polygons covering the cell centre, and the count.

    A frame whose value is NaN adds to the coverage count but not to that value's mean.
    """
    shape = (grid.height, grid.width)
    count = np.zeros(shape, np.int32)
    sums = {k: np.zeros(shape, np.float64) for k in values}
    ns = {k: np.zeros(shape, np.int32) for k in values}
    # cv2.fillPoly fills the pixels whose centres are inside; shift so pixel centres are cells'.
    shift = 4
    pix = np.round((grid.to_pixel(polys) - 0.5) * (1 << shift)).astype(np.int32)
    mask = np.zeros(shape, np.uint8)
    for i, p in enumerate(pix):
        c0, r0 = np.maximum(p.min(axis=0) >> shift, 0)
        c1, r1 = np.minimum((p.max(axis=0) >> shift) + 2, (grid.width, grid.height))
        if c1 <= c0 or r1 <= r0:
            continue
        sub = mask[r0:r1, c0:c1]
        sub[:] = 0
        local = p - np.array([c0, r0], np.int32) * (1 << shift)
        cv2.fillPoly(sub, [local], 1, lineType=cv2.LINE_8, shift=shift)
        hit = sub.astype(bool)
        count[r0:r1, c0:c1] += hit
        for k, v in values.items():
            if np.isfinite(v[i]):
                sums[k][r0:r1, c0:c1][hit] += v[i]
                ns[k][r0:r1, c0:c1] += hit
    means = {}
    for k in values:
        with np.errstate(invalid="ignore", divide="ignore"):
            means[k] = np.where(ns[k] > 0, sums[k] / np.maximum(ns[k], 1), np.nan)
    return means, count


def write_rasters(tables: RunTables, folder: Path, *, cell_m: float | None = None
                  ) -> dict[str, Path]:
    """Write the GeoTIFFs of ``tables`` into ``folder``; return their paths by name.

    Nothing is written (an empty dict) when the run has no footprints or no CRS; a stale
    GeoTIFF from an earlier build is removed then.
    """
    crs = raster_crs(tables)
    f = _footprinted(tables)
    stale = {p.stem: p for p in folder.glob("*.tif")} if folder.is_dir() else {}
    camera = (tables.run.get("config") or {}).get("camera") or {}
    if crs is None or not len(f) or camera.get("model", "up") != "up":
        for p in stale.values():
            p.unlink(missing_ok=True)
        return {}
    import rasterio
    from rasterio.errors import CRSError

    cell = float(cell_m) if cell_m else default_cell(f)
    polys = footprint_polygons(f, image_top=camera.get("image_top", "forward"),
                               image_right=camera.get("image_right", "port"),
                               north_deg=_grid_north(tables, f))
    grid = grid_for(polys, cell)
    if grid.width * grid.height > MAX_CELLS:
        raise OutputError(f"a {cell:g} m raster cell gives a {grid.width} x {grid.height} grid: "
                          f"set a larger [report] raster_cell_m")
    values = {name: pd.to_numeric(f[col], errors="coerce").to_numpy(float)
              for name, (col, _) in RASTERS.items() if col in f}
    means, count = accumulate(polys, values, grid)
    layers = {name: (means[name], RASTERS[name][1]) for name in means}
    layers[COVERAGE] = (np.where(count > 0, count, np.nan),
                        "frames whose footprint covers the cell")
    folder.mkdir(parents=True, exist_ok=True)
    written = {}
    profile = dict(driver="GTiff", width=grid.width, height=grid.height, count=1,
                   dtype="float32", nodata=float("nan"), transform=grid.transform,
                   compress="deflate", predictor=3, tiled=grid.width >= 256 and
                   grid.height >= 256)
    try:
        rcrs = rasterio.crs.CRS.from_user_input(crs)
    except CRSError as exc:
        log.warning("no GeoTIFFs: run.json's CRS %r is not usable (%s)", crs, exc)
        return {}
    for name, (data, desc) in layers.items():
        path = folder / f"{name}.tif"
        with atomic_path(path) as tmp, rasterio.open(tmp, "w", crs=rcrs, **profile) as dst:
            dst.write(data.astype(np.float32), 1)
            dst.set_band_description(1, desc)
            dst.update_tags(cell_m=f"{cell:g}", source="icemap")
        written[name] = path
        stale.pop(name, None)
    for p in stale.values():
        p.unlink(missing_ok=True)
    return written


def _grid_north(tables: RunTables, frames: pd.DataFrame) -> float:
    """Grid angle of north: headings are from true north, the grid's +y may not be."""
    from icemap.report import _mapframe  # the footprint map turns them the same way

    return _mapframe(tables).north_deg
