"""``truth_map.png``: the whole world seen from below with ice types, anomalies and the path,
drawn as the paper's Fig. 6.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.transforms import Affine2D

from icemap.io.atomic import atomic_path
from icemap.sim.mission import MissionParams, Trajectory, mission_to_xy
from icemap.sim.world import World

CLASS_COLOURS = {"non-blue": "#ffd21f", "achromatic": "#ffffff", "texture-only": "#ff5a36"}


def draw_truth_map(path: str | Path, world: World, traj: Trajectory, params: MissionParams,
                   *, max_px: int = 2400) -> None:
    """Draw the truth map of a mission to ``path`` (PNG)."""
    h, w = world.shape
    k = min(1.0, max_px / w)
    small = cv2.resize(world.bgr, (max(1, int(w * k)), max(1, int(h * k))),
                       interpolation=cv2.INTER_AREA)
    ice = cv2.resize(world.ice, small.shape[1::-1], interpolation=cv2.INTER_NEAREST)
    cell = world.res / k
    a0, b0 = world.a_min - world.res / 2, world.b_max + world.res / 2
    extent = (a0, a0 + small.shape[1] * cell, b0 - small.shape[0] * cell, b0)

    fig = Figure(figsize=(14, 8.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.06, 0.07, 0.72, 0.86))
    # the raster is in the mission frame; rotate it onto x/y for a non-zero heading
    to_xy = Affine2D().rotate_deg(-params.heading_deg) + ax.transData
    im = ax.imshow(small[..., ::-1], extent=extent, origin="upper", interpolation="bilinear")
    im.set_transform(to_xy)
    cont = ax.contour(np.linspace(extent[0], extent[1], ice.shape[1]),
                      np.linspace(extent[3], extent[2], ice.shape[0]), ice.astype(float),
                      levels=[k + 0.5 for k in range(len(world.ice_types) - 1)],
                      colors="white", linewidths=0.6, alpha=0.6)
    cont.set_transform(to_xy)
    ax.plot(traj.x, traj.y, "-", color="#39ff88", lw=1.2, label="trajectory")
    ax.plot(traj.x[:1], traj.y[:1], "o", color="#39ff88", ms=6)
    step = max(1, len(traj) // 6)
    for i in range(0, len(traj), step):
        ax.annotate(f"{i}", (traj.x[i], traj.y[i]), color="#39ff88", fontsize=7,
                    xytext=(3, 3), textcoords="offset points")
    for a in world.anomalies:
        poly = np.asarray(a["outline_xy"])
        colour = CLASS_COLOURS[a["color_class"]]
        ax.fill(poly[:, 0], poly[:, 1], facecolor="none", edgecolor=colour, lw=1.0)
        ax.annotate(f"{a['id']} {a['kind']}", (a["x"], a["y"]), color=colour, fontsize=6.5,
                    xytext=(4, -9), textcoords="offset points")
    for cls, colour in CLASS_COLOURS.items():
        ax.plot([], [], "s", mfc="none", mec=colour, label=f"anomaly: {cls}")
    xs, ys = mission_to_xy(np.array(extent[:2])[[0, 1, 0, 1]], np.array(extent[2:])[[0, 0, 1, 1]],
                           params.heading_deg)
    ax.set_xlim(max(xs), min(xs))  # seen from below: east is on the left
    ax.set_ylim(min(ys), max(ys))
    ax.set_aspect("equal")
    ax.set_xlabel("x (east, m) - seen from below, east is to the left")
    ax.set_ylabel("y (north, m)")
    n_nb = sum(a["color_class"] == "non-blue" for a in world.anomalies)
    ax.set_title(f"icemap simulate: ground truth, {len(world.anomalies)} anomalies "
                 f"({n_nb} non-blue), {len(traj)} frames, seed {params.seed}")
    ax.plot([], [], "-", color="white", lw=0.6, label="ice-type border")
    leg = ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=True,
                    facecolor="#2b3440", labelcolor="white")
    leg.get_frame().set_edgecolor("#2b3440")
    # ice-type names where each type is largest
    for t, name in enumerate(world.ice_types):
        rows, cols = np.nonzero(ice == t)
        if len(rows):
            r, c = np.median(rows), np.median(cols)
            pa, pb = extent[0] + (c + 0.5) * cell, extent[3] - (r + 0.5) * cell
            x, y = mission_to_xy(pa, pb, params.heading_deg)
            ax.text(float(x), float(y), name, color="white", fontsize=11, ha="center",
                    va="center", alpha=0.85, weight="bold")
    with atomic_path(path) as tmp:
        fig.savefig(str(tmp), bbox_inches="tight", pad_inches=0.15)
