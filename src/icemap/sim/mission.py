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

ICE_TYPES = ("first-year", "multi-year", "platelet", "frazil")
"""Ice types, in increasing order of texture (paper Table I); the index is the label value."""


@dataclass(frozen=True)
class MissionParams:
    """Everything that decides a simulated mission; the same values give the same files.

    The defaults lay the world out as the paper's Fig. 6 and fly its 600-frame rectangle.
    """

    frames: int = 600
    width_px: int = 1280
    height_px: int = 720
    fps: float = 10.0
    seed: int = 0
    hfov_deg: float = 80.0          # icemap's CameraParams default (SPEC 2)
    vfov_deg: float = 50.0
    range_m: float = 4.0            # mean range camera-to-ice
    range_swing_m: float = 0.4      # the range varies by up to this much either side
    rect_w_m: float = 48.0          # sway leg of the rectangle (to starboard, then back)
    rect_h_m: float = 24.0          # surge leg (aft, then forward back to the start)
    heading_deg: float = 0.0        # constant, clockwise from north
    origin_lat: float = -77.85      # lat/lon of the start (x = y = 0): near McMurdo Station
    origin_lon: float = 166.67
    world_res_m: float = 0.01       # finest world raster cell, m (coarser for small frames)
    vehicle_mask: bool = False
    crf: int = 23                   # libx264 quality (lower = better, larger files)

    def __post_init__(self):
        checks = [
            ("frames", self.frames >= 1, "at least 1"),
            ("width_px", 16 <= self.width_px <= 8192 and self.width_px % 2 == 0,
             "an even number of pixels in 16..8192"),
            ("height_px", 16 <= self.height_px <= 8192 and self.height_px % 2 == 0,
             "an even number of pixels in 16..8192"),
            ("fps", 0 < self.fps <= 240, "in (0, 240]"),
            ("hfov_deg", 0 < self.hfov_deg < 179, "in (0, 179)"),
            ("vfov_deg", 0 < self.vfov_deg < 179, "in (0, 179)"),
            ("range_m", self.range_m > 0, "> 0"),
            ("range_swing_m", 0 <= self.range_swing_m < self.range_m, "in [0, range_m)"),
            ("rect_w_m", self.rect_w_m > 0, "> 0"),
            ("rect_h_m", self.rect_h_m > 0, "> 0"),
            ("origin_lat", -90 < self.origin_lat < 90, "in (-90, 90)"),
            ("origin_lon", -180 <= self.origin_lon <= 180, "in [-180, 180]"),
            ("world_res_m", 0.001 <= self.world_res_m <= 1.0, "in [0.001, 1]"),
            ("crf", 0 <= self.crf <= 51, "in 0..51"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise ConfigError(f"simulate: {name} must be {allowed}, got "
                                  f"{getattr(self, name)!r}")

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
    ``range_swing_m`` (two slow sinusoids).
    """
    n = params.frames
    w, h = params.rect_w_m, params.rect_h_m
    perimeter = 2 * (w + h)
    s = perimeter * (np.arange(n) / (n - 1) if n > 1 else np.zeros(1))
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
    x, y = mission_to_xy(a, b, params.heading_deg)
    fw, fh = footprint(rng, hfov_deg=params.hfov_deg, vfov_deg=params.vfov_deg)
    return Trajectory(time_s=t, a=a, b=b, x=x, y=y, range_m=rng,
                      heading_deg=np.full(n, params.heading_deg % 360.0),
                      footprint_w_m=fw, footprint_h_m=fh)


def pixel_to_mission(u, v, *, a, b, footprint_w, footprint_h, size):
    """Mission-frame position of pixel centre (u, v), by SPEC 2's formula.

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
