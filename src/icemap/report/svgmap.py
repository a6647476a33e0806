"""The report's interactive map: the track, footprints and anomalies as inline SVG in metres.

SVG user units are metres of the run's x/y frame with y flipped (SVG's y grows downwards), so
the map has the orientation and scale of the PNG maps; the page's script pans and zooms by
changing the ``viewBox`` and keeps markers a constant size on screen.  No tiles, no network.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from icemap.report.plots import MapFrame, footprint_polygons
from icemap.report.style import method_colour
from icemap.io.tables import RunTables

MAX_TRACK_POINTS = 4000
MAX_FOOTPRINTS = 400


def _fmt(v: float) -> str:
    return f"{v:.3f}".rstrip("0").rstrip(".")


def interactive_map(tables: RunTables, methods: list[str], mapframe: MapFrame = MapFrame(),
                    *, marked: set[int] | None = None) -> dict[str, Any] | None:
    """Template data for the SVG map, or None without positions.

    ``marked``: the anomaly ids to draw as markers (default: every one). The report passes the
    anomalies with a tile (the tile budget), so a dive of 10^5 anomalies keeps a map the browser
    can pan; ``anomalies.png`` shows every one.
    """
    f = tables.frames
    if not tables.has_positions:
        return None
    x = pd.to_numeric(f["x"], errors="coerce").to_numpy(float)
    y = pd.to_numeric(f["y"], errors="coerce").to_numpy(float)
    ok = np.isfinite(x) & np.isfinite(y)
    fx, fy = x[ok], y[ok]
    a = tables.anomalies

    def column(name):
        if name not in a:
            return np.full(len(a), np.nan)
        return pd.to_numeric(a[name], errors="coerce").to_numpy(float)

    ax, ay = column("world_x"), column("world_y")
    polys = np.zeros((0, 4, 2))
    camera = (tables.run.get("config") or {}).get("camera") or {}
    fp = f[ok]
    if camera.get("model", "up") == "up" and {"footprint_w_m", "footprint_h_m"} <= set(f):
        good = np.isfinite(pd.to_numeric(fp["footprint_w_m"], errors="coerce").to_numpy(float))
        if "heading_deg" in fp:  # without a heading the footprint's turn is unknown
            good &= np.isfinite(pd.to_numeric(fp["heading_deg"], errors="coerce").to_numpy(float))
        fp = fp[good]
        step = max(1, math.ceil(len(fp) / MAX_FOOTPRINTS))
        if len(fp):
            polys = footprint_polygons(fp.iloc[::step],
                                       image_top=camera.get("image_top", "forward"),
                                       image_right=camera.get("image_right", "port"),
                                       north_deg=mapframe.north_deg)
    allx = np.r_[fx, ax[np.isfinite(ax)], polys[..., 0].ravel()]
    ally = np.r_[fy, ay[np.isfinite(ay)], polys[..., 1].ravel()]
    span = max(float(np.ptp(allx)), float(np.ptp(ally)), 1.0)
    pad = 0.04 * span
    x0, x1 = float(allx.min()) - pad, float(allx.max()) + pad
    y0, y1 = float(ally.min()) - pad, float(ally.max()) + pad

    def pt(px, py):
        return f"{_fmt(px - x0)},{_fmt(y1 - py)}"

    step = max(1, math.ceil(len(fx) / MAX_TRACK_POINTS))
    idx = np.r_[np.arange(0, len(fx), step), len(fx) - 1] if len(fx) else np.zeros(0, int)
    track = " ".join(pt(fx[i], fy[i]) for i in idx)
    footprints = [" ".join(pt(cx, cy) for cx, cy in poly) for poly in polys]
    rank = {m: i for i, m in enumerate(methods)}
    marks = []
    for i, r in enumerate(a.to_dict("records")):
        if not (np.isfinite(ax[i]) and np.isfinite(ay[i])):
            continue
        if marked is not None and int(r["anomaly_id"]) not in marked:
            continue
        ms = [m for m in str(r.get("methods") or "").split(";") if m and m != "nan"]
        ms.sort(key=lambda m: rank.get(m, len(rank)))
        marks.append(dict(key=f"a:{int(r['anomaly_id'])}", id=int(r["anomaly_id"]),
                          method=ms[0] if ms else "",
                          x=_fmt(ax[i] - x0), y=_fmt(y1 - ay[i]),
                          colour=method_colour(ms[0]) if ms else "#777777",
                          several=len(ms) > 1, methods=", ".join(ms),
                          t=r.get("best_time_s")))
    # drawn in reverse order of method, then id: the primary's (first) anomalies on top, and
    # the lowest id of a place labelled first
    marks.sort(key=lambda m: (-rank.get(m["method"], len(rank)), -m["id"]))
    foi = []
    for r in tables.foi.to_dict("records"):
        px, py = r.get("x"), r.get("y")
        try:
            px, py = float(px), float(py)
        except (TypeError, ValueError):
            continue
        if math.isfinite(px) and math.isfinite(py):
            foi.append(dict(key=f"f:{int(r['frame'])}", rank=int(r["rank"]),
                            x=_fmt(px - x0), y=_fmt(y1 - py)))
    start = pt(fx[0], fy[0]).split(",") if len(fx) else None
    end = pt(fx[-1], fy[-1]).split(",") if len(fx) else None
    return dict(width=_fmt(x1 - x0), height=_fmt(y1 - y0), track=track,
                footprints=footprints, anomalies=marks, foi=foi, start=start, end=end,
                north_deg=round(mapframe.north_deg, 2), xlabel=mapframe.xlabel,
                legend=[dict(method=m, colour=method_colour(m)) for m in methods],
                n_marked=len(marks), n_anomalies=int((np.isfinite(ax) & np.isfinite(ay)).sum()))
