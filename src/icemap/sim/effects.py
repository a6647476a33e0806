"""The effects of the presets: lamps, murky water, particles, overlays, vehicle parts, camera
artefacts, and animals moving over the ice (:class:`EffectsCamera`).

The ``paper`` preset renders with :class:`icemap.sim.render.Camera` alone, as before; every
other preset renders with :class:`EffectsCamera`, which runs the same steps with the effects of a
:class:`~icemap.sim.config.SimConfig` added where a real camera adds them:

1. the world crop, with moving animals composited at their position of the moment;
2. light: the lamps' cone (hot spot, fall-off with range, warm colour, vignetting down to dark
   corners) plus blue-green ambient light through the ice, or the paper's even light;
3. water: the paper's attenuation and veil, plus turbidity (contrast falls as exp(-c k r) per
   channel, the lost contrast turning into a blue-green haze) that varies along the track;
4. particles in the water (marine snow, bubbles) and the vehicle part in view;
5. auto-exposure (a gain that follows the scene's brightness with a time constant);
6. optics: blur, soft focus, motion blur along the motion, chromatic fringes; sensor noise;
   a Bayer mosaic and demosaic, the camera's sharpening;
7. burned-in title, timestamp and caption, drawn last (identical pixels in every frame).

Each step also says which pixels a detector must not flag (:meth:`EffectsCamera.do_not_flag`).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from icemap.sim.config import SimConfig
from icemap.sim.render import Camera, Optics, View, world_affine
from icemap.sim.world import World

# Lamp colour (BGR multipliers) at warmth 1: a 2700 K halogen lamp relative to daylight.
_WARM = np.array([0.55, 0.92, 1.35], np.float32)
# Ambient daylight through the ice: teal-green, as the WARM buoys' under-ice frames (hue 84-96);
# on blue ice after the water it reads hue ~80, just outside the paper's blue band 82..151, which
# is where the vignetted corners of lamp-lit footage sit. Mean 1, as the lamps' colour.
_AMBIENT = np.array([0.42, 1.0, 0.32], np.float32) / np.float32(1.74 / 3)
# Colour of the backscatter haze (BGR 0..1): the blue-green of the light in the water, lamps
# or not. A haze of the lamps' own warm colour was tried: it turned the lamp-lit plain ice of
# `hard` 90-97 % "non-ice" by the paper's hue rule, where the real lamp-lit AUV clip reads 23-41 %
# (with this colour: 14-49 %).
_HAZE = np.array([0.62, 0.60, 0.32], np.float32)
_TURBIDITY_PERIOD_S = 37.0


class EffectsCamera(Camera):
    """A :class:`Camera` with the effects of ``sim`` (see the module docstring)."""

    def __init__(self, world: World, size: tuple[int, int], sim: SimConfig, *,
                 optics: Optics = Optics(), seed: int = 0, fps: float = 10.0,
                 frames: int = 600):
        m = sim.mission
        super().__init__(world, size, optics=optics, seed=seed, vehicle=m.vehicle_mask)
        self.sim, self.fps, self.frames = sim, fps, frames
        width, height = size
        self.scale = width / 1280
        lp = sim.lamps
        if lp.enabled:
            self.lamp, self.lamp_total = lamp_field(size, lp)
            colour = (1 - lp.warmth) + lp.warmth * _WARM
            self.lamp_colour = colour / colour.mean()
            self.lamp3 = np.repeat(self.lamp[..., None], 3, axis=2)
            self.lamp_veil3 = np.repeat(np.sqrt(self.lamp_total / self.lamp_total.max())
                                        [..., None], 3, axis=2)
            self.haze3 = self.lamp_veil3 * _HAZE
        else:
            self.haze3 = self.veil_light3 * _HAZE
        self._algae_u8 = None if world.algae is None else world.algae.astype(np.uint8)
        self._sprite_cache: dict = {}
        # vehicle parts: the paper's strut (mission.vehicle_mask) and the overlay's part
        part = sim.overlay.vehicle_part
        if part != "none":
            col, mask = vehicle_part_layer(size, part)
            if self.vehicle_mask is None:
                self.vehicle_bgr, self.vehicle_mask = col, mask
            else:
                self.vehicle_bgr = np.where(mask[..., None], col, self.vehicle_bgr)
                self.vehicle_mask = self.vehicle_mask | mask
        ov = sim.overlay
        self.title = TextLayer(size, ov.title, (int(24 * self.scale), int(48 * self.scale)),
                               1.0 * self.scale) if ov.title else None
        self.caption = TextLayer(size, ov.caption, (int(24 * self.scale),
                                                     int(height - 40 * self.scale)),
                                 0.9 * self.scale) if ov.caption else None
        self._stamp: tuple[int, TextLayer] | None = None
        self._log_gain: float | None = None
        self._last_frame = -2
        self._particles_mask: np.ndarray | None = None
        self._particles_frame = -1

    # ------------------------------------------------------------------ labels
    def labels(self, view: View) -> tuple[np.ndarray, np.ndarray]:
        ice, ids = super().labels(view)
        for sp in self.world.sprites:
            got = self._sprite_patch(sp, view)
            if got is not None:
                (x0, y0, x1, y1), alpha, _ = got
                sub = ids[y0:y1, x0:x1]
                sub[alpha >= 0.5] = sp.spec.id
        if self.vehicle_mask is not None:
            ids[self.vehicle_mask] = 0
        return ice, ids

    def algae(self, view: View) -> np.ndarray | None:
        """Algal background of every frame pixel (False under anomalies and vehicle parts)."""
        if self.world.algae is None:
            return None
        m = world_affine(self.world, view, self.size)
        out = cv2.warpAffine(self._algae_u8, m, self.size,
                             flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0
        for sp in self.world.sprites:
            got = self._sprite_patch(sp, view)
            if got is not None:
                (x0, y0, x1, y1), alpha, _ = got
                out[y0:y1, x0:x1] &= alpha < 0.5
        if self.vehicle_mask is not None:
            out &= ~self.vehicle_mask
        return out

    def static_do_not_flag(self) -> dict[str, np.ndarray]:
        """Regions that hold in every frame: title, vehicle parts, the lamps' lit region."""
        out = {}
        if self.title is not None:
            out["overlay"] = self.title.full_mask()
        if self.vehicle_mask is not None:
            out["vehicle"] = self.vehicle_mask
        if self.sim.lamps.enabled:
            out["lit"] = self.lamp_total >= self.sim.lamps.lit_share * self.lamp_total.max()
        return out

    def do_not_flag(self, view: View, frame_index: int) -> dict[str, np.ndarray]:
        """Regions of this frame only: timestamp, caption, particles, algal background."""
        out = {}
        over = np.zeros(self.size[::-1], bool)
        if self.sim.overlay.timestamp:
            over |= self._timestamp(frame_index).full_mask()
        if self.caption is not None and self._caption_alpha(frame_index) > 0:
            over |= self.caption.full_mask()
        if over.any():
            out["overlay"] = over
        if self._particles_frame == frame_index and self._particles_mask is not None:
            out["particles"] = self._particles_mask
        algae = self.algae(view)
        if algae is not None and algae.any():
            out["algae-background"] = algae
        return out

    # ------------------------------------------------------------------ render
    def render(self, view: View, frame_index: int) -> np.ndarray:
        o, sim = self.optics, self.sim
        t = frame_index / self.fps
        img = self.clean(view).astype(np.float32)
        for sp in self.world.sprites:
            self._composite_sprite(img, sp, view)
        r = view.range_m
        trans = np.exp(-np.asarray(o.attenuation_per_m) * r).astype(np.float32)
        veil = np.asarray(o.veil, np.float64) * 255 * (1 - math.exp(-o.veil_per_m * r))
        wp = sim.water
        tr = np.ones(3)
        if wp.turbidity_per_m > 0:
            c = wp.turbidity_per_m * (1 + wp.turbidity_swing
                                      * math.sin(2 * math.pi * t / _TURBIDITY_PERIOD_S))
            tr = np.exp(-c * np.array(wp.turbidity_shape) * r)
        # out = img * light * trans * tr + veil_light * veil * tr + haze_light * haze * (1 - tr)
        if sim.lamps.enabled:
            lp = sim.lamps
            lamp_gain = o.gain * min(1.6, (o.reference_range_m / r) ** lp.falloff_exponent)
            k1 = self.lamp_colour * lamp_gain * trans * tr
            k2 = lp.ambient * o.gain * _AMBIENT * trans * tr
            light = cv2.add(cv2.multiply(self.lamp3, _sc(k1)), _sc(k2))
            veil_light = self.lamp_veil3
        else:
            exposure = o.gain * min(1.25, (o.reference_range_m / r) ** 1.5)
            light = cv2.multiply(self.light3, _sc(trans * exposure * tr))
            veil_light = self.veil_light3
        img = cv2.multiply(img, light)
        img = cv2.add(img, cv2.multiply(veil_light, _sc(veil * tr)))
        if wp.turbidity_per_m > 0:
            img = cv2.add(img, cv2.multiply(self.haze3, _sc(wp.haze * 255 * (1 - tr))))
        self._particles_mask, self._particles_frame = None, frame_index
        if wp.snow_per_frame or wp.bubbles:
            img, self._particles_mask = self._particles(img, frame_index)
        if self.vehicle_bgr is not None:
            img[self.vehicle_mask] = self.vehicle_bgr[self.vehicle_mask]
        if sim.lamps.enabled and sim.lamps.auto_exposure > 0:
            g = self._auto_gain(img, frame_index)
            img = cv2.multiply(img, (g, g, g, 0.0))
        ap = sim.artefacts
        sigma = math.hypot(self.blur, ap.defocus_px * self.scale)
        if sigma > 0.3:
            img = cv2.GaussianBlur(img, (0, 0), sigma)
        if ap.motion_blur_px > 0:
            img = self._motion_blur(img, view, ap.motion_blur_px * self.scale)
        k = o.lateral_colour + ap.fringe_px * self.scale / math.hypot(*self.size) * 2
        if k:
            img = self._lateral_colour(img, k)
        sig = cv2.sqrt(cv2.add(cv2.multiply(cv2.max(img, 0.0), o.shot_noise), o.read_noise ** 2))
        img = cv2.add(img, cv2.multiply(self._noise(frame_index), sig))
        out = cv2.convertScaleAbs(cv2.max(img, 0.0))
        if ap.demosaic:
            out = bayer_round_trip(out)
        if ap.sharpen > 0:
            soft = cv2.GaussianBlur(out, (0, 0), 1.2)
            out = cv2.addWeighted(out, 1 + ap.sharpen, soft, -ap.sharpen, 0)
        return self._burn_in(out, frame_index)

    # ------------------------------------------------------------------ pieces
    def _sprite_patch(self, sp, view: View):
        """The sprite warped into its box of the frame: ``(box, alpha, bgr)``, or None."""
        key = (sp.spec.id, view)
        if key in self._sprite_cache:
            return self._sprite_cache[key]
        if len(self._sprite_cache) > 64:
            self._sprite_cache.clear()
        ca, cb = sp.centre_at(view.time_s)
        ph, pw = sp.alpha.shape
        res = self.world.res
        width, height = self.size
        u = (ca - view.a) * -width / view.footprint_w + width / 2
        v = (view.b - cb) * height / view.footprint_h + height / 2
        reach = 0.75 * sp.spec.size_m * max(width / view.footprint_w,
                                            height / view.footprint_h) + 2
        x0, x1 = max(0, int(u - reach)), min(width, int(u + reach) + 1)
        y0, y1 = max(0, int(v - reach)), min(height, int(v + reach) + 1)
        got = None
        if x1 > x0 and y1 > y0:
            # frame pixel -> world (col, row) -> patch (col, row), from the box's corner
            m = world_affine(self.world, view, self.size).copy()
            m[:, 2] += m[:, 0] * x0 + m[:, 1] * y0
            m[0, 2] -= (ca - self.world.a_min) / res - pw // 2
            m[1, 2] -= (self.world.b_max - cb) / res - ph // 2
            flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
            alpha = cv2.warpAffine(sp.alpha, m, (x1 - x0, y1 - y0), flags=flags,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            if alpha.max() > 0:
                bgr = cv2.warpAffine(sp.bgr, m, (x1 - x0, y1 - y0), flags=flags,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)
                got = (x0, y0, x1, y1), alpha, bgr
        self._sprite_cache[key] = got
        return got

    def _composite_sprite(self, img: np.ndarray, sp, view: View) -> None:
        got = self._sprite_patch(sp, view)
        if got is None:
            return
        (x0, y0, x1, y1), alpha, bgr = got
        a3 = alpha[..., None]
        sub = img[y0:y1, x0:x1]
        sub *= 1 - a3
        sub += a3 * bgr

    def _auto_gain(self, img: np.ndarray, frame_index: int) -> float:
        lp = self.sim.lamps
        level = float(cv2.mean(img[::8, ::8])[:3][1]) / 255 + 1e-3  # green: the brightest here
        want = lp.auto_exposure * math.log(lp.exposure_target / level)
        if self._log_gain is None or frame_index != self._last_frame + 1:
            self._log_gain = want
        else:
            step = 1 - math.exp(-1 / (self.fps * max(lp.exposure_time_s, 1e-6)))
            self._log_gain += step * (want - self._log_gain)
        self._last_frame = frame_index
        return math.exp(self._log_gain)

    def _motion_blur(self, img: np.ndarray, view: View, length: float) -> np.ndarray:
        du = view.va * self.size[0] / view.footprint_w
        dv = view.vb * self.size[1] / view.footprint_h
        norm = math.hypot(du, dv)
        if norm == 0 or length < 1:
            return img
        n = int(math.ceil(length)) | 1
        kernel = np.zeros((n, n), np.float32)
        c = n // 2
        ux, uy = du / norm, dv / norm
        for s in np.linspace(-length / 2, length / 2, 4 * n):
            x, y = int(round(c + s * ux)), int(round(c + s * uy))
            kernel[min(max(y, 0), n - 1), min(max(x, 0), n - 1)] += 1
        return cv2.filter2D(img, -1, kernel / kernel.sum(), borderType=cv2.BORDER_REFLECT)

    def _particles(self, img: np.ndarray, frame_index: int):
        """Marine snow and bubbles: lit specks in the water column that drift and stream past."""
        wp = self.sim.water
        width, height = self.size
        layer = np.zeros((height, width), np.uint8)
        rng = np.random.default_rng([self.seed, 41])
        n = wp.snow_per_frame
        # each particle: a start position, a drift and a life; positions wrap round the frame
        x0, y0 = rng.uniform(0, width, n), rng.uniform(0, height, n)
        vx, vy = rng.normal(0, 6, n) * self.scale, rng.normal(-14, 6, n) * self.scale
        size = rng.gamma(1.5, 0.7, n) * self.scale + 0.5
        bright = rng.uniform(0.35, 1.0, n)
        x = (x0 + vx * frame_index) % width
        y = (y0 + vy * frame_index) % height
        lit = self.lamp_total / self.lamp_total.max() if self.sim.lamps.enabled else self.light
        for xi, yi, si, bi in zip(x, y, size, bright):
            level = bi * lit[min(int(yi), height - 1), min(int(xi), width - 1)]
            cv2.circle(layer, (int(xi * 16), int(yi * 16)), max(int(si * 16), 8),
                       int(255 * level), -1, cv2.LINE_AA, 4)
        for k in range(wp.bubbles):
            brng = np.random.default_rng([self.seed, 42, k])
            bx = brng.uniform(0.1, 0.9) * width + 12 * self.scale * math.sin(frame_index / 3 + k)
            by = (brng.uniform(0, 1) * height - 9 * self.scale * frame_index) % height
            br = brng.uniform(5, 11) * self.scale
            cv2.circle(layer, (int(bx * 16), int(by * 16)), int(br * 16), 230,
                       max(1, int(2 * self.scale)), cv2.LINE_AA, 4)
        mask = layer > 25
        add = cv2.multiply(cv2.merge([layer, layer, layer]), (0.63, 0.67, 0.6, 0.0),
                           dtype=cv2.CV_32F)
        return cv2.add(img, add), mask

    def _timestamp(self, frame_index: int) -> TextLayer:
        if self._stamp is not None and self._stamp[0] == frame_index:
            return self._stamp[1]
        t0 = 4 * 3600 + 31 * 60 + 7.0  # 04:31:07.0
        t = t0 + frame_index / self.fps
        text = (f"2026-12-15  {int(t // 3600):02d}:{int(t % 3600 // 60):02d}:"
                f"{t % 60:04.1f}  D 412.{frame_index % 10}m")
        width, height = self.size
        layer = TextLayer(self.size, text, (int(width - 470 * self.scale),
                                            int(height - 18 * self.scale)), 0.7 * self.scale)
        self._stamp = (frame_index, layer)
        return layer

    def _caption_alpha(self, frame_index: int) -> float:
        ov = self.sim.overlay
        start = ov.caption_start * self.frames
        fade = max(ov.caption_fade_s * self.fps, 1e-6)
        return float(np.clip((frame_index - start) / fade, 0, 1))

    def _burn_in(self, out: np.ndarray, frame_index: int) -> np.ndarray:
        layers = []
        if self.title is not None:
            layers.append((self.title, 1.0))
        if self.sim.overlay.timestamp:
            layers.append((self._timestamp(frame_index), 1.0))
        if self.caption is not None:
            a = self._caption_alpha(frame_index)
            if a > 0:
                layers.append((self.caption, a))
        for layer, a in layers:
            layer.draw(out, a)
        return out


def lamp_field(size: tuple[int, int], lp) -> tuple[np.ndarray, np.ndarray]:
    """The lamps' light over the frame (peak 1) and the total light with the ambient.

    The cone is a Gaussian about the hot spot, its exponent chosen (by bisection) so that the
    total light (lamps + ambient, in units of the lamps' peak) at the hot spot's centre is
    ``centre_corner_ratio`` times its mean in the four corners.
    """
    width, height = size
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    cx, cy = lp.hotspot_x * width, lp.hotspot_y * height
    diag = math.hypot(width, height)
    rho2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / (lp.hotspot_width * diag) ** 2
    corners = [(0, 0), (0, width - 1), (height - 1, 0), (height - 1, width - 1)]
    rc = np.array([rho2[r, c] for r, c in corners], np.float64)
    amb = lp.ambient
    target = lp.centre_corner_ratio

    def ratio(gamma):
        return (1 + amb) / (np.exp(-gamma * rc) + amb).mean()

    lo, hi = 0.0, 1.0
    while ratio(hi) < target and hi < 1e4:
        hi *= 2
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if ratio(mid) < target else (lo, mid)
    lamp = np.exp(-hi * rho2).astype(np.float32)
    return lamp, (lamp + np.float32(amb)).astype(np.float32)


def vehicle_part_layer(size, part: str) -> tuple[np.ndarray, np.ndarray]:
    """A tether across the bottom-right corner or the vehicle's frame along the bottom edge."""
    width, height = size
    s = width / 1280
    col = np.zeros((height, width, 3), np.uint8)
    mask = np.zeros((height, width), np.uint8)
    if part == "tether":
        pts = np.array([[width * 0.98, height * 1.02], [width * 0.83, height * 0.78],
                        [width * 0.70, height * 0.58], [width * 0.61, height * 0.47]])
        for k in range(3):
            p, q = pts[k], pts[k + 1]
            thick = max(2, int(round((16 - 4 * k) * s)))
            cv2.line(mask, tuple(np.round(p).astype(int)), tuple(np.round(q).astype(int)), 255,
                     thick, cv2.LINE_8)
        col[mask > 0] = (36, 37, 37)  # a black cable: grey, as good as colourless
        # the cable's own highlight, so that it has a texture of its own
        hl = np.zeros_like(mask)
        cv2.line(hl, tuple(np.round(pts[0] - [3 * s, 0]).astype(int)),
                 tuple(np.round(pts[2] - [2 * s, 0]).astype(int)), 255, max(1, int(2 * s)))
        col[(hl > 0) & (mask > 0)] = (74, 76, 76)
    else:
        top = int(height - 46 * s)
        cv2.rectangle(mask, (0, top), (width - 1, height - 1), 255, -1)
        col[mask > 0] = (52, 56, 60)
        for k in range(12):
            c = (int((50 + 105 * k) * s), int(top + 22 * s))
            cv2.circle(col, c, max(2, int(6 * s)), (150, 155, 160), -1)
    return col, mask > 0


class TextLayer:
    """White text with a black outline (as recorders burn it in), kept as its box only."""

    def __init__(self, size, text: str, origin, scale: float):
        width, height = size
        self.size = size
        thick = max(1, int(round(2 * scale)))
        outline = thick + max(2, int(3 * scale))
        font = cv2.FONT_HERSHEY_SIMPLEX
        (tw, th), base = cv2.getTextSize(text, font, scale, outline)
        x0, y0 = max(0, origin[0] - outline), max(0, origin[1] - th - outline)
        x1, y1 = min(width, origin[0] + tw + outline), min(height, origin[1] + base + outline)
        self.box = (x0, y0, x1, y1)
        org = (origin[0] - x0, origin[1] - y0)
        col = np.zeros((y1 - y0, x1 - x0, 3), np.uint8)
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.putText(mask, text, org, font, scale, 255, outline, cv2.LINE_8)
        cv2.putText(col, text, org, font, scale, (235, 240, 240), thick, cv2.LINE_8)
        self.bgr, self.mask = col, mask > 0

    def draw(self, out: np.ndarray, alpha: float = 1.0) -> None:
        x0, y0, x1, y1 = self.box
        sub = out[y0:y1, x0:x1]
        if alpha >= 1:
            np.copyto(sub, self.bgr, where=self.mask[..., None])
        else:
            mixed = cv2.addWeighted(sub, 1 - alpha, self.bgr, alpha, 0)
            np.copyto(sub, mixed, where=self.mask[..., None])

    def full_mask(self) -> np.ndarray:
        out = np.zeros(self.size[::-1], bool)
        x0, y0, x1, y1 = self.box
        out[y0:y1, x0:x1] = self.mask
        return out


def _sc(v) -> tuple:
    """A per-channel constant for cv2 arithmetic on 3-channel images."""
    v = np.broadcast_to(np.asarray(v, np.float64), (3,))
    return (float(v[0]), float(v[1]), float(v[2]), 0.0)


def bayer_round_trip(img: np.ndarray) -> np.ndarray:
    """Sample a BGGR Bayer mosaic from ``img`` and demosaic it bilinearly (false colours)."""
    h, w = img.shape[:2]
    raw = np.empty((h, w), np.uint8)
    raw[0::2, 0::2] = img[0::2, 0::2, 0]  # B
    raw[0::2, 1::2] = img[0::2, 1::2, 1]  # G
    raw[1::2, 0::2] = img[1::2, 0::2, 1]  # G
    raw[1::2, 1::2] = img[1::2, 1::2, 2]  # R
    return cv2.cvtColor(raw, cv2.COLOR_BayerRG2BGR)
