"""The simulated under-ice world, rendered once as a large raster seen from below.

The world is a colour image of the ice (``bgr``) plus two label layers of the same size: the ice
type of every cell and the id of the anomaly drawn there (0 = plain ice). Frames are crops of it
(:mod:`icemap.sim.render`). Cell (row, col) is centred at mission-frame position
``a = a_min + col * res``, ``b = b_max - row * res``. Every texture is defined in metres, so the
same world looks the same at any raster resolution.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from icemap.core.geometry import footprint
from icemap.evaluate.truth import ICE_TYPES, PAPER_ICE_TYPES
from icemap.sim.anomalies import (
    ICE_LIKE,
    AnomalySpec,
    default_anomalies,
    draw_anomaly,
    extra_anomalies,
    patch_shape,
)
from icemap.sim.mission import MissionParams, mission_to_xy
from icemap.sim.noise import value_noise

log = logging.getLogger(__name__)

FIRST_YEAR, MULTI_YEAR, PLATELET, FRAZIL, SEDIMENT = range(5)
_COARSE_RES = 0.05          # m per cell of the ice-type layout
_GRADUAL_SIGMA_M = 1.0      # width of gradual transitions
_SHARP_PAIRS = {frozenset((FRAZIL, FIRST_YEAR)), frozenset((MULTI_YEAR, FIRST_YEAR))}

# Ice albedo (BGR, 0..1): hue ~103 with saturation ~140, inside the blue band 82..151.
ICE_BLUE = np.array([0.92, 0.70, 0.42], np.float32)
ICE_WHITE = np.array([0.97, 0.96, 0.94], np.float32)
# Sediment-laden basal ice (BGR albedo of the sediment): yellow-brown, hue ~16. Under the lamps
# and through turbid water its bands read khaki yellow (OpenCV hue ~40 in `hard`), as the
# lamp-lit sediment of MBARI's ROV clips (34-40); a paler brown (0.30, 0.52, 0.66) read
# olive-green there (45-53).
SEDIMENT_BROWN = np.array([0.15, 0.45, 0.72], np.float32)
# Ice algae on the underside absorb the light that reaches the camera through them: in-vivo
# absorption of diatoms' pigments (chlorophyll a, fucoxanthin) at a camera's blue, green and red
# bands relative to the blue peak (BGR). The algal background filters the ice's own colour by
# 10 ** -(optical density * ALGAE_ABSORPTION): the ice's shading shows through and the colour
# turns teal-green, as the WARM buoys' frames do during the bloom.
ALGAE_ABSORPTION = np.array([1.0, 0.15, 0.55], np.float32)


@dataclass(eq=False)
class World:
    """The rendered world: colour, labels, geometry and the anomalies' records."""

    res: float
    a_min: float
    b_max: float
    bgr: np.ndarray                  # (H, W, 3) uint8
    ice: np.ndarray                  # (H, W) uint8 index into ICE_TYPES
    ids: np.ndarray                  # (H, W) uint8 anomaly id, 0 = none
    anomalies: list[dict]
    specs: list[AnomalySpec]
    ice_types: tuple = PAPER_ICE_TYPES
    algae: np.ndarray | None = None  # (H, W) bool: algal background (not an anomaly)
    sprites: list = field(default_factory=list)  # moving animals, see Sprite
    _pyramid: dict = field(default_factory=dict, repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        return self.ids.shape

    def level(self, n: int) -> np.ndarray:
        """The colour raster reduced ``n`` times by 2 (cv2.pyrDown), cached."""
        if n == 0:
            return self.bgr
        if n not in self._pyramid:
            self._pyramid[n] = cv2.pyrDown(self.level(n - 1))
        return self._pyramid[n]


@dataclass(frozen=True, eq=False)
class Sprite:
    """A moving animal: its patch (alpha, colour at world resolution) and where it is when."""

    spec: AnomalySpec
    alpha: np.ndarray               # (h, w) float32
    bgr: np.ndarray                 # (h, w, 3) float32, 0..255

    def centre_at(self, t: float) -> tuple[float, float]:
        """Mission-frame centre (a, b) at time ``t`` (s)."""
        return self.spec.a + self.spec.velocity[0] * t, self.spec.b + self.spec.velocity[1] * t


# --------------------------------------------------------------------------- layout
def _extent(params: MissionParams) -> tuple[float, float, float, float]:
    """a_min, a_max, b_min, b_max of the world: the rectangle plus the widest footprint."""
    fw, fh = footprint(params.range_max, hfov_deg=params.hfov_deg, vfov_deg=params.vfov_deg)
    ma, mb = float(fw) / 2 + 1.0, float(fh) / 2 + 1.0
    return -ma, params.rect_w_m + ma, -params.rect_h_m - mb, mb


def world_resolution(params: MissionParams) -> float:
    """Raster cell: ``world_res_m``, or the frame's own pixel size when frames are coarser."""
    fw, _ = footprint(params.range_min, hfov_deg=params.hfov_deg, vfov_deg=params.vfov_deg)
    return max(params.world_res_m, 0.9 * float(fw) / params.width_px)


def ice_layout(params: MissionParams, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Ice type at mission-frame positions, before blending (Fig. 6 and the Fig. 9 text).

    Platelet ice on the left side and in the bottom-left corner, multi-year ice along the top
    to its right, frazil ice to the right of that, and first-year ice from the end of the frazil
    clockwise round to the platelet ice.
    """
    p = a / params.rect_w_m
    q = -b / params.rect_h_m
    out = np.full(np.shape(a), FIRST_YEAR, np.uint8)
    out[(p >= 0.125) & (p < 0.46) & (q < 0.5)] = MULTI_YEAR
    out[(p >= 0.46) & (p < 0.69) & (q < 0.5)] = FRAZIL
    out[(p < 0.125) | ((p < 0.23) & (q > 0.66))] = PLATELET
    return out


def sediment_layout(params: MissionParams, a: np.ndarray, b: np.ndarray, labels: np.ndarray
                    ) -> np.ndarray:
    """Labels with sediment-laden basal ice along the right leg and the bottom leg's start."""
    p = a / params.rect_w_m
    q = -b / params.rect_h_m
    out = labels.copy()
    out[((p > 0.9) & (q > 0.12) & (q < 0.9)) | ((p > 0.72) & (p < 0.86) & (q > 0.8))] = SEDIMENT
    return out


def _type_weights(params: MissionParams, rng, shape_coarse, a_min, b_max, n_types=4):
    """Per-type weights (4, h, w) on the coarse grid: wavy borders, gradual or sharp."""
    h, w = shape_coarse
    cols = np.arange(w, dtype=np.float32) * _COARSE_RES + a_min
    rows = b_max - np.arange(h, dtype=np.float32) * _COARSE_RES
    aa, bb = np.meshgrid(cols, rows)
    warp = 4.0 / _COARSE_RES
    aa = aa + 0.9 * value_noise(rng, (h, w), warp)
    bb = bb + 0.9 * value_noise(rng, (h, w), warp)
    labels = ice_layout(params, aa, bb)
    if n_types > SEDIMENT:
        labels = sediment_layout(params, aa, bb, labels)
    onehot = np.stack([(labels == t).astype(np.float32) for t in range(n_types)])
    sigma = _GRADUAL_SIGMA_M / _COARSE_RES
    gradual = np.stack([cv2.GaussianBlur(m, (0, 0), sigma) for m in onehot])
    sharp = np.stack([cv2.GaussianBlur(m, (0, 0), 0.8) for m in onehot])
    top2 = np.argsort(-gradual, axis=0)[:2]
    use_sharp = np.zeros((h, w), bool)
    for pair in _SHARP_PAIRS:
        i, j = sorted(pair)
        use_sharp |= ((top2[0] == i) & (top2[1] == j)) | ((top2[0] == j) & (top2[1] == i))
    weights = np.where(use_sharp[None], sharp, gradual)
    weights /= weights.sum(0, keepdims=True)
    return weights


# --------------------------------------------------------------------------- ice textures
def _first_year(rng, shape, res):
    """Smooth sea ice: slow shading only, and rare small bubbles."""
    b = (0.80 + 0.035 * value_noise(rng, shape, 3.0 / res)
         + 0.012 * value_noise(rng, shape, 0.7 / res))
    n = rng.poisson(0.08 * shape[0] * shape[1] * res * res)
    specks = np.zeros(shape, np.uint8)
    for x, y, r in zip(rng.uniform(0, shape[1], n), rng.uniform(0, shape[0], n),
                       rng.uniform(0.008, 0.018, n) / res):
        cv2.circle(specks, (int(x * 16), int(y * 16)), max(int(r * 16), 8), 255, -1,
                   cv2.LINE_AA, 4)
    s = specks.astype(np.float32) / 255
    return (b + 0.16 * s).astype(np.float32), (0.05 + 0.4 * s).astype(np.float32)


def _multi_year(rng, shape, res, cell=0.8, groove=0.09, groove_w=0.035, relief=0.06,
                soften=0.05, dome=0.35):
    """Old ice: smooth domes of ~0.8 m between soft grooves (Voronoi cells), broad shading."""
    spacing = cell / res
    gy = np.arange(0, shape[0] + spacing, spacing)
    gx = np.arange(0, shape[1] + spacing, spacing)
    sy, sx = np.meshgrid(gy, gx, indexing="ij")
    sy = sy + rng.uniform(-0.45, 0.45, sy.shape) * spacing
    sx = sx + rng.uniform(-0.45, 0.45, sx.shape) * spacing
    keep = (sy >= 0) & (sy < shape[0]) & (sx >= 0) & (sx < shape[1])
    seeds = np.full(shape, 255, np.uint8)
    seeds[sy[keep].astype(int), sx[keep].astype(int)] = 0
    _, labels = cv2.distanceTransformWithLabels(seeds, cv2.DIST_L2, 5,
                                                labelType=cv2.DIST_LABEL_PIXEL)
    border = np.zeros(shape, bool)
    border[:, :-1] |= labels[:, :-1] != labels[:, 1:]
    border[:-1, :] |= labels[:-1, :] != labels[1:, :]
    db = cv2.distanceTransform(np.where(border, 0, 255).astype(np.uint8), cv2.DIST_L2, 5) * res
    height = np.clip(db / dome, 0, 1)
    height = height * (2 - height)
    height = cv2.GaussianBlur(height, (0, 0), soften / res)
    gx_ = cv2.Sobel(height, cv2.CV_32F, 1, 0, ksize=3) / (8 * res)
    gy_ = cv2.Sobel(height, cv2.CV_32F, 0, 1, ksize=3) / (8 * res)
    shade = -(gx_ + gy_) * relief
    groove_ = np.exp(-(db / groove_w) ** 2)
    b = (0.74 + np.clip(shade, -0.2, 0.2) - groove * groove_
         + 0.05 * value_noise(rng, shape, 2.5 / res))
    w = 0.08 + 0.14 * height
    return b.astype(np.float32), w.astype(np.float32)


def _platelet(rng, shape, res, density=55.0, length=(0.03, 0.08), ground=0.55,
              value=(0.62, 0.88)):
    """Platelet ice: dense, overlapping, randomly oriented thin plates of a few centimetres."""
    h, w = shape
    img = np.full(shape, int(ground * 200), np.uint8)
    area_m2 = h * w * res * res
    n = rng.poisson(density * area_m2)
    xs, ys = rng.uniform(0, w, n), rng.uniform(0, h, n)
    la = rng.uniform(*length, n) / res
    lb = la * rng.uniform(0.15, 0.35, n)
    ang = rng.uniform(0, 180, n)
    val = (rng.uniform(*value, n) * 200).astype(int)
    for x, y, p, q, t, v in zip(xs, ys, la, lb, ang, val):
        cv2.ellipse(img, (int(x * 16), int(y * 16)), (int(p * 16), max(int(q * 16), 8)), t, 0, 360,
                    int(v), -1, cv2.LINE_AA, 4)
    b = img.astype(np.float32) / 200
    b = cv2.GaussianBlur(b, (0, 0), max(0.004 / res, 0.3))
    b = b * (1 + 0.06 * value_noise(rng, shape, 1.5 / res))
    white = np.clip((b - 0.7) * 1.3, 0, 0.45)
    return b.astype(np.float32), (0.08 + white).astype(np.float32)


def _frazil(rng, shape, res, cell=0.025, cell2=0.05, c1=0.7, c2=0.4, p1=2, p2=2, base=0.25):
    """Frazil ice: a very dense mesh of fine crystals, bright needles on darker slush."""
    fine = value_noise(rng, shape, cell / res)
    mid = value_noise(rng, shape, cell2 / res)
    ridge = np.clip(1 - np.abs(fine), 0, 1) ** p1
    ridge2 = np.clip(1 - np.abs(mid), 0, 1) ** p2
    b = base + c1 * ridge + c2 * ridge2 + 0.04 * value_noise(rng, shape, 1.0 / res)
    w = 0.12 + 0.45 * np.clip(ridge * ridge2 * 2, 0, 1)
    return b.astype(np.float32), w.astype(np.float32)


_TEXTURES = {FIRST_YEAR: _first_year, MULTI_YEAR: _multi_year, PLATELET: _platelet,
             FRAZIL: _frazil}


def _sediment(rng, shape, res, *, load=0.75, spacing=0.45, contrast=0.6, grains=120.0):
    """Basal ice with sediment: layered bands of brown load, grains frozen in, smooth relief."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    warp = 0.4 * value_noise(rng, shape, 2.0 / res) / res * spacing
    phase = 2 * np.pi * (yy * 0.94 + xx * 0.34 + warp) * res / spacing
    bands = 0.5 * (1 + np.sin(phase)) * (0.7 + 0.3 * value_noise(rng, shape, 0.8 / res))
    sed = load * np.clip(1 - contrast * bands, 0, 1)
    sed = sed * np.clip(1 + 0.25 * value_noise(rng, shape, 0.3 / res), 0, 1.3)
    b = 0.70 + 0.05 * value_noise(rng, shape, 1.5 / res) - 0.08 * sed
    n = rng.poisson(grains * h * w * res * res)
    dots = np.zeros(shape, np.uint8)
    for x, y, r in zip(rng.uniform(0, w, n), rng.uniform(0, h, n),
                       rng.uniform(0.004, 0.012, n) / res):
        cv2.circle(dots, (int(x * 16), int(y * 16)), max(int(r * 16), 8), 255, -1,
                   cv2.LINE_AA, 4)
    d = dots.astype(np.float32) / 255
    b = b * (1 - 0.45 * d)
    sed = np.clip(sed + 0.5 * d, 0, 1)
    return b.astype(np.float32), np.full(shape, 0.05, np.float32), sed.astype(np.float32)


def ice_colour(b: np.ndarray, w: np.ndarray, load: np.ndarray | None = None) -> np.ndarray:
    """BGR uint8 of ice of brightness ``b`` and whiteness ``w`` (blue, whitening to white);
    ``load`` (0..1) browns it with sediment."""
    wt = np.clip(w, 0, 1)[..., None]
    if load is None:
        base = ICE_BLUE
    else:
        ld = np.clip(load, 0, 1)[..., None]
        base = (1 - ld) * ICE_BLUE + ld * SEDIMENT_BROWN
    bgr = np.clip(b, 0, 1.3)[..., None] * ((1 - wt) * base + wt * ICE_WHITE) * 225.0
    return np.clip(bgr, 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- the world
def build_world(params: MissionParams, anomalies: list[AnomalySpec] | None = None, *,
                sim=None) -> World:
    """Render the whole world of a mission (deterministic per ``params.seed``).

    Parameters
    ----------
    params : MissionParams
    anomalies : list of AnomalySpec, optional
        Defaults to :func:`~icemap.sim.anomalies.default_anomalies` for the rectangle, plus
        :func:`~icemap.sim.anomalies.extra_anomalies` when ``sim.anomalies.extra``.
    sim : icemap.sim.config.SimConfig, optional
        The effects; their world part is sediment ice and the algal background.

    Returns
    -------
    World
    """
    from icemap.sim.config import SimConfig

    sim = sim or SimConfig()
    if anomalies is None:
        specs = default_anomalies(params.rect_w_m, params.rect_h_m)
        if sim.anomalies.extra:
            specs += extra_anomalies(_path_at(params), params.rect_w_m, params.rect_h_m)
    else:
        specs = list(anomalies)
    n_types = 5 if sim.sediment.enabled else 4
    ids_seen = [s.id for s in specs]
    if len(set(ids_seen)) != len(ids_seen):
        raise ValueError("anomaly ids must be unique")
    res = world_resolution(params)
    a_min, a_max, b_min, b_max = _extent(params)
    h = int(math.ceil((b_max - b_min) / res)) + 1
    w = int(math.ceil((a_max - a_min) / res)) + 1
    log.info("world raster %d x %d at %.1f cm", w, h, res * 100)
    ss = np.random.SeedSequence([params.seed, 7713])
    streams = iter(np.random.default_rng(s) for s in ss.spawn(64))

    hc = int(math.ceil(h * res / _COARSE_RES)) + 1
    wc = int(math.ceil(w * res / _COARSE_RES)) + 1
    weights = _type_weights(params, next(streams), (hc, wc), a_min, b_max, n_types)
    # labels at full resolution: nearest coarse cell of the blended weights' arg-max
    coarse_label = np.argmax(weights, 0).astype(np.uint8)
    ice = _upsample(coarse_label, 0, 0, (h, w), res, nearest=True)

    bright = np.zeros((h, w), np.float32)
    white = np.zeros((h, w), np.float32)
    for t, make in _TEXTURES.items():
        rng = next(streams)
        rows, cols = np.nonzero(weights[t] > 0.002)
        if len(rows) == 0:
            continue
        r0, r1 = int(rows.min() * _COARSE_RES / res), int((rows.max() + 1) * _COARSE_RES / res) + 1
        c0, c1 = int(cols.min() * _COARSE_RES / res), int((cols.max() + 1) * _COARSE_RES / res) + 1
        r1, c1 = min(r1, h), min(c1, w)
        # the type's weight over its bounding box, at full resolution
        wfull = _upsample(weights[t], r0, c0, (r1 - r0, c1 - c0), res)
        tb, tw = make(rng, (r1 - r0, c1 - c0), res)
        bright[r0:r1, c0:c1] += wfull * tb
        white[r0:r1, c0:c1] += wfull * tw
        log.debug("ice %s over %d x %d", ICE_TYPES[t], c1 - c0, r1 - r0)
    relief = value_noise(next(streams), (h, w), 6.0 / res)
    bright *= 1 + 0.05 * relief
    load = None
    if n_types > SEDIMENT:  # its own random stream: the paper's textures stay as they are
        load = np.zeros((h, w), np.float32)
        sl_ = _type_box(weights[SEDIMENT], res, (h, w))
        if sl_ is not None:
            (r0, r1), (c0, c1) = sl_
            wfull = _upsample(weights[SEDIMENT], r0, c0, (r1 - r0, c1 - c0), res)
            sp = sim.sediment
            tb, tw, tl = _sediment(np.random.default_rng([params.seed, 7714]),
                                   (r1 - r0, c1 - c0), res, load=sp.load,
                                   spacing=sp.band_spacing_m, contrast=sp.band_contrast,
                                   grains=sp.particles_per_m2)
            # the paper's four types' weights already sum to 1 - w_sediment here
            bright[r0:r1, c0:c1] += wfull * tb * (1 + 0.05 * relief[r0:r1, c0:c1])
            white[r0:r1, c0:c1] += wfull * tw
            load[r0:r1, c0:c1] = wfull * tl

    ids = np.zeros((h, w), np.uint8)
    anomaly_rngs = {s.id: np.random.default_rng([params.seed, 991, s.id]) for s in specs}
    placed = []
    sprites = []
    for spec in specs:  # brightness-type anomalies first, into the ice fields
        if spec.moving:
            sprites.append(_sprite(spec, res, anomaly_rngs[spec.id]))
            continue
        sl = _patch_slices(spec, res, a_min, b_max, (h, w))
        if sl is None:
            continue
        placed.append((spec, sl))
        if spec.kind not in ICE_LIKE:
            continue
        (rs, cs), (prs, pcs) = sl
        pb = np.zeros(patch_shape(spec, res), np.float32)
        pw = np.zeros_like(pb)
        pb[prs, pcs], pw[prs, pcs] = bright[rs, cs], white[rs, cs]
        alpha, ab, aw, _ = draw_anomaly(spec, res, pb, pw, anomaly_rngs[spec.id])
        al = alpha[prs, pcs]
        bright[rs, cs] = (1 - al) * bright[rs, cs] + al * ab[prs, pcs]
        white[rs, cs] = (1 - al) * white[rs, cs] + al * aw[prs, pcs]
        ids[rs, cs] = np.where(al >= 0.5, spec.id, ids[rs, cs])

    bgr = np.empty((h, w, 3), np.uint8)
    band = 512
    for r in range(0, h, band):
        ld = None if load is None or not load[r:r + band].any() else load[r:r + band]
        bgr[r:r + band] = ice_colour(bright[r:r + band], white[r:r + band], ld)
    algae = None
    if sim.algae.peak_coverage > 0:
        algae = _algal_background(params, sim.algae, res, a_min, b_max, (h, w))
        # optical density of the algal layer: mottled within the algae
        od = sim.algae.optical_density
        density = od * np.clip(1 + sim.algae.mottle * value_noise(
            np.random.default_rng([params.seed, 7716]), (h, w), 0.12 / res), 0.3, 1.7)
        for r in range(0, h, band):
            m = algae[r:r + band]
            if m.any():
                ice_ = bgr[r:r + band][m].astype(np.float32)
                dens = density[r:r + band][m][:, None]
                bgr[r:r + band][m] = np.clip(ice_ * 10.0 ** (-dens * ALGAE_ABSORPTION), 0,
                                             255).astype(np.uint8)

    for spec, ((rs, cs), (prs, pcs)) in placed:  # coloured anomalies, composited on the colour
        if spec.kind in ICE_LIKE:
            continue
        pb = np.zeros(patch_shape(spec, res), np.float32)
        pw = np.zeros_like(pb)
        pb[prs, pcs], pw[prs, pcs] = bright[rs, cs], white[rs, cs]
        alpha, _, _, colour = draw_anomaly(spec, res, pb, pw, anomaly_rngs[spec.id])
        al = alpha[prs, pcs][..., None]
        col = np.clip(colour[prs, pcs] * 225.0, 0, 255)
        bgr[rs, cs] = np.clip((1 - al) * bgr[rs, cs] + al * col, 0, 255).astype(np.uint8)
        ids[rs, cs] = np.where(al[..., 0] >= 0.5, spec.id, ids[rs, cs])
    del bright, white
    if algae is not None:
        algae &= ids == 0

    records = [_anomaly_record(spec, sl, ids, ice, res, a_min, b_max, params.heading_deg)
               for spec, sl in placed]
    records += [_sprite_record(sp, ice, res, a_min, b_max, params.heading_deg)
                for sp in sprites]
    records.sort(key=lambda r: r["id"] if r is not None else 0)
    return World(res=res, a_min=a_min, b_max=b_max, bgr=bgr, ice=ice, ids=ids,
                 anomalies=[r for r in records if r is not None], specs=specs,
                 ice_types=ICE_TYPES[:n_types], algae=algae, sprites=sprites)


def _path_at(params: MissionParams):
    """``share -> (a, b, t)`` along the mission's rectangle (as :func:`trajectory`)."""
    w, h = params.rect_w_m, params.rect_h_m
    perimeter = 2 * (w + h)
    corners_s = np.array([0.0, w, w + h, 2 * w + h, perimeter])

    def at(share):
        s = share * perimeter
        a = float(np.interp(s, corners_s, [0.0, w, w, 0.0, 0.0]))
        b = float(np.interp(s, corners_s, [0.0, 0.0, -h, -h, 0.0]))
        return a, b, share * (params.frames - 1) / params.fps

    return at


def path_share(params: MissionParams, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Share of the path (0..1) of the rectangle's point nearest each position."""
    w, h = params.rect_w_m, params.rect_h_m
    perimeter = 2 * (w + h)
    legs = [  # distance to the leg, share at its nearest point
        (np.abs(b), np.clip(a, 0, w)),
        (np.abs(a - w), w + np.clip(-b, 0, h)),
        (np.abs(b + h), w + h + np.clip(w - a, 0, w)),
        (np.abs(a), 2 * w + h + np.clip(h + b, 0, h)),
    ]
    dist = np.stack([d for d, _ in legs])
    share = np.stack([s for _, s in legs]) / perimeter
    return np.take_along_axis(share, np.argmin(dist, 0)[None], 0)[0]


def algae_coverage_along(share: np.ndarray, p) -> np.ndarray:
    """Coverage of the algal background at a share of the path: grows and fades (sin^2)."""
    x = (np.asarray(share, float) - p.bloom_start) / (p.bloom_end - p.bloom_start)
    return np.where((x > 0) & (x < 1), p.peak_coverage * np.sin(np.pi * np.clip(x, 0, 1)) ** 2,
                    0.0)


def _algal_background(params, p, res, a_min, b_max, shape) -> np.ndarray:
    """Algae-covered cells: smooth blotches above a threshold set by the local coverage."""
    from scipy.special import ndtri

    h, w = shape
    k = max(1, int(round(_COARSE_RES / res)))
    rows = b_max - (np.arange(0, h, k) + k / 2) * res
    cols = a_min + (np.arange(0, w, k) + k / 2) * res
    aa, bb = np.meshgrid(cols, rows)
    cover = algae_coverage_along(path_share(params, aa, bb), p).astype(np.float32)
    out = np.zeros(shape, bool)
    rr, cc = np.nonzero(cover > 0)
    if len(rr) == 0:
        return out
    r0, r1 = rr.min() * k, min(h, (rr.max() + 1) * k)
    c0, c1 = cc.min() * k, min(w, (cc.max() + 1) * k)
    thr = ndtri(1 - np.clip(cover, 1e-6, 1 - 1e-6)).astype(np.float32)
    thr_full = cv2.resize(thr, (thr.shape[1] * k, thr.shape[0] * k),
                          interpolation=cv2.INTER_LINEAR)[:h, :w]
    rng = np.random.default_rng([params.seed, 7715])
    field_ = value_noise(rng, (r1 - r0, c1 - c0), p.patch_m / res)
    out[r0:r1, c0:c1] = field_ > thr_full[r0:r1, c0:c1]
    return out


def _type_box(weight, res, shape):
    rows, cols = np.nonzero(weight > 0.002)
    if len(rows) == 0:
        return None
    r0, r1 = int(rows.min() * _COARSE_RES / res), int((rows.max() + 1) * _COARSE_RES / res) + 1
    c0, c1 = int(cols.min() * _COARSE_RES / res), int((cols.max() + 1) * _COARSE_RES / res) + 1
    return (r0, min(r1, shape[0])), (c0, min(c1, shape[1]))


def _sprite(spec: AnomalySpec, res: float, rng) -> Sprite:
    """A moving animal drawn once on plain ice brightness, kept as alpha and colour."""
    shape = patch_shape(spec, res)
    pb = np.full(shape, 0.8, np.float32)
    alpha, _, _, colour = draw_anomaly(spec, res, pb, np.full(shape, 0.1, np.float32), rng)
    return Sprite(spec, alpha, np.clip(colour * 225.0, 0, 255).astype(np.float32))


def _sprite_record(sp: Sprite, ice, res, a_min, b_max, heading_deg) -> dict:
    """The truth record of a moving animal, at its position at time 0."""
    spec = sp.spec
    mine = sp.alpha >= 0.5
    n = int(np.count_nonzero(mine))
    ph, pw = mine.shape
    contours, _ = cv2.findContours(mine.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_SIMPLE)
    contour = max(contours, key=cv2.contourArea)
    contour = cv2.approxPolyDP(contour, max(1.0, 0.01 / res), True)[:, 0, :].astype(float)
    pa = spec.a + (contour[:, 0] - pw // 2) * res
    pb = spec.b - (contour[:, 1] - ph // 2) * res
    px, py = mission_to_xy(pa, pb, heading_deg)
    cx, cy = mission_to_xy(spec.a, spec.b, heading_deg)
    rows, cols = np.nonzero(mine)
    vx, vy = mission_to_xy(spec.velocity[0], spec.velocity[1], heading_deg)
    return dict(
        id=spec.id, kind=spec.kind, color=spec.color, color_class=spec.color_class,
        x=round(float(cx), 4), y=round(float(cy), 4), a=spec.a, b=spec.b, size_m=spec.size_m,
        extent_m=[round(float((cols.max() - cols.min() + 1) * res), 4),
                  round(float((rows.max() - rows.min() + 1) * res), 4)],
        area_m2=round(n * res * res, 5), world_px=n, ice_type=None,
        outline_xy=[[round(float(u), 4), round(float(v), 4)] for u, v in zip(px, py)],
        velocity_xy=[round(float(vx), 4), round(float(vy), 4)],
    )


def _upsample(coarse: np.ndarray, r0: int, c0: int, shape, res, *, nearest=False):
    """Coarse layout cells (centred at index * _COARSE_RES) sampled at world cells r0.., c0..."""
    k = res / _COARSE_RES
    m = np.float32([[k, 0, c0 * k], [0, k, r0 * k]])
    flags = (cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR) | cv2.WARP_INVERSE_MAP
    return cv2.warpAffine(coarse, m, (shape[1], shape[0]), flags=flags,
                          borderMode=cv2.BORDER_REPLICATE)


def _patch_slices(spec: AnomalySpec, res, a_min, b_max, shape):
    """Slices of the world and of the anomaly's patch where they overlap (None: outside)."""
    ph, pw = patch_shape(spec, res)
    col = int(round((spec.a - a_min) / res)) - pw // 2
    row = int(round((b_max - spec.b) / res)) - ph // 2
    r0, c0 = max(row, 0), max(col, 0)
    r1, c1 = min(row + ph, shape[0]), min(col + pw, shape[1])
    if r1 <= r0 or c1 <= c0:
        return None
    return ((slice(r0, r1), slice(c0, c1)),
            (slice(r0 - row, r1 - row), slice(c0 - col, c1 - col)))


def _anomaly_record(spec: AnomalySpec, sl, ids, ice, res, a_min, b_max, heading_deg):
    (rs, cs), _ = sl
    mine = ids[rs, cs] == spec.id
    n = int(np.count_nonzero(mine))
    if n == 0:
        return None
    contours, _ = cv2.findContours(mine.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_SIMPLE)
    contour = max(contours, key=cv2.contourArea)
    contour = cv2.approxPolyDP(contour, max(1.0, 0.01 / res), True)[:, 0, :].astype(float)
    pa = a_min + (contour[:, 0] + cs.start) * res
    pb = b_max - (contour[:, 1] + rs.start) * res
    px, py = mission_to_xy(pa, pb, heading_deg)
    beneath = np.bincount(ice[rs, cs][mine], minlength=len(ICE_TYPES))
    rows, cols = np.nonzero(mine)
    cx, cy = mission_to_xy(spec.a, spec.b, heading_deg)
    return dict(
        id=spec.id, kind=spec.kind, color=spec.color, color_class=spec.color_class,
        x=round(float(cx), 4), y=round(float(cy), 4), a=spec.a, b=spec.b, size_m=spec.size_m,
        extent_m=[round(float((cols.max() - cols.min() + 1) * res), 4),
                  round(float((rows.max() - rows.min() + 1) * res), 4)],
        area_m2=round(n * res * res, 5), world_px=n,
        ice_type=ICE_TYPES[int(np.argmax(beneath))],
        outline_xy=[[round(float(u), 4), round(float(v), 4)] for u, v in zip(px, py)],
    )
