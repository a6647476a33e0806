"""The anomalies of the simulated world: what they are, where the default mission puts them, and
how each is drawn into a patch of the world raster (pure numpy/OpenCV, units of world pixels).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from icemap.sim.noise import value_noise

# Albedo of each colour as BGR in 0..1, chosen so that after the water's blue-green attenuation
# at 3.5-4.5 m (render.py) the pixels land on the hue the paper describes (OpenCV 0..179):
# green algae ~50, yellow ~28, orange ~15, orange-yellow ~21, purple ~157 and pink-purple ~160
# (just above the blue band's upper edge 151, as the paper's purple anemones are).
ALBEDO = {
    "green": (0.22, 0.78, 0.50),
    "yellow": (0.10, 0.75, 1.00),
    "orange": (0.08, 0.45, 1.00),
    "orange-yellow": (0.15, 0.60, 1.00),
    "purple": (0.52, 0.13, 1.00),
    "pink": (0.42, 0.18, 1.00),
    "white": (0.97, 0.97, 0.97),    # achromatic animals drawn in colour (the moving fish)
    "grey": (0.55, 0.55, 0.55),
}
COLOR_CLASS = {**{c: "non-blue" for c in ALBEDO}, "white": "achromatic", "black": "achromatic",
               "grey": "achromatic", "ice": "texture-only"}
KINDS = ("algae", "sponge", "anemone", "shrimp", "sea-slug", "crack", "hole", "deformation",
         "white-feature", "sea-star", "fish")
# Kinds drawn by changing the ice's own brightness (they stay ice-coloured or achromatic).
ICE_LIKE = ("crack", "hole", "deformation", "white-feature", "sea-star")


@dataclass(frozen=True)
class AnomalySpec:
    """One anomaly: centre ``(a, b)`` in the mission frame (m), size = diameter or length (m)."""

    id: int
    kind: str
    color: str
    a: float
    b: float
    size_m: float
    angle_deg: float = 0.0
    velocity: tuple = (0.0, 0.0)    # m/s in the mission frame: an animal moving over the ice

    @property
    def moving(self) -> bool:
        return self.velocity != (0.0, 0.0)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"anomaly kind {self.kind!r} is unknown: choose one of "
                             f"{', '.join(KINDS)}")
        if self.color not in COLOR_CLASS:
            raise ValueError(f"anomaly colour {self.color!r} is unknown: choose one of "
                             f"{', '.join(COLOR_CLASS)}")
        if not 1 <= self.id <= 255:
            raise ValueError(f"anomaly id must be in 1..255, got {self.id}")

    @property
    def color_class(self) -> str:
        return COLOR_CLASS[self.color]


# The default mission, as the paper's Fig. 6 and the frame ranges of its Fig. 16 text: 24
# anomalies, 20 of them non-blue. Positions are for the default 48 m x 24 m rectangle (the start
# is the top-left corner, the path runs clockwise seen from below... and from above).
_DEFAULT = [
    # kind, colour, a, b, size, angle
    ("algae", "green", 17.5, 0.3, 2.4, 0),           # top middle, multi-year, frames ~55-90
    ("anemone", "pink", 12.1, -0.1, 0.30, 0),        # anemone group, top mid-left
    ("anemone", "pink", 12.65, -0.7, 0.26, 40),
    ("anemone", "pink", 13.1, 0.25, 0.28, 80),
    ("anemone", "pink", 12.45, 0.6, 0.24, 120),
    ("white-feature", "white", 37.0, 0.6, 0.45, 0),  # first-year after the frazil
    ("shrimp", "orange", 41.0, -0.5, 0.32, 25),
    ("deformation", "ice", 47.6, -3.5, 1.6, 0),      # right side
    ("crack", "ice", 48.3, -9.6, 4.5, 70),           # long straight feature, lower right
    ("shrimp", "orange", 48.9, -16.0, 0.30, -60),
    ("algae", "green", 47.2, -21.6, 2.8, 0),         # bottom right, frames ~280-320
    ("sponge", "yellow", 37.7, -24.4, 0.36, 0),      # yellow and purple pair, ~330-360
    ("sponge", "purple", 36.9, -23.7, 0.36, 0),
    ("sea-slug", "orange-yellow", 28.5, -23.4, 0.42, 15),
    ("sponge", "yellow", 21.2, -24.2, 0.30, 0),      # the group of five, ~400-420
    ("sponge", "yellow", 21.7, -23.6, 0.34, 0),
    ("sponge", "yellow", 22.2, -24.3, 0.28, 0),
    ("sponge", "yellow", 21.6, -24.7, 0.32, 0),
    ("sponge", "yellow", 22.5, -23.8, 0.26, 0),
    ("hole", "black", 16.5, -24.5, 0.5, 0),          # the black feature
    ("sponge", "purple", 12.0, -23.6, 0.36, 0),      # single purple sponge, ~440-460
    ("algae", "green", 2.6, -24.3, 2.6, 0),          # bottom left, platelet, ~460-520
    ("shrimp", "orange", -0.8, -12.0, 0.32, 100),
    ("sponge", "yellow", 0.9, -5.5, 0.36, 0),
]


def default_anomalies(rect_w_m: float = 48.0, rect_h_m: float = 24.0) -> list[AnomalySpec]:
    """The paper-like default anomalies, stretched to a rectangle of other size if asked."""
    sa, sb = rect_w_m / 48.0, rect_h_m / 24.0
    return [AnomalySpec(i + 1, kind, color, a * sa, b * sb, size, angle)
            for i, (kind, color, a, b, size, angle) in enumerate(_DEFAULT)]


# What every preset but ``paper`` adds (ids from 25): white and black anomalies, a crack along the
# left leg that the vehicle follows for ~60 frames, animals that move over the ice, and small
# ones (7-12 cm: 13-23 px at 1280 px wide, near the hue methods' smallest component).
_EXTRA = [
    ("sea-star", "white", 44.6, 0.9, 0.32, 10),      # white sea star on first-year ice
    ("hole", "black", 31.5, -23.0, 0.30, 0),         # black features on first-year ice
    ("hole", "black", 46.8, -13.2, 0.22, 0),
    ("white-feature", "white", 8.0, -23.2, 0.35, 0),  # white lump on platelet ice
    ("crack", "ice", -2.2, -14.0, 12.0, 90),         # a crack along the left leg
    ("sponge", "yellow", 26.0, -24.9, 0.09, 0),      # small ones
    ("anemone", "pink", 33.5, -24.5, 0.10, 0),
    ("hole", "black", 40.5, 0.4, 0.08, 0),
    ("white-feature", "white", 48.6, -6.8, 0.09, 0),
    ("shrimp", "orange", 19.0, -23.6, 0.12, 30),
    ("sea-slug", "orange-yellow", 44.0, -23.5, 0.11, 0),
]
# Moving animals: kind, colour, frame of the mission (of 600) when it is in view, offset from the
# vehicle then (m, mission frame), size, velocity (m/s).
_MOVING = [
    ("shrimp", "orange", 200, (0.8, 0.6), 0.30, (0.0, 0.35)),
    ("fish", "white", 330, (-0.5, -0.4), 0.28, (0.6, -0.2)),
    ("shrimp", "pink", 545, (1.0, 0.0), 0.26, (-0.3, -0.3)),
]


def extra_anomalies(path_at, rect_w_m: float = 48.0, rect_h_m: float = 24.0, *,
                    first_id: int = 25) -> list[AnomalySpec]:
    """The anomalies every preset but ``paper`` adds.

    Parameters
    ----------
    path_at : callable
        ``path_at(share) -> (a, b, t)``: the vehicle's position (m) and time (s) at a share of
        the path, for placing the moving animals where the vehicle will see them.
    """
    sa, sb = rect_w_m / 48.0, rect_h_m / 24.0
    out = [AnomalySpec(first_id + i, kind, color, a * sa, b * sb, size, angle)
           for i, (kind, color, a, b, size, angle) in enumerate(_EXTRA)]
    for kind, color, frame, (da, db), size, (va, vb) in _MOVING:
        a, b, t = path_at(frame / 600)
        angle = math.degrees(math.atan2(-vb, va))  # the body points the way it swims
        out.append(AnomalySpec(first_id + len(out), kind, color, a + da - va * t,
                               b + db - vb * t, size, angle, (va, vb)))
    return out


# --------------------------------------------------------------------------- drawing
def _smooth_periodic(rng: np.random.Generator, theta: np.ndarray, n_terms: int = 5,
                     amplitude: float = 0.2) -> np.ndarray:
    """A random smooth function of the angle, for irregular outlines."""
    out = np.zeros_like(theta)
    for k in range(2, 2 + n_terms):
        out += rng.normal(0, amplitude / k ** 0.8) * np.cos(k * theta + rng.uniform(0, 2 * np.pi))
    return out


def _blob(rng, shape, radius_px, *, irregularity=0.2, soft_px=1.5):
    """Alpha (0..1) of an irregular blob centred in a patch, and its polar coordinates."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    dx, dy = xx - (w - 1) / 2, yy - (h - 1) / 2
    rho = np.hypot(dx, dy)
    theta = np.arctan2(dy, dx)
    edge = radius_px * (1 + _smooth_periodic(rng, theta, amplitude=irregularity))
    alpha = np.clip((edge - rho) / soft_px + 0.5, 0, 1).astype(np.float32)
    return alpha, rho, theta, dx, dy


def _spots(rng, shape, density_px2, r_range_px, value=1.0):
    """A float image of random filled disks (anti-aliased), 0 elsewhere."""
    h, w = shape
    img = np.zeros(shape, np.uint8)
    n = rng.poisson(density_px2 * h * w)
    xs, ys = rng.uniform(0, w, n), rng.uniform(0, h, n)
    rs = rng.uniform(*r_range_px, n)
    for x, y, r in zip(xs, ys, rs):
        cv2.circle(img, (int(x * 16), int(y * 16)), max(int(r * 16), 8), 255, -1, cv2.LINE_AA, 4)
    return img.astype(np.float32) * (value / 255.0)


def patch_shape(spec: AnomalySpec, res: float) -> tuple[int, int]:
    """Square patch (odd side, px) that holds the anomaly whatever its outline and angle."""
    side = int(math.ceil(spec.size_m * 1.5 / res)) + 8
    return side | 1, side | 1


def draw_anomaly(spec: AnomalySpec, res: float, base_b: np.ndarray, base_w: np.ndarray,
                 rng: np.random.Generator):
    """Draw one anomaly into a patch.

    Parameters
    ----------
    spec : AnomalySpec
    res : float
        World raster cell, m.
    base_b, base_w : (h, w) float32
        The ice's brightness and whiteness under the patch (:func:`patch_shape`).
    rng : numpy Generator

    Returns
    -------
    alpha : (h, w) float32
        Coverage 0..1; the anomaly's pixels are those with alpha >= 0.5.
    b, w : (h, w) float32
        Brightness and whiteness inside the anomaly (ice-like kinds), or
    bgr : (h, w, 3) float32 or None
        The anomaly's own colour (0..1) for non-blue kinds (``b``/``w`` then unused).
    """
    shape = base_b.shape
    r_px = spec.size_m / 2 / res
    kind = spec.kind
    b, w, bgr = base_b.copy(), base_w.copy(), None
    if kind == "algae":
        alpha, rho, *_ = _blob(rng, shape, r_px, irregularity=0.28, soft_px=max(1.0, 0.02 / res))
        # algae stain the ice: its own texture shows through, mottled by algal density
        mottle = value_noise(rng, shape, 0.25 / res)
        shade = np.clip(base_b * (0.95 + 0.08 * mottle), 0.25, 1.2)
        bgr = _colour(spec.color, shade, 0.25 * base_w)
    elif kind == "sponge":
        alpha, rho, theta, dx, dy = _blob(rng, shape, r_px, irregularity=0.12,
                                          soft_px=max(1.0, 0.01 / res))
        dome = np.sqrt(np.clip(1 - (rho / max(r_px, 1)) ** 2, 0, 1))
        light = 0.65 + 0.35 * dome + 0.15 * np.clip((-dx - dy) / max(r_px, 1), -1, 1)
        pores = _spots(rng, shape, 1.0 / (0.045 / res) ** 2, (0.006 / res, 0.014 / res))
        bumps = _spots(rng, shape, 1.0 / (0.05 / res) ** 2, (0.008 / res, 0.018 / res))
        shade = light * (1 - 0.65 * pores) * (1 + 0.18 * bumps)
        bgr = _colour(spec.color, shade, np.zeros(shape, np.float32))
    elif kind == "anemone":
        alpha_disc, rho, theta, dx, dy = _blob(rng, shape, r_px * 0.5, irregularity=0.05,
                                               soft_px=1.0)
        tent = np.zeros(shape, np.uint8)
        c = ((shape[1] - 1) / 2, (shape[0] - 1) / 2)
        n_t = 12
        for k in range(n_t):
            ang = 2 * np.pi * k / n_t + rng.uniform(-0.12, 0.12)
            length = r_px * rng.uniform(0.8, 1.0)
            end = (c[0] + length * np.cos(ang), c[1] + length * np.sin(ang))
            cv2.line(tent, (int(c[0] * 16), int(c[1] * 16)), (int(end[0] * 16), int(end[1] * 16)),
                     255, max(2, int(round(0.028 / res))), cv2.LINE_AA, 4)
        tent_a = tent.astype(np.float32) / 255
        alpha = np.maximum(alpha_disc, tent_a)
        ring = np.clip(1 - np.abs(rho - r_px * 0.3) / max(r_px * 0.08, 1), 0, 1)
        # dark tentacles round a lighter disc with a dark mouth: strong corners, as real anemones
        disc = alpha_disc > 0.5
        mouth = np.clip(1 - rho / max(r_px * 0.15, 1), 0, 1)
        shade = np.where(disc, 0.85 + 0.3 * ring - 0.5 * mouth, 0.5).astype(np.float32)
        bgr = _colour(spec.color, shade, np.zeros(shape, np.float32))
    elif kind in ("shrimp", "sea-slug"):
        length = spec.size_m / res
        width = length * (0.22 if kind == "shrimp" else 0.42)
        body = np.zeros(shape, np.uint8)
        c = ((shape[1] - 1) / 2, (shape[0] - 1) / 2)
        cv2.ellipse(body, (int(c[0] * 16), int(c[1] * 16)),
                    (int(length / 2 * 16), int(width / 2 * 16)), spec.angle_deg, 0, 360, 255, -1,
                    cv2.LINE_AA, 4)
        ang = math.radians(spec.angle_deg)
        u = np.array([math.cos(ang), math.sin(ang)])
        extra = np.zeros(shape, np.uint8)
        if kind == "shrimp":
            # antennae and legs: thin lines that give the body its spiky outline
            head = np.array(c) + u * length / 2
            for side in (-1, 1):
                tip = head + length * 0.45 * (u * math.cos(0.5) + side * np.array([-u[1], u[0]])
                                              * math.sin(0.5))
                cv2.line(extra, tuple(int(v * 16) for v in head), tuple(int(v * 16) for v in tip),
                         255, max(1, int(round(0.006 / res))), cv2.LINE_AA, 4)
            for k in range(-2, 3):
                base = np.array(c) + u * length * 0.12 * k
                for side in (-1, 1):
                    n = side * np.array([-u[1], u[0]])
                    tip = base + n * width * 0.95
                    cv2.line(extra, tuple(int(v * 16) for v in base),
                             tuple(int(v * 16) for v in tip), 255,
                             max(1, int(round(0.006 / res))), cv2.LINE_AA, 4)
        alpha = np.maximum(body, extra).astype(np.float32) / 255
        yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float32)
        along = (xx - c[0]) * u[0] + (yy - c[1]) * u[1]
        if kind == "shrimp":
            # segments: darker bands across the body
            shade = 0.8 + 0.2 * np.cos(along / max(length * 0.07, 1) * np.pi)
        else:
            spots = _spots(rng, shape, 1.0 / (0.06 / res) ** 2, (0.008 / res, 0.015 / res))
            shade = 0.85 + 0.25 * spots
        bgr = _colour(spec.color, shade.astype(np.float32), np.zeros(shape, np.float32))
    elif kind == "crack":
        alpha, b = _crack(spec, res, base_b, rng)
        w = base_w * (1 - alpha)
    elif kind == "hole":
        alpha, rho, *_ = _blob(rng, shape, r_px, irregularity=0.18, soft_px=max(1.0, 0.015 / res))
        depth = np.clip(1 - rho / max(r_px, 1), 0, 1)
        b = (0.05 + 0.06 * (1 - depth)).astype(np.float32)
        w = np.zeros(shape, np.float32)
    elif kind == "deformation":
        yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float32)
        dx, dy = xx - (shape[1] - 1) / 2, yy - (shape[0] - 1) / 2
        sigma = r_px / 2
        bump = np.exp(-(dx ** 2 + dy ** 2) / (2 * sigma ** 2))
        slope = -(dx + dy) / (sigma ** 2) * bump * sigma  # directional derivative, unitless
        b = (base_b * (1 + 0.22 * slope)).astype(np.float32)
        alpha = (np.hypot(dx, dy) <= r_px).astype(np.float32)
    elif kind == "sea-star":
        alpha, rho, theta, *_ = _blob(rng, shape, r_px * 0.35, irregularity=0.05, soft_px=1.0)
        arms = r_px * (0.35 + 0.65 * np.clip(np.cos(2.5 * (theta - math.radians(spec.angle_deg))),
                                              0, 1) ** 3)
        alpha = np.maximum(alpha, np.clip((arms - rho) / 1.2 + 0.5, 0, 1)).astype(np.float32)
        b = (1.05 - 0.12 * np.clip(rho / max(r_px, 1), 0, 1)).astype(np.float32)
        w = np.full(shape, 0.95, np.float32)
    elif kind == "fish":
        length = spec.size_m / res
        body = np.zeros(shape, np.uint8)
        c = ((shape[1] - 1) / 2, (shape[0] - 1) / 2)
        cv2.ellipse(body, (int(c[0] * 16), int(c[1] * 16)),
                    (int(length * 0.4 * 16), int(length * 0.11 * 16)), spec.angle_deg, 0, 360,
                    255, -1, cv2.LINE_AA, 4)
        ang = math.radians(spec.angle_deg)
        u = np.array([math.cos(ang), math.sin(ang)])
        n = np.array([-u[1], u[0]])
        tail = np.array(c) - u * length * 0.38
        tri = np.array([tail, tail - u * length * 0.14 + n * length * 0.1,
                        tail - u * length * 0.14 - n * length * 0.1])
        cv2.fillPoly(body, [np.round(tri * 16).astype(np.int32)], 255, cv2.LINE_AA, 4)
        alpha = body.astype(np.float32) / 255
        yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float32)
        across = (xx - c[0]) * n[0] + (yy - c[1]) * n[1]
        shade = (1.0 - 0.35 * np.clip(across / max(length * 0.11, 1), -1, 1)).astype(np.float32)
        bgr = _colour(spec.color, shade, np.zeros(shape, np.float32))
    elif kind == "white-feature":
        alpha, rho, *_ = _blob(rng, shape, r_px, irregularity=0.3, soft_px=max(1.0, 0.01 / res))
        lumps = value_noise(rng, shape, 0.04 / res)
        b = (1.02 + 0.06 * lumps).astype(np.float32)
        w = np.full(shape, 0.95, np.float32)
    else:  # pragma: no cover - KINDS is checked in AnomalySpec
        raise AssertionError(kind)
    return alpha.astype(np.float32), b, w, bgr


def _crack(spec: AnomalySpec, res: float, base_b: np.ndarray, rng: np.random.Generator):
    """A long jagged dark crack with bright broken rims, as a random walk along its angle."""
    shape = base_b.shape
    c = np.array([(shape[1] - 1) / 2, (shape[0] - 1) / 2])
    length = spec.size_m / res
    n_seg = 24
    ang0 = math.radians(spec.angle_deg)
    angles = ang0 + np.cumsum(rng.normal(0, 0.25, n_seg)) * 0.5
    angles -= angles.mean() - ang0
    steps = np.stack([np.cos(angles), np.sin(angles)], 1) * length / n_seg
    pts = np.vstack([[0, 0], np.cumsum(steps, 0)])
    pts += c - (pts[0] + pts[-1]) / 2
    core = np.zeros(shape, np.uint8)
    rim = np.zeros(shape, np.uint8)
    for p, q in zip(pts[:-1], pts[1:]):
        width = max(1, int(round(rng.uniform(0.015, 0.035) / res)))
        cv2.line(core, tuple((p * 16).astype(int)), tuple((q * 16).astype(int)), 255, width,
                 cv2.LINE_AA, 4)
        off = rng.normal(0, 1, 2)
        off = off / (np.linalg.norm(off) + 1e-9) * width
        cv2.line(rim, tuple(((p + off) * 16).astype(int)), tuple(((q + off) * 16).astype(int)),
                 255, max(1, width // 2), cv2.LINE_AA, 4)
    core_a = core.astype(np.float32) / 255
    rim_a = rim.astype(np.float32) / 255 * (1 - core_a)
    b = base_b * (1 - 0.75 * core_a) + 0.25 * rim_a
    alpha = np.maximum(core_a, rim_a)
    return alpha, b.astype(np.float32)


def _colour(color: str, shade: np.ndarray, whiteness: np.ndarray) -> np.ndarray:
    """BGR 0..1 of an albedo lit by ``shade`` and whitened by ``whiteness`` (arrays)."""
    albedo = np.asarray(ALBEDO[color], np.float32)
    wt = whiteness[..., None]
    return (shade[..., None] * ((1 - wt) * albedo + wt * 0.97)).astype(np.float32)
