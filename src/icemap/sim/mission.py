"""What a simulated mission is: its parameters, the vehicle's trajectory and the camera geometry.

Positions live in the *mission frame*: ``a`` metres to the vehicle's starboard, ``b`` metres
forward (the heading is constant, so this frame is fixed to the world). With the default heading
of 0 (north) ``a`` is east and ``b`` is north, i.e. the mission frame is the local x/y frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from icemap.core.geometry import footprint
from icemap.errors import ConfigError
from icemap.fields import Section as _Section
from icemap.fields import flag as _flag
from icemap.fields import num as _num

# Sources of the values that are icemap's own choice, with the reason.
_HD = "icemap's choice: 720p, a common camera size; the paper's tables use 1600x900"
_CAMERA = "icemap's camera default (docs/configuration.md)"
_SITE = "icemap's choice: near McMurdo Station, where under-ice surveys are flown"


@dataclass(frozen=True)
class MissionParams(_Section):
    """Everything that decides a simulated mission's path and video; the same values give the
    same files.

    The defaults lay the world out as the paper's Fig. 6 and fly its 600-frame rectangle. The
    look of the frames (lamps, water, overlays, ...) is :class:`icemap.sim.config.SimConfig`.
    """

    section = "mission"
    frames: int = _num(600, 1, None, integer=True, source="paper Fig. 9",
                       doc="frames of the mission (the rectangle is flown once in this many)")
    width_px: int = _num(1280, 16, 8192, integer=True, source=_HD,
                         doc="frame width, px (even)")
    height_px: int = _num(720, 16, 8192, integer=True, source=_HD,
                          doc="frame height, px (even)")
    fps: float = _num(10.0, 0.0, 240.0, lo_open=True,
                      source="icemap's choice: the 600-frame rectangle in one minute",
                      doc="frame rate")
    seed: int = _num(0, 0, None, integer=True, source="icemap's choice: any fixed value",
                     doc="random seed: the same seed gives the same mission")
    hfov_deg: float = _num(80.0, 0.0, 179.0, lo_open=True, source=_CAMERA,
                           doc="horizontal field of view, degrees (icemap's camera default)")
    vfov_deg: float = _num(50.0, 0.0, 179.0, lo_open=True, source=_CAMERA,
                           doc="vertical field of view, degrees")
    range_m: float = _num(4.0, 0.0, None, lo_open=True, source="paper IV",
                          doc="mean range camera-to-ice, m")
    range_swing_m: float = _num(
        0.4, 0.0, None,
        source="icemap's choice: a vehicle holding depth under uneven ice",
                                doc="the range varies by up to this much either side, m")
    rect_w_m: float = _num(48.0, 0.0, None, lo_open=True, source="paper Fig. 6",
                           doc="sway leg of the rectangle (to starboard, then back), m")
    rect_h_m: float = _num(24.0, 0.0, None, lo_open=True, source="paper Fig. 6",
                           doc="surge leg (aft, then forward back to the start), m")
    heading_deg: float = _num(0.0, source="icemap's choice: north-up maps, as the paper's",
                              doc="constant heading, degrees clockwise from north")
    origin_lat: float = _num(-77.85, -90.0, 90.0, source=_SITE,
                             doc="latitude of the start (x = y = 0): near McMurdo Station")
    origin_lon: float = _num(166.67, -180.0, 180.0, source=_SITE,
                             doc="longitude of the start")
    world_res_m: float = _num(0.01, 0.001, 1.0,
                              source="icemap's choice: the textures' finest detail",
                              doc="finest world raster cell, m (coarser for small frames)")
    vehicle_mask: bool = _flag(False, source="icemap's choice: off, as in the paper's mission",
                               doc="draw a vehicle strut into the bottom-left corner and write "
                                   "vehicle_mask.png")
    crf: int = _num(23, 0, 51, integer=True, source="libx264's default",
                    doc="libx264 quality (lower = better and larger files)")
    keyint: int = _num(0, 0, 10_000, integer=True, source="x264's default is 250",
                       doc="frames between keyframes; 0 = one every 2 s (today's videos)")
    hover_s: float = _num(0.0, 0.0, None,
                          source="icemap's choice: off, as in the paper's mission",
                          doc="the vehicle stops and holds still this long, s (a hovering ROV, "
                              "a buoy's fixed view): what is under it keeps still in the "
                              "picture; the path is flown in the frames left")
    hover_at: float = _num(0.5, 0.0, 1.0, source="icemap's choice: half-way",
                           doc="where on the path it stops, share of the path")

    def _check_relations(self) -> None:
        for name in ("width_px", "height_px"):
            if getattr(self, name) % 2:
                raise ConfigError(f"mission.{name} must be an even number of pixels, got "
                                  f"{getattr(self, name)}")
        if self.range_swing_m >= self.range_m:
            raise ConfigError(f"mission.range_swing_m must be below range_m "
                              f"({self.range_m}), got {self.range_swing_m}")

    @property
    def size(self) -> tuple[int, int]:
        """Frame size as (W, H)."""
        return self.width_px, self.height_px

    @property
    def range_min(self) -> float:
        return self.range_m - self.range_swing_m

    @property
    def range_max(self) -> float:
        return self.range_m + self.range_swing_m

    @property
    def duration_s(self) -> float:
        return self.frames / self.fps


@dataclass(frozen=True)
class Trajectory:
    """Vehicle poses, one per frame; ``a``, ``b`` in the mission frame, ``x``, ``y`` east/north."""

    time_s: np.ndarray
    a: np.ndarray
    b: np.ndarray
    x: np.ndarray
    y: np.ndarray
    range_m: np.ndarray
    heading_deg: np.ndarray
    footprint_w_m: np.ndarray
    footprint_h_m: np.ndarray

    def __len__(self) -> int:
        return len(self.time_s)


def mission_to_xy(a, b, heading_deg: float):
    """Mission-frame (starboard, forward) metres to local (east, north) metres."""
    h = math.radians(heading_deg)
    # forward = (sin h, cos h) in (east, north); starboard = (cos h, -sin h)
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    return a * math.cos(h) + b * math.sin(h), -a * math.sin(h) + b * math.cos(h)


def trajectory(params: MissionParams) -> Trajectory:
    """The paper's path: a rectangle of sway and surge at constant heading, back to the start.

    The vehicle starts at the mission origin, sways ``rect_w_m`` to starboard, surges
    ``rect_h_m`` aft, sways back to port and surges forward to the start, at constant speed; the
    last frame is at the start again. The range to the ice drifts smoothly by up to
    ``range_swing_m`` (two slow sinusoids). With ``hover_s`` the vehicle stops at ``hover_at``
    of the path and holds its pose and range that long.
    """
    n = params.frames
    w, h = params.rect_w_m, params.rect_h_m
    perimeter = 2 * (w + h)
    hold = min(int(round(params.hover_s * params.fps)), max(n - 2, 0))
    flown = n - hold
    s = perimeter * (np.arange(flown) / (flown - 1) if flown > 1 else np.zeros(1))
    if hold:
        # The vehicle stops at hover_at of the path and holds still (range too) for hold frames.
        at = int(np.searchsorted(s, params.hover_at * perimeter))
        s = np.concatenate([s[:at], np.full(hold, params.hover_at * perimeter), s[at:]])
    corners_s = np.array([0.0, w, w + h, 2 * w + h, perimeter])
    corners_a = np.array([0.0, w, w, 0.0, 0.0])
    corners_b = np.array([0.0, 0.0, -h, -h, 0.0])
    a = np.interp(s, corners_s, corners_a)
    b = np.interp(s, corners_s, corners_b)
    t = np.arange(n) / params.fps
    swing = params.range_swing_m
    rng = 0.7 * swing * np.sin(2 * np.pi * t / 23.0) + 0.3 * swing * np.sin(
        2 * np.pi * t / 7.7 + 1.0)
    rng = params.range_m + rng
    if hold:
        rng[at:at + hold] = rng[at]
    x, y = mission_to_xy(a, b, params.heading_deg)
    fw, fh = footprint(rng, hfov_deg=params.hfov_deg, vfov_deg=params.vfov_deg)
    return Trajectory(time_s=t, a=a, b=b, x=x, y=y, range_m=rng,
                      heading_deg=np.full(n, params.heading_deg % 360.0),
                      footprint_w_m=fw, footprint_h_m=fh)


def pixel_to_mission(u, v, *, a, b, footprint_w, footprint_h, size):
    """Mission-frame position of pixel centre (u, v), by icemap's mapping (docs/inputs.md).

    ``f = (H/2 - v) * footprint_h / H`` forward and ``r = (u - W/2) * footprint_w / W`` toward
    the image's right side, which shows port (default mounting, upward camera): port is
    ``-a`` in the mission frame.
    """
    width, height = size
    f = (height / 2 - np.asarray(v, float)) * footprint_h / height
    r = (np.asarray(u, float) - width / 2) * footprint_w / width
    return a - r, b + f


def mission_to_pixel(pa, pb, *, a, b, footprint_w, footprint_h, size):
    """Inverse of :func:`pixel_to_mission`: pixel (u, v) of a mission-frame position."""
    width, height = size
    u = width / 2 - (np.asarray(pa, float) - a) * width / footprint_w
    v = height / 2 - (np.asarray(pb, float) - b) * height / footprint_h
    return u, v
