"""Frames of the simulated camera: a crop of the world by icemap's pixel mapping, plus optics.

The crop is exact: pixel (u, v) shows the world at vehicle + f * forward + r * port with
``f = (H/2 - v) * footprint_h / H`` and ``r = (u - W/2) * footprint_w / W`` (docs/inputs.md),
sampled bilinearly from the colour raster and by nearest cell from the label layers, so the
truth masks are the rendered pixels. Then what a real camera adds: blue-green attenuation with
range, uneven lighting and vignetting, an optional vehicle part in a corner, slight blur and
sensor noise (video compression is the writer's libx264).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from icemap.sim.world import World


@dataclass(frozen=True)
class Optics:
    """The camera and water effects of every frame."""

    attenuation_per_m: tuple = (0.02, 0.03, 0.08)   # B, G, R: red fades first
    veil: tuple = (0.55, 0.45, 0.15)                # blue-green backscatter colour
    veil_per_m: float = 0.03
    reference_range_m: float = 4.0                  # lamps give full exposure here
    gain: float = 1.3                               # exposure at the reference range
    vignetting: float = 0.3                         # brightness lost in the corners
    hotspot: float = 0.12                           # extra light of the lamps' offset hot spot
    blur_px_at_1280: float = 0.7                    # Gaussian sigma, scaled with frame width
    lateral_colour: float = 0.0015                  # red magnified, blue shrunk by this share
    read_noise: float = 0.6                         # DN
    shot_noise: float = 0.006                       # DN^2 per DN of signal


@dataclass(frozen=True)
class View:
    """One frame's camera pose in the mission frame."""

    a: float
    b: float
    range_m: float
    footprint_w: float
    footprint_h: float
    time_s: float = 0.0     # for what moves (animals, particles)
    va: float = 0.0         # vehicle velocity in the mission frame, m/s (for motion blur)
    vb: float = 0.0


def world_affine(world: World, view: View, size: tuple[int, int], level: int = 0) -> np.ndarray:
    """2x3 matrix from frame pixel (u, v) to world raster (col, row) at pyramid ``level``."""
    width, height = size
    kx = view.footprint_w / (width * world.res)
    ky = view.footprint_h / (height * world.res)
    col0 = (view.a - world.a_min) / world.res + width / 2 * kx   # at u = 0
    row0 = (world.b_max - view.b) / world.res - height / 2 * ky  # at v = 0
    m = np.array([[-kx, 0.0, col0], [0.0, ky, row0]])
    # cv2.pyrDown centres cell i of a level on cell 2i of the level below
    return m / 2.0 ** level


def vehicle_layer(size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """A vehicle strut and end cap in the bottom-left corner: colour (BGR uint8) and mask (bool)."""
    width, height = size
    s = width / 1280
    col = np.zeros((height, width, 3), np.uint8)
    mask = np.zeros((height, width), np.uint8)
    strut = np.array([[0, height - 150 * s], [260 * s, height], [180 * s, height],
                      [0, height - 70 * s]], np.float64)
    cap = np.array([[0, height - 240 * s], [70 * s, height - 200 * s], [95 * s, height - 90 * s],
                    [0, height - 60 * s]])
    for poly, colour in ((strut, (70, 72, 75)), (cap, (30, 110, 215))):
        pts = np.round(poly).astype(np.int32)
        cv2.fillPoly(mask, [pts], 255)
        cv2.fillPoly(col, [pts], colour)
    # a bolt row on the strut, so the part has a texture of its own
    for k in range(4):
        c = (int((30 + 55 * k) * s), int(height - (120 - 20 * k) * s))
        cv2.circle(col, c, max(1, int(5 * s)), (160, 165, 170), -1)
    return col, mask > 0


class Camera:
    """Renders frames of one size; precomputes what does not change from frame to frame."""

    def __init__(self, world: World, size: tuple[int, int], *, optics: Optics = Optics(),
                 seed: int = 0, vehicle: bool = False):
        self.world, self.size, self.optics, self.seed = world, size, optics, seed
        width, height = size
        yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
        rho2 = ((xx - width / 2) ** 2 + (yy - height / 2) ** 2) / ((width / 2) ** 2
                                                                    + (height / 2) ** 2)
        vig = (1 - optics.vignetting) + optics.vignetting * (1 - rho2) ** 2
        hot = optics.hotspot * np.exp(-(((xx / width - 0.62) / 0.35) ** 2
                                        + ((yy / height - 0.4) / 0.45) ** 2))
        self.light = (vig * (1 + hot) / (1 + optics.hotspot * 0.5)).astype(np.float32)
        self.light3 = np.repeat(self.light[..., None], 3, axis=2)
        self.veil_light3 = np.repeat(np.sqrt(self.light)[..., None], 3, axis=2)
        self.blur = optics.blur_px_at_1280 * width / 1280
        self._bank: np.ndarray | None = None
        if vehicle:
            self.vehicle_bgr, self.vehicle_mask = vehicle_layer(size)
        else:
            self.vehicle_bgr, self.vehicle_mask = None, None

    @property
    def valid(self) -> np.ndarray | None:
        """Valid-pixel mask (True = ice visible), or None without a vehicle part."""
        return None if self.vehicle_mask is None else ~self.vehicle_mask

    def level_for(self, view: View) -> int:
        """Pyramid level whose cells are no smaller than half a frame pixel."""
        px = view.footprint_w / self.size[0]
        ratio = px / self.world.res
        return max(0, int(math.floor(math.log2(ratio)))) if ratio >= 2 else 0

    def labels(self, view: View) -> tuple[np.ndarray, np.ndarray]:
        """Ice type and anomaly id of every frame pixel (nearest world cell)."""
        m = world_affine(self.world, view, self.size)
        flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
        ice = cv2.warpAffine(self.world.ice, m, self.size, flags=flags,
                             borderMode=cv2.BORDER_REPLICATE)
        ids = cv2.warpAffine(self.world.ids, m, self.size, flags=flags,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if self.vehicle_mask is not None:
            ids[self.vehicle_mask] = 0
        return ice, ids

    def clean(self, view: View) -> np.ndarray:
        """The world as the lens sees it, before water, light and sensor (uint8 BGR)."""
        level = self.level_for(view)
        m = world_affine(self.world, view, self.size, level)
        return cv2.warpAffine(self.world.level(level), m, self.size,
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REFLECT)

    def render(self, view: View, frame_index: int) -> np.ndarray:
        """The frame the camera records at ``view`` (uint8 BGR, before compression)."""
        o = self.optics
        img = self.clean(view).astype(np.float32)
        r = view.range_m
        trans = np.exp(-np.asarray(o.attenuation_per_m) * r)
        exposure = o.gain * min(1.25, (o.reference_range_m / r) ** 1.5)
        img = cv2.multiply(cv2.multiply(img, self.light3), tuple(trans * exposure) + (0.0,))
        veil = np.asarray(o.veil) * 255 * (1 - math.exp(-o.veil_per_m * r))
        img = cv2.add(img, cv2.multiply(self.veil_light3, tuple(veil) + (0.0,)))
        if self.vehicle_bgr is not None:
            img[self.vehicle_mask] = self.vehicle_bgr[self.vehicle_mask]
        if self.blur > 0.3:
            img = cv2.GaussianBlur(img, (0, 0), self.blur)
        if o.lateral_colour:
            img = self._lateral_colour(img, o.lateral_colour)
        # signal-dependent sensor noise: sigma^2 = read^2 + shot * signal
        sigma = cv2.sqrt(cv2.add(cv2.multiply(cv2.max(img, 0.0), o.shot_noise),
                                 o.read_noise ** 2))
        img = cv2.add(img, cv2.multiply(self._noise(frame_index), sigma))
        return cv2.convertScaleAbs(cv2.max(img, 0.0))  # rounds and saturates to 0..255

    def _lateral_colour(self, img: np.ndarray, k: float) -> np.ndarray:
        """Lateral chromatic aberration: colour fringes that grow toward the frame's edges."""
        width, height = self.size
        cx, cy = (width - 1) / 2, (height - 1) / 2
        b, g, r = cv2.split(img)
        out = []
        for chan, s in ((b, 1 - k), (r, 1 + k)):
            # inverse map: output pixel p samples the channel at centre + (p - centre) / s
            m = np.array([[1 / s, 0, cx * (1 - 1 / s)], [0, 1 / s, cy * (1 - 1 / s)]])
            out.append(cv2.warpAffine(chan, m, self.size, flags=cv2.INTER_LINEAR,
                                      borderMode=cv2.BORDER_REPLICATE))
        return cv2.merge([out[0], g, out[1]])

    def _noise(self, frame_index: int) -> np.ndarray:
        """Unit Gaussian noise for one frame: a random window of a bank drawn once per camera.

        Drawing 3 x W x H normals per frame would cost as much as the rest of the frame; a
        shifted, flipped window of a larger bank is as good for the algorithms and the eye.
        """
        width, height = self.size
        pad = 97
        if self._bank is None:
            bank_rng = np.random.default_rng([self.seed, 5])
            self._bank = bank_rng.standard_normal((height + pad, width + pad, 3),
                                                  dtype=np.float32)
        rng = np.random.default_rng([self.seed, 6, frame_index])
        dy, dx = rng.integers(0, pad + 1, 2)
        window = self._bank[dy:dy + height, dx:dx + width]
        flip = int(rng.integers(0, 4))
        if flip & 1:
            window = window[::-1]
        if flip & 2:
            window = window[:, ::-1]
        return np.ascontiguousarray(window)
