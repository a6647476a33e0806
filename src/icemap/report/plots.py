"""Maps along the trajectory of one run, as PNGs (paper Fig. 10, 14, 16; the time series are in
:mod:`icemap.report.series`).

Every function takes the run's DataFrames (docs/outputs.md), draws one figure with matplotlib's
Agg backend and writes it to ``path``.  Maps are in the run's local metric frame (x east, y north,
metres, or the declared CRS's grid) with a north arrow and a scale bar; colour bars carry units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # never a GUI: reports are built on servers and in workers

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.collections import EllipseCollection, PolyCollection
from matplotlib.lines import Line2D
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from icemap.report.style import (DPI, NONICE_LABEL, RC_PARAMS, TEXTURE_LABEL, method_colour,
                                 method_label)

_TRACK_COLOUR = "#4d4d4d"
_BLOB_COLOUR = "#1f5fd6"  # paper Fig. 10/14: detections are blue blobs
_DETECTED = "#1a9641"     # paper Fig. 14: green = anomaly detected ...
_NOT_DETECTED = "#d7301f"  # ... red = nothing detected
_DIRECTIONS = {"forward": 0.0, "starboard": 90.0, "aft": 180.0, "port": 270.0}


@dataclass(frozen=True)
class MapFrame:
    """How the run's x/y frame relates to the world.

    ``north_deg`` is the grid angle of true north, clockwise from +y (0 for the local east/north
    frame; the meridian convergence in a projected CRS such as EPSG:3031).
    """

    north_deg: float = 0.0
    xlabel: str = "east (m)"
    ylabel: str = "north (m)"


def _positions(frames: pd.DataFrame) -> pd.DataFrame:
    ok = pd.to_numeric(frames.get("x"), errors="coerce").notna() & \
        pd.to_numeric(frames.get("y"), errors="coerce").notna()
    return frames[ok]


def _nice_length(span: float) -> float:
    """A 1/2/5 x 10^k length close to a fifth of ``span``."""
    if not np.isfinite(span) or span <= 0:
        return 1.0
    target = span / 5
    base = 10 ** math.floor(math.log10(target))
    for m in (5, 2, 1):
        if m * base <= target:
            return m * base
    return base


def _fmt_length(metres: float) -> str:
    if metres >= 1000:
        return f"{metres / 1000:g} km"
    if metres < 1:
        return f"{metres * 100:g} cm"
    return f"{metres:g} m"


_BAND = 0.16  # top share of a map kept free for the north arrow and the scale bar


def _extent(xs, ys) -> tuple[float, float, float, float]:
    """Map limits around the data, with a margin and a free band at the top."""
    xs = np.asarray(xs, float)
    ys = np.asarray(ys, float)
    xs, ys = xs[np.isfinite(xs)], ys[np.isfinite(ys)]
    if not len(xs) or not len(ys):
        return 0.0, 1.0, 0.0, 1.0
    span = max(np.ptp(xs), np.ptp(ys), 1.0)
    pad = 0.05 * span
    x0, x1 = xs.min() - pad, xs.max() + pad
    y0, y1 = ys.min() - pad, ys.max() + pad
    band = max((y1 - y0) * _BAND / (1 - _BAND), 0.1 * (x1 - x0))
    return x0, x1, y0, y1 + band


def _new_map(title: str, mapframe: MapFrame, extent, *, colourbar: bool = True):
    """Figure sized to the map's shape, so there is no empty paper above or beside it."""
    x0, x1, y0, y1 = extent
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    axw = 6.4
    axh = float(np.clip(axw * aspect, 2.6, 7.6))
    if axw * aspect > 7.6:
        axw = 7.6 / aspect if aspect > 0 else axw
        axw = max(axw, 3.2)
    fig = plt.figure(figsize=(axw + 1.3 + (1.3 if colourbar else 0.0), axh + 1.9), dpi=DPI,
                     layout="constrained")
    ax = fig.add_subplot()
    ax.set_title(title)
    ax.set_xlabel(mapframe.xlabel)
    ax.set_ylabel(mapframe.ylabel)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_facecolor("#f5f6f8")
    ax.grid(True, color="white", linewidth=1.0)
    ax.set_axisbelow(True)
    return fig, ax


def _track_handles() -> list:
    """Legend entries of the trajectory and its start and end markers (every map draws them)."""
    return [Line2D([], [], color="#8a8a8a", label="trajectory"),
            Line2D([], [], marker="^", linestyle="none", color="black",
                   markerfacecolor="white", markersize=7, label="start"),
            Line2D([], [], marker="s", linestyle="none", color="black",
                   markerfacecolor="none", markersize=10, label="end")]


def _legend(fig, handles=None, ncol: int = 3) -> None:
    kw = {} if handles is None else {"handles": handles}
    if handles is None:
        handles, _ = fig.axes[0].get_legend_handles_labels()
    if not handles:  # nothing labelled (an empty track): no legend, and no matplotlib warning
        return
    fig.legend(loc="outside lower center", ncol=min(ncol, max(len(handles), 1)), fontsize=8.5,
               frameon=False, **kw)


def _finish_map(fig, ax, mapframe: MapFrame, path: Path) -> Path:
    x0, x1 = ax.get_xlim()
    length = _nice_length(x1 - x0)
    y0, y1 = ax.get_ylim()
    bar = AnchoredSizeBar(ax.transData, length, _fmt_length(length), "upper right",
                          pad=0.4, borderpad=0.5, sep=3, frameon=False,
                          size_vertical=(y1 - y0) * 0.008, fontproperties={"size": 9})
    ax.add_artist(bar)
    _north_arrow(ax, mapframe.north_deg)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _north_arrow(ax, north_deg: float) -> None:
    # Offsets in points are isotropic, so the arrow points north whatever the axes' shape.
    a = math.radians(north_deg)
    dx, dy = math.sin(a), math.cos(a)
    tip = (0.05, 0.965)
    if dy < 0.5:  # a tilted arrow needs room on its side, not below
        tip = (0.06, 0.93)
    ax.annotate("", xy=tip, xycoords="axes fraction", xytext=(-22 * dx, -22 * dy),
                textcoords="offset points",
                arrowprops=dict(arrowstyle="-|>,head_width=0.45,head_length=0.9", color="black",
                                linewidth=1.8, shrinkA=0, shrinkB=0))
    ax.annotate("N", xy=tip, xycoords="axes fraction", xytext=(12 + 3 * dx, -8 - 3 * dy),
                textcoords="offset points", ha="center", va="center", fontsize=11,
                fontweight="bold")


def _track(ax, pos: pd.DataFrame, *, colour=_TRACK_COLOUR, width=1.0, zorder=1, label=None):
    ax.plot(pos["x"], pos["y"], color=colour, linewidth=width, zorder=zorder, label=label)
    if len(pos):
        # The end is a large open square and the start a small filled triangle drawn above it,
        # so a mission that ends where it started shows both (the triangle inside the square).
        ax.plot(pos["x"].iloc[-1], pos["y"].iloc[-1], marker="s", markersize=12, color="black",
                markerfacecolor="none", markeredgewidth=1.4, zorder=6, linestyle="none",
                label="end")
        ax.plot(pos["x"].iloc[0], pos["y"].iloc[0], marker="^", markersize=7, color="black",
                markerfacecolor="white", zorder=7, linestyle="none", label="start")


def value_map(frames: pd.DataFrame, path: str | Path, *, column: str, label: str, title: str,
              cmap: str = "viridis", mapframe: MapFrame = MapFrame(),
              size_by_value: bool = False) -> Path:
    """Trajectory coloured by a per-frame value (Fig. 9: texture; Fig. 16: non-ice colour).

    High values are drawn last so that a few bright frames are not hidden under dull ones;
    with ``size_by_value`` they are also drawn larger (for sparse peaks such as colour).
    """
    path = Path(path)
    pos = _positions(frames)
    with plt.rc_context(RC_PARAMS):
        fig, ax = _new_map(title, mapframe, _extent(pos["x"], pos["y"]))
        _track(ax, pos, colour="#9a9a9a", width=0.8)
        vals = pd.to_numeric(pos[column], errors="coerce")
        order = np.argsort(vals.fillna(-np.inf).to_numpy(), kind="stable")
        p = pos.iloc[order]
        v = vals.iloc[order]
        vmax = float(np.nanmax(v)) if v.notna().any() else 1.0
        cm = matplotlib.colormaps[cmap].with_extremes(bad="#bbbbbb")
        size = 24.0
        if size_by_value and vmax > 0:
            size = 14.0 + 90.0 * np.nan_to_num(v.to_numpy(float)) / vmax
        # A thin dark edge keeps the pale end of the colour scale visible on a light map.
        sc = ax.scatter(p["x"], p["y"], c=v, cmap=cm, vmin=0.0, vmax=max(vmax, 1e-6), s=size,
                        edgecolors="#30303a", linewidths=0.35, zorder=3, plotnonfinite=True)
        cb = fig.colorbar(sc, ax=ax, shrink=0.9, pad=0.02, aspect=30)
        cb.set_label(label)
        _legend(fig)
        return _finish_map(fig, ax, mapframe, path)


def texture_map(frames, path, *, mapframe: MapFrame = MapFrame()) -> Path:
    """Fig. 9: the trajectory coloured by the texture estimate (bright = textured)."""
    return value_map(frames, path, column="texture_pct", label=TEXTURE_LABEL,
                     title="Texture along the trajectory (cf. paper Fig. 9)", cmap="viridis",
                     mapframe=mapframe)


def colour_map(frames, path, *, mapframe: MapFrame = MapFrame()) -> Path:
    """Fig. 16: the trajectory coloured by the non-ice colour estimate (bright = colourful)."""
    return value_map(frames, path, column="nonice_pct", label=NONICE_LABEL,
                     title="Non-ice colour along the trajectory (cf. paper Fig. 16)",
                     cmap="magma", mapframe=mapframe, size_by_value=True)


def _blob_sizes(dets: pd.DataFrame, frames: pd.DataFrame, frame_size, floor_m: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Width and height of each detection on the ice, m (its box scaled by the footprint)."""
    n = len(dets)
    w = np.full(n, floor_m)
    h = np.full(n, floor_m)
    if frame_size and {"footprint_w_m", "footprint_h_m"} <= set(frames.columns):
        fp = frames.set_index("frame")[["footprint_w_m", "footprint_h_m"]]
        fp = fp[~fp.index.duplicated()]
        j = fp.reindex(dets["frame"].to_numpy())
        W, H = frame_size
        bw = (dets["x1"] - dets["x0"]).to_numpy(float) * j["footprint_w_m"].to_numpy(float) / W
        bh = (dets["y1"] - dets["y0"]).to_numpy(float) * j["footprint_h_m"].to_numpy(float) / H
        w = np.where(np.isfinite(bw), np.maximum(bw, floor_m), floor_m)
        h = np.where(np.isfinite(bh), np.maximum(bh, floor_m), floor_m)
    return w, h


def _world(dets: pd.DataFrame, xcol: str = "world_x", ycol: str = "world_y") -> pd.DataFrame:
    if not {xcol, ycol} <= set(dets.columns):
        return dets.iloc[0:0].assign(**{xcol: [], ycol: []})
    ok = pd.to_numeric(dets[xcol], errors="coerce").notna() & \
        pd.to_numeric(dets[ycol], errors="coerce").notna()
    return dets[ok]


def detection_map(frames: pd.DataFrame, detections: pd.DataFrame, path: str | Path, *,
                  method: str, frame_size: tuple[int, int] | None = None,
                  mapframe: MapFrame = MapFrame()) -> Path:
    """Fig. 10 / 14 for one method: trajectory green where it detected, red where not; blobs.

    The blobs sit at the detections' world positions and have their size on the ice (never
    smaller than about 1 % of the map, so single detections stay visible).
    """
    path = Path(path)
    pos = _positions(frames)
    dets = detections[detections["method"] == method]
    hit = pos["frame"].isin(set(dets["frame"]))
    wd = _world(dets)
    extent = _extent(np.r_[pos["x"], wd["world_x"]], np.r_[pos["y"], wd["world_y"]])
    with plt.rc_context(RC_PARAMS):
        fig, ax = _new_map(f"Detections: {method_label(method)}", mapframe, extent,
                           colourbar=False)
        ax.plot(pos["x"], pos["y"], color="#c8c8c8", linewidth=0.6, zorder=1)
        ax.scatter(pos.loc[~hit, "x"], pos.loc[~hit, "y"], s=8, color=_NOT_DETECTED,
                   edgecolors="none", zorder=2)
        ax.scatter(pos.loc[hit, "x"], pos.loc[hit, "y"], s=22, color=_DETECTED,
                   edgecolors="none", zorder=3)
        if len(wd):
            span = max(extent[1] - extent[0], extent[3] - extent[2])
            bw, bh = _blob_sizes(wd, frames, frame_size, floor_m=span * 0.012)
            ax.add_collection(EllipseCollection(
                bw, bh, np.zeros(len(wd)), units="xy",
                offsets=np.c_[wd["world_x"], wd["world_y"]], offset_transform=ax.transData,
                facecolors=_BLOB_COLOUR, edgecolors="#0b2f73", linewidths=0.4, alpha=0.55,
                zorder=4))
        handles = [
            Line2D([], [], marker="o", linestyle="none", color=_DETECTED, markersize=6,
                   label=f"frame with a detection ({int(hit.sum())})"),
            Line2D([], [], marker="o", linestyle="none", color=_NOT_DETECTED, markersize=4,
                   label=f"nothing detected ({int((~hit).sum())})"),
            Line2D([], [], marker="o", linestyle="none", color=_BLOB_COLOUR, alpha=0.6,
                   markersize=9, label=f"detection on the ice ({len(dets)})"),
        ]
        _legend(fig, handles)
        return _finish_map(fig, ax, mapframe, path)


def anomaly_map(frames: pd.DataFrame, anomalies: pd.DataFrame, path: str | Path, *,
                methods: list[str], mapframe: MapFrame = MapFrame(),
                max_labels: int = 60) -> Path:
    """Overview: the trajectory and every unique anomaly, numbered and coloured by method."""
    path = Path(path)
    pos = _positions(frames)
    an = _world(anomalies)
    extent = _extent(np.r_[pos["x"], an["world_x"]], np.r_[pos["y"], an["world_y"]])
    with plt.rc_context(RC_PARAMS):
        title = "Unique anomalies along the trajectory"
        if _unoriented(frames):
            title = "Unique anomalies, at the vehicle's position (no heading)"
        fig, ax = _new_map(title, mapframe, extent, colourbar=False)
        _track(ax, pos, colour="#8a8a8a", width=1.0)
        found = [[m for m in str(v or "").split(";") if m and m != "nan"]
                 for v in (an["methods"] if "methods" in an else [""] * len(an))]
        first = [next((m for m in methods if m in ms), ms[0] if ms else "points")
                 for ms in found]
        kind = pd.DataFrame({
            "first": first, "several": [len(ms) > 1 for ms in found],
            "static": an["static"].fillna(False).astype(bool).to_numpy() if "static" in an
            else False, "x": an["world_x"].to_numpy(float), "y": an["world_y"].to_numpy(float)})
        used = list(dict.fromkeys(first))
        # one scatter per look (method, several, static): 10^5 anomalies are a few calls; the
        # primary's (first in ``methods``) are drawn last, on top
        rank = {m: i for i, m in enumerate(methods)}
        for (m, several, static), g in sorted(
                kind.groupby(["first", "several", "static"], sort=False),
                key=lambda kg: (-rank.get(kg[0][0], len(rank)), kg[0][1], kg[0][2])):
            ax.scatter(g["x"], g["y"], s=120 if several else 80, marker="X" if static else "o",
                       color=method_colour(m), edgecolors="black",
                       linewidths=1.8 if several else 0.6, zorder=5)
        if len(an) <= max_labels:
            _place_labels(fig, ax, an, avoid=pos.iloc[[0, -1]] if len(pos) else pos)
        handles = [Line2D([], [], marker="o", linestyle="none", color=method_colour(m),
                          markeredgecolor="black", markersize=8,
                          label=method_label(m))
                   for m in methods if m in used]
        handles.append(Line2D([], [], marker="o", linestyle="none", color="white",
                              markeredgecolor="black", markeredgewidth=1.8, markersize=9,
                              label="thick edge: found by several methods"))
        if "static" in an and an["static"].astype(bool).any():
            handles.append(Line2D([], [], marker="X", linestyle="none", color="#777777",
                                  markersize=8, label="static (same pixels all run)"))
        handles += _track_handles()
        _legend(fig, handles)
        return _finish_map(fig, ax, mapframe, path)


def _place_labels(fig, ax, an: pd.DataFrame, *, avoid: pd.DataFrame | None = None) -> None:
    """Number the anomalies, moving a label to another side of its marker where it would
    cover an earlier label, a marker or the start/end markers in ``avoid`` (greedy; enough
    for the dozens an overview map shows; with no free side, the least covered one)."""
    fig.canvas.draw()
    px = fig.dpi / 72.0
    offsets = [(7, 6), (7, -15), (-16, 6), (-16, -15), (12, -4), (-22, -4), (-4, 12),
               (-4, -22), (16, 12), (-26, 12), (16, -22), (-26, -22)]
    pts = ax.transData.transform(np.c_[an["world_x"].to_numpy(float),
                                       an["world_y"].to_numpy(float)])
    r = 5.5 * px  # half the size of a marker, points -> pixels
    taken: list[tuple[float, float, float, float]] = [(x - r, y - r, x + r, y + r)
                                                      for x, y in pts]
    if avoid is not None and len(avoid):
        for x, y in ax.transData.transform(np.c_[avoid["x"].to_numpy(float),
                                                 avoid["y"].to_numpy(float)]):
            taken.append((x - 8 * px, y - 8 * px, x + 8 * px, y + 8 * px))

    def overlap(a, b):
        return max(0.0, min(a[2], b[2]) - max(a[0], b[0])) * \
            max(0.0, min(a[3], b[3]) - max(a[1], b[1]))

    for (x, y), aid in zip(pts, an["anomaly_id"]):
        text = str(int(aid))
        w, h = (6.0 * len(text) + 4) * px, 12.0 * px
        best, choice = None, offsets[0]
        for dx, dy in offsets:
            box = (x + dx * px, y + dy * px, x + dx * px + w, y + dy * px + h)
            cover = sum(overlap(box, b) for b in taken)
            if best is None or cover < best:
                best, choice = cover, (dx, dy)
            if cover == 0:
                break
        dx, dy = choice
        taken.append((x + dx * px, y + dy * px, x + dx * px + w, y + dy * px + h))
        ax.annotate(text, ax.transData.inverted().transform((x, y)), xytext=(dx, dy),
                    textcoords="offset points", fontsize=9, fontweight="bold", zorder=7,
                    va="bottom", ha="left",
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))


def footprint_polygons(frames: pd.DataFrame, *, image_top: str = "forward",
                       image_right: str = "port", north_deg: float = 0.0) -> np.ndarray:
    """(N, 4, 2) corners of each frame's footprint on the ice, in map x/y (upward camera).

    The footprint is ``footprint_w_m`` along the direction the image's right side shows and
    ``footprint_h_m`` along the image top's direction (camera.image_top), both turned by the heading.
    """
    x = frames["x"].to_numpy(float)
    y = frames["y"].to_numpy(float)
    w = frames["footprint_w_m"].to_numpy(float)
    h = frames["footprint_h_m"].to_numpy(float)
    heading = frames["heading_deg"].to_numpy(float) if "heading_deg" in frames else \
        np.zeros(len(frames))
    heading = np.where(np.isfinite(heading), heading, 0.0) + north_deg
    top = np.radians(heading + _DIRECTIONS[image_top])
    right = np.radians(heading + _DIRECTIONS[image_right])
    tv = np.stack([np.sin(top), np.cos(top)], axis=-1) * (h / 2)[:, None]
    rv = np.stack([np.sin(right), np.cos(right)], axis=-1) * (w / 2)[:, None]
    c = np.stack([x, y], axis=-1)
    return np.stack([c + tv - rv, c + tv + rv, c - tv + rv, c - tv - rv], axis=1)


def footprint_map(frames: pd.DataFrame, path: str | Path, *, image_top: str = "forward",
                  image_right: str = "port", mapframe: MapFrame = MapFrame(),
                  max_footprints: int = 1500) -> Path:
    """Where the camera looked: each frame's footprint on the ice, coloured by time.

    Long runs are thinned to ``max_footprints`` evenly spaced frames (noted in the title).
    """
    path = Path(path)
    pos = _positions(frames)
    pos = pos[pd.to_numeric(pos.get("footprint_w_m"), errors="coerce").notna()
              & pd.to_numeric(pos.get("footprint_h_m"), errors="coerce").notna()]
    step = max(1, math.ceil(len(pos) / max_footprints))
    shown = pos.iloc[::step]
    polys = footprint_polygons(shown, image_top=image_top, image_right=image_right,
                               north_deg=mapframe.north_deg)
    title = "Camera footprints on the ice"
    if step > 1:
        title += f" (every {step}th frame)"
    if _unoriented(frames):
        title += ", image top to the north (no heading)"
    xs = polys[..., 0].ravel() if len(polys) else pos["x"]
    ys = polys[..., 1].ravel() if len(polys) else pos["y"]
    with plt.rc_context(RC_PARAMS):
        fig, ax = _new_map(title, mapframe, _extent(xs, ys))
        t = shown["time_s"].to_numpy(float)
        coll = PolyCollection(polys, array=t, cmap="cividis", alpha=0.35, edgecolors="face",
                              linewidths=0.3, zorder=2)
        ax.add_collection(coll)
        _track(ax, pos, colour="black", width=0.8, zorder=4)
        cb = fig.colorbar(coll, ax=ax, shrink=0.9, pad=0.02, aspect=30)
        cb.set_label("time since start of video (s)")
        cb.solids.set_alpha(1.0)
        _legend(fig)
        return _finish_map(fig, ax, mapframe, path)


def _unoriented(frames: pd.DataFrame) -> bool:
    """True when no frame has a heading: detections sit at the vehicle's position."""
    return "heading_deg" not in frames or not pd.to_numeric(frames["heading_deg"],
                                                           errors="coerce").notna().any()


_TRUTH_CLASS_COLOURS = {"non-blue": "#d89a00", "achromatic": "#6b6b6b", "texture-only": "#d7301f"}


def truth_map(frames: pd.DataFrame, truth: list[dict], path: str | Path, *,
              anomalies: pd.DataFrame | None = None, mapframe: MapFrame = MapFrame()) -> Path:
    """The simulated mission's ground truth in the frame and extent of the other maps.

    ``truth`` holds one dict per truth anomaly with ``id``, ``kind``, ``color_class``, ``x``,
    ``y`` and ``outline_xy`` (already in the run's x/y); icemap's anomalies, when given, are
    drawn as small dots so the two can be compared.  Seen from above like every other map
    (east to the right), unlike the simulator's own picture, which is seen from below.
    """
    path = Path(path)
    pos = _positions(frames)
    an = _world(anomalies) if anomalies is not None else None
    xs = [pos["x"].to_numpy(float)] + [np.asarray(t["outline_xy"], float)[:, 0] for t in truth
                                       if t.get("outline_xy")]
    ys = [pos["y"].to_numpy(float)] + [np.asarray(t["outline_xy"], float)[:, 1] for t in truth
                                       if t.get("outline_xy")]
    if an is not None and len(an):
        xs.append(an["world_x"].to_numpy(float))
        ys.append(an["world_y"].to_numpy(float))
    extent = _extent(np.concatenate(xs), np.concatenate(ys))
    with plt.rc_context(RC_PARAMS):
        fig, ax = _new_map("Ground truth of the simulated mission (cf. paper Fig. 6)", mapframe,
                           extent, colourbar=False)
        _track(ax, pos, colour="#8a8a8a", width=1.0)
        used = set()
        for t in truth:
            colour = _TRUTH_CLASS_COLOURS.get(t.get("color_class"), "#1f5fd6")
            used.add(t.get("color_class"))
            poly = np.asarray(t.get("outline_xy") or [], float)
            if len(poly) >= 3:
                ax.fill(poly[:, 0], poly[:, 1], facecolor=colour, alpha=0.35, edgecolor=colour,
                        linewidth=1.2, zorder=3)
            else:
                ax.scatter([t["x"]], [t["y"]], s=50, color=colour, zorder=3)
        if an is not None and len(an):
            ax.scatter(an["world_x"], an["world_y"], s=14, color="#1f5fd6", edgecolors="white",
                       linewidths=0.5, zorder=5)
        tr = pd.DataFrame({"anomaly_id": [t["id"] for t in truth],
                           "world_x": [t["x"] for t in truth],
                           "world_y": [t["y"] for t in truth]})
        if len(tr):
            _place_labels(fig, ax, tr, avoid=pos.iloc[[0, -1]] if len(pos) else pos)
        handles = [Line2D([], [], marker="s", linestyle="none", color=c, alpha=0.6,
                          markersize=9, label=f"truth anomaly: {k}")
                   for k, c in _TRUTH_CLASS_COLOURS.items() if k in used]
        if an is not None and len(an):
            handles.append(Line2D([], [], marker="o", linestyle="none", color="#1f5fd6",
                                  markersize=5, label="icemap anomaly"))
        handles += _track_handles()
        _legend(fig, handles)
        return _finish_map(fig, ax, mapframe, path)


def tracks_map(tracks: dict[str, tuple[np.ndarray, np.ndarray]], path: str | Path, *,
               title: str, mapframe: MapFrame = MapFrame()) -> Path:
    """Several tracks on one map (a season's dives), each its own colour, labelled at its start
    (▲) and with its end (□)."""
    xs = np.concatenate([x for x, _y in tracks.values()]) if tracks else np.zeros(0)
    ys = np.concatenate([y for _x, y in tracks.values()]) if tracks else np.zeros(0)
    fig, ax = _new_map(title, mapframe, _extent(xs, ys), colourbar=False)
    colours = plt.get_cmap("tab10" if len(tracks) <= 10 else "tab20")
    for k, (name, (x, y)) in enumerate(tracks.items()):
        ok = np.isfinite(x) & np.isfinite(y)
        x, y = x[ok], y[ok]
        if not len(x):
            continue
        c = colours(k % colours.N)
        ax.plot(x, y, color=c, linewidth=1.3, label=name, zorder=2)
        ax.plot(x[:1], y[:1], marker="^", color="black", markerfacecolor="white",
                markersize=6, zorder=3)
        ax.plot(x[-1:], y[-1:], marker="s", color=c, markerfacecolor="none", markersize=8,
                zorder=3)
        ax.annotate(name, (x[0], y[0]), xytext=(5, 5), textcoords="offset points", fontsize=8,
                    color=c, fontweight="bold")
    _legend(fig, ncol=4)
    return _finish_map(fig, ax, mapframe, Path(path))
