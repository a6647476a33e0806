"""The background model of icemap's ``adaptive`` method, and the per-cell features that the fit
(:mod:`._fit`) and each frame's scoring (:mod:`._score`) share:
a frame averaged down to a grid of cells, each with a colour (CIELAB) and a texture (log
gradient energy), after the run's flat field and exposure."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from icemap.core.adaptive._kernels import (AREA_DOWN, area_down, gradient_energy_down,
                                           line_contrast)
from icemap.errors import InputError

METHOD = "adaptive"
# Texture (log RMS gradient, ~0..5) is weighed x 10 against CIELAB units when scene kinds are
# told apart: a change of 0.5 (gradients 1.6 x stronger) counts as much as 5 colour units.
KIND_TEXTURE_WEIGHT = 10.0
# Look-up tables of colour distance: CIELAB quantised to 2 units, a* and b* clipped to +-64
# (anything beyond is far from every under-water background anyway).
_L_BINS, _AB_BINS, LAB_STEP, AB_MIN = 51, 64, 2.0, -64.0
GREY = np.array([0.114, 0.587, 0.299], np.float32)  # OpenCV's BGR -> grey weights
# A flat field corrects illumination by at most this factor: beyond it (black water outside
# the lamp's cone) correcting would only amplify noise and marine snow.
MAX_GAIN = 2.0
# A channel at 98 % of the top of its range after the flat field and exposure is clipped: a
# cell is 5 px across at 1080p, so it reaches this only when most of its pixels saturated.
_CLIPPED = 0.98


@dataclass(frozen=True, eq=False)
class BackgroundModel:
    """What one run's background looks like; fitted by :func:`fit_background`.

    Attributes
    ----------
    shape : (H, W)
        Frame size the model was fitted on.
    static_mask : (H, W) bool array or None
        True = analysed; False = static: in view and fixed while the scene moves behind it
        (burned-in text, vehicle parts). None for a single image.
    flat_field : (gh, gw, 3) float32 array or None
        Illumination gain per grid cell and BGR channel (mean 1); frames are divided by it.
    n_sample : int
        Frames the model was fitted on.
    grid : (gh, gw)
        Size of the novelty grid.
    kind_centres : (K, 4) float64
        Each scene kind's median L*, a*, b* and texture (x 10) of its frames.
    kind_frames : (K,) int64
        Sampled frames in each kind.
    reference_kind : int
        The run's reference (clean-ice) background: of the kinds holding at least a tenth of
        the sample, the least yellow; what ``colour_novelty_pct`` is measured against.
    mode_kind : (M,) int64
        Scene kind of each background mode.
    mode_mean : (M, 3) float64, mode_cov : (M, 3, 3) float64
        Each mode's CIELAB mean and covariance (with the colour floor added).
    mode_texture : (M, 3) float64
        Each mode's texture centre and its spreads below and above (with the floor).
    mode_share : (M,) float64
        Share of its kind's sampled cells each mode holds.
    min_lightness : float
        CIELAB L* below which a cell has no colour.
    exposure : (level, largest gain) or None
        The run's exposure level (median grey after the flat field) each frame is scaled to.
    mode_shading : (M, 2) float64 or None
        Each mode's shading (slope of L*) centre and spread above it (with the floor).
    mode_lightness : (M, 2) float64 or None
        Each mode's spread of L* below and above its centre (never narrower than its
        covariance's); None: as its covariance's on both sides.
    mode_line : (M, 2) float64 or None
        Each mode's contrast of thin lines (absolute, L*) centre and spread above it (with the
        floor); None: no line cue.
    optics_mask : (H, W) bool array or None
        True = analysed; False = the camera's own pixels, too dark or saturated to analyse in
        every sampled frame (vignetted corners, a fisheye's outside, a blown-out glare). Left
        out like the static mask, kept apart from it. None for a single image.
    """

    shape: tuple[int, int]
    static_mask: np.ndarray | None
    flat_field: np.ndarray | None
    n_sample: int
    grid: tuple[int, int]
    kind_centres: np.ndarray
    kind_frames: np.ndarray
    reference_kind: int
    mode_kind: np.ndarray
    mode_mean: np.ndarray
    mode_cov: np.ndarray
    mode_texture: np.ndarray
    mode_share: np.ndarray
    min_lightness: float
    exposure: tuple[float, float] | None = None
    mode_shading: np.ndarray | None = None
    mode_lightness: np.ndarray | None = None
    mode_line: np.ndarray | None = None
    optics_mask: np.ndarray | None = None

    @property
    def n_kinds(self) -> int:
        return len(self.kind_centres)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Everything as plain arrays (for ``np.savez``; no pickle)."""
        out = dict(
            shape=np.array(self.shape, np.int64), n_sample=np.array(self.n_sample, np.int64),
            grid=np.array(self.grid, np.int64), kind_centres=self.kind_centres,
            kind_frames=self.kind_frames, reference_kind=np.array(self.reference_kind, np.int64),
            mode_kind=self.mode_kind, mode_mean=self.mode_mean, mode_cov=self.mode_cov,
            mode_texture=self.mode_texture, mode_share=self.mode_share,
            min_lightness=np.array(self.min_lightness, np.float64))
        if self.exposure is not None:
            out["exposure"] = np.array(self.exposure, np.float64)
        if self.mode_shading is not None:
            out["mode_shading"] = self.mode_shading
        if self.mode_lightness is not None:
            out["mode_lightness"] = self.mode_lightness
        if self.mode_line is not None:
            out["mode_line"] = self.mode_line
        if self.static_mask is not None:
            out["static_mask"] = self.static_mask
        if self.optics_mask is not None:
            out["optics_mask"] = self.optics_mask
        if self.flat_field is not None:
            out["flat_field"] = self.flat_field
        return out

    @classmethod
    def from_arrays(cls, arrays) -> BackgroundModel:
        """The model :meth:`to_arrays` wrote (a dict or an ``np.load`` archive)."""
        get = {k: np.asarray(arrays[k]) for k in arrays.keys()}
        try:
            return cls(
                shape=tuple(int(v) for v in get["shape"]),
                static_mask=get["static_mask"].astype(bool) if "static_mask" in get else None,
                flat_field=get["flat_field"].astype(np.float32) if "flat_field" in get else None,
                n_sample=int(get["n_sample"]), grid=tuple(int(v) for v in get["grid"]),
                kind_centres=get["kind_centres"].astype(np.float64),
                kind_frames=get["kind_frames"].astype(np.int64),
                reference_kind=int(get["reference_kind"]),
                mode_kind=get["mode_kind"].astype(np.int64),
                mode_mean=get["mode_mean"].astype(np.float64),
                mode_cov=get["mode_cov"].astype(np.float64),
                mode_texture=get["mode_texture"].astype(np.float64),
                mode_share=get["mode_share"].astype(np.float64),
                min_lightness=float(get["min_lightness"]),
                exposure=(tuple(float(v) for v in get["exposure"]) if "exposure" in get
                          else None),
                mode_shading=(get["mode_shading"].astype(np.float64)
                              if "mode_shading" in get else None),
                mode_lightness=(get["mode_lightness"].astype(np.float64)
                                if "mode_lightness" in get else None),
                mode_line=(get["mode_line"].astype(np.float64) if "mode_line" in get
                           else None),
                optics_mask=(get["optics_mask"].astype(bool) if "optics_mask" in get
                             else None))
        except KeyError as exc:
            raise InputError(f"adaptive background model lacks {exc.args[0]!r}: it was not "
                             "written by BackgroundModel.to_arrays; fit it again") from None

    def describe(self) -> dict:
        """A JSON-able summary (run.json, the report)."""
        masked = (0.0 if self.static_mask is None
                  else round(100.0 * float(1.0 - self.static_mask.mean()), 3))
        optics = (0.0 if self.optics_mask is None
                  else round(100.0 * float(1.0 - self.optics_mask.mean()), 3))
        gain = (None if self.flat_field is None else
                [round(float(self.flat_field.min()), 3), round(float(self.flat_field.max()), 3)])
        kinds = []
        for k, centre in enumerate(self.kind_centres):
            kinds.append(dict(
                kind=k, sample_frames=int(self.kind_frames[k]),
                lab=[round(float(v), 1) for v in centre[:3]],
                texture=round(float(centre[3] / KIND_TEXTURE_WEIGHT), 3),
                modes=int(np.count_nonzero(self.mode_kind == k))))
        return dict(method=METHOD, frame_size=[self.shape[1], self.shape[0]],
                    n_sample=self.n_sample, grid=[self.grid[1], self.grid[0]],
                    static_mask_pct=masked, optics_mask_pct=optics, flat_field_gain=gain,
                    reference_kind=self.reference_kind, kinds=kinds)

    @functools.cached_property
    def scoring(self) -> ScoringTables:
        """The arrays each frame's scoring reads, derived from the modes once per model (not
        stored with it)."""
        lab_lut, ab_lut = self._distance_tables()
        if self.flat_field is None:
            under_lit = np.zeros(self.grid, bool)
        else:
            under_lit = self.flat_field.min(axis=-1) <= np.float32(1.0 / MAX_GAIN) * 1.0001
        sd = np.sqrt(self.mode_cov[:, 0, 0])
        spreads = (np.column_stack([sd, sd]) if self.mode_lightness is None
                   else self.mode_lightness)
        return ScoringTables(
            lab_lut=lab_lut, ab_lut=ab_lut,
            texture_centre=np.ascontiguousarray(self.mode_texture[:, 0]),
            texture_below=np.ascontiguousarray(self.mode_texture[:, 1]),
            texture_above=np.ascontiguousarray(self.mode_texture[:, 2]),
            light=np.ascontiguousarray(np.column_stack([self.mode_mean[:, 0], spreads])),
            chroma_icov=np.linalg.inv(self.mode_cov[:, 1:, 1:]),
            under_lit=under_lit, dim_cue=np.where(under_lit, 2, 0).astype(np.int8))

    def _lightness_scaled(self, m: int, dl: np.ndarray) -> np.ndarray:
        """Differences of L* ``dl`` from mode ``m``'s centre rescaled so that the covariance's
        spread of L* measures them as each side's own spread would: a lighter cell in the
        spread above, a darker one in the spread below."""
        if self.mode_lightness is None:
            return dl
        return dl * lightness_factor(dl, np.sqrt(self.mode_cov[m, 0, 0]), self.mode_lightness[m])

    @property
    def analysed(self) -> np.ndarray | None:
        """(H, W) bool: the pixels neither mask leaves out (True = analysed), or None when
        neither leaves out any."""
        masks = [m for m in (self.static_mask, self.optics_mask)
                 if m is not None and not m.all()]
        if not masks:
            return None
        return masks[0] if len(masks) == 1 else masks[0] & masks[1]

    @functools.cached_property
    def _analysed_u8(self) -> np.ndarray | None:
        """:attr:`analysed` as uint8 0/1 (read-only), made once per model."""
        analysed = self.analysed
        if analysed is None:
            return None
        out = analysed.astype(np.uint8)
        out.flags.writeable = False
        return out

    def _distance_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """Colour distance of every quantised CIELAB colour to every mode: (M, L, a, b) for the
        full colour, (M, a, b) for chroma alone."""
        lc = (np.arange(_L_BINS) + 0.5) * LAB_STEP
        abc = AB_MIN + (np.arange(_AB_BINS) + 0.5) * LAB_STEP
        grid = np.stack(np.meshgrid(lc, abc, abc, indexing="ij"), axis=-1)
        n = len(self.mode_mean)
        lab = np.empty((n, _L_BINS, _AB_BINS, _AB_BINS), np.float32)
        ab = np.empty((n, _AB_BINS, _AB_BINS), np.float32)
        dark = lc < self.min_lightness
        ab_grid = grid[0, :, :, 1:]
        for m in range(n):
            icov = np.linalg.inv(self.mode_cov[m])
            diff = grid - self.mode_mean[m]
            diff[..., 0] = self._lightness_scaled(m, diff[..., 0])
            lab[m] = np.sqrt(np.einsum("...i,ij,...j->...", diff, icov, diff))
            # Too dark to have a colour: only lightness tells it from the background.
            lab[m, dark] = (np.abs(self._lightness_scaled(m, lc[dark] - self.mode_mean[m, 0]))
                            / np.sqrt(self.mode_cov[m, 0, 0]))[:, None, None]
            icov_ab = np.linalg.inv(self.mode_cov[m, 1:, 1:])
            dab = ab_grid - self.mode_mean[m, 1:]
            ab[m] = np.sqrt(np.einsum("...i,ij,...j->...", dab, icov_ab, dab))
        return lab, ab


@dataclass(frozen=True, eq=False)
class ScoringTables:
    """What scoring a frame reads of a :class:`BackgroundModel` (:attr:`BackgroundModel.scoring`).

    Attributes
    ----------
    lab_lut : (M, L, a, b) float32, ab_lut : (M, a, b) float32
        Each mode's colour distance of every CIELAB colour quantised to ``LAB_STEP`` (a*, b*
        from ``AB_MIN``): the full colour (L* alone where too dark to have one), chroma alone.
    texture_centre, texture_below, texture_above : (M,) float64
        Each mode's texture centre and spreads below and above it (contiguous).
    light : (M, 3) float64
        Each mode's L* centre and spreads below and above it.
    chroma_icov : (M, 2, 2) float64
        The inverse of each mode's covariance of a*, b*.
    under_lit : (gh, gw) bool
        Cells where the flat field is at its cap (the weakest channel's gain is 1 / MAX_GAIN,
        the others raised alike): the lamp's fall-off there is corrected only in part.
    dim_cue : (gh, gw) int8
        2 where the cells are under-lit, else 0 (the cue :func:`cell_novelty` reads).
    """

    lab_lut: np.ndarray
    ab_lut: np.ndarray
    texture_centre: np.ndarray
    texture_below: np.ndarray
    texture_above: np.ndarray
    light: np.ndarray
    chroma_icov: np.ndarray
    under_lit: np.ndarray
    dim_cue: np.ndarray


def lightness_factor(dl: np.ndarray, sd: float, spreads: np.ndarray) -> np.ndarray:
    """The factor that turns differences of L* ``dl`` from a mode whose covariance spreads L*
    by ``sd`` into differences in that spread's units, lighter and darker by their own
    ``spreads`` (below, above)."""
    return np.where(dl > 0, sd / spreads[1], sd / spreads[0])


# --------------------------------------------------------------------------- features
def grid_size(shape: tuple[int, int], width: int) -> tuple[int, int]:
    h, w = shape
    gw = min(w, width)
    return max(1, round(h * gw / w)), gw


@dataclass(frozen=True, eq=False)
class CellGrid:
    """A frame averaged down to the model's grid of cells (:func:`frame_cells`)."""

    lab: np.ndarray     # (gh, gw, 3) float32 CIELAB after the flat field
    tex: np.ndarray     # (gh, gw) float32 log RMS gradient after the flat field
    valid: np.ndarray   # (gh, gw) bool: every pixel of the cell analysed
    shade: np.ndarray   # (gh, gw, 2) float32 coarse slope of L* (shading) along x, y, per cell
    clipped: np.ndarray  # (gh, gw) bool: a channel at the top of its range (no colour)
    steepness: np.ndarray  # (gh, gw) float32: the length of shade (np.hypot of its two)
    smooth: np.ndarray | None = None  # (gh, gw) float32 L* smoothed over the valid cells


def frame_cells(frame: np.ndarray, grid: tuple[int, int], flat: np.ndarray | None,
                valid_px: np.ndarray | None, gray: np.ndarray | None = None,
                exposure: tuple[float, float] | None = None) -> CellGrid:
    """A frame's cells; ``exposure`` = (the run's exposure level, the largest gain): each
    frame is scaled to that level after the flat field (auto-exposure, range to the ice)."""
    gh, gw = grid
    small = resize_area(frame, (gw, gh)).astype(np.float32)
    small *= 1.0 / 255.0
    if gray is None:
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    # Texture: gradients at twice the grid's resolution (fine enough for platelets and
    # frazil crystals, 4x fewer pixels than the frame), their energy averaged into cells.
    th, tw = min(gray.shape[0], 2 * gh), min(gray.shape[1], 2 * gw)
    fine = resize_area(gray, (tw, th))
    if (th, tw) == (2 * gh, 2 * gw) and th > 2 and tw > 2 and fine.dtype == np.uint8:
        energy = gradient_energy_down(fine)  # what the lines below compute, in one pass
    else:
        # (from uint8: whole numbers, exact in float32 as from a float32 copy)
        gx = cv2.Sobel(fine, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(fine, cv2.CV_32F, 0, 1, ksize=3)
        energy = np.multiply(gx, gx, out=gx)
        energy += np.multiply(gy, gy, out=gy)
        if th > 2 and tw > 2:
            # The derivative across the frame's edge is not measured there: take the next
            # row's.
            energy[0], energy[-1] = energy[1], energy[-2]
            energy[:, 0], energy[:, -1] = energy[:, 1], energy[:, -2]
        energy = cv2.resize(energy, (gw, gh), interpolation=cv2.INTER_AREA)
    valid = valid_cells(valid_px, grid)
    # Texture is a property of a neighbourhood: the energy of one cell alone is as noisy as a
    # chi-square of a few pixels. Masked cells are no data: their edges (burned-in text, a
    # vehicle part) would otherwise lend texture to the valid cells beside them.
    energy = _masked_smooth(energy, valid, lambda x: cv2.blur(x, (3, 3),
                                                             borderType=cv2.BORDER_REFLECT))
    tex = 0.5 * np.log1p(energy)
    raw_top = channel_max(small)
    if flat is not None:
        small /= flat
        # Gradients scale with the illumination: remove its log gain.
        tex -= _log_grey_gain(flat)
    if exposure is not None:
        level = exposure_level(small, valid)
        if level > 0.0:
            target, most = exposure
            gain = float(np.clip(target / level, 1.0 / most, most))
            small *= gain
            tex += np.log(gain)
    # A cell whose brightest channel reached the sensor's top (in the frame, or lifted past it
    # by the flat field and the exposure) lost its colour to clipping - a lit highlight turns
    # cyan or white: only its lightness is compared.
    clipped = np.maximum(raw_top, channel_max(small)) >= _CLIPPED
    np.clip(small, 0.0, 1.0, out=small)
    lab = cv2.cvtColor(small, cv2.COLOR_BGR2Lab)
    shade, steepness, smooth = cell_shading(lab[..., 0], valid)
    return CellGrid(lab=lab, tex=tex.astype(np.float32), valid=valid, clipped=clipped,
                  shade=shade, steepness=steepness, smooth=smooth)


def _log_grey_gain(flat: np.ndarray) -> np.ndarray:
    """``np.log(flat @ GREY)``: the flat field's log gain of grey, per cell; the last answer is
    kept (a run's frames share one flat field)."""
    last = _LAST.get("flat")
    if last is not None and last[0] is flat:
        return last[1]
    gain = np.log(flat @ GREY)
    gain.flags.writeable = False
    _LAST["flat"] = (flat, gain)
    return gain


def resize_area(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``cv2.resize(image, size, interpolation=cv2.INTER_AREA)`` of a uint8 image; by
    :func:`area_down` (the same numbers, in about half the time) when both sides shrink by
    one whole factor of 3 to 16 (a 1080p frame to the default grid: 6)."""
    h, w = image.shape[:2]
    k = w // size[0]
    if (image.dtype == np.uint8 and 3 <= k <= 16 and w == k * size[0] and h == k * size[1]
            and image.flags.c_contiguous):
        channels = 1 if image.ndim == 2 else image.shape[2]
        flat = image.reshape(h, w * channels)
        kernel = AREA_DOWN.get((k, channels))
        down = area_down(flat, k, channels) if kernel is None else kernel(flat)
        return down.reshape(size[1], size[0], *image.shape[2:])
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


def channel_max(values: np.ndarray) -> np.ndarray:
    """The largest of the 3 channels (last axis): ``values.max(axis=-1)``, at a fifth of the
    cost of NumPy's reduction over so short an axis."""
    return np.maximum(np.maximum(values[..., 0], values[..., 1]), values[..., 2])


# Shading is the slope of lightness over a few cells: a bump or a dip in the ice, lit from one
# side, is lighter on one flank and darker on the other, with no texture or colour of its own.
_SHADE_SIGMA = 2.0  # cells: above the grid's noise, below the size of the smallest anomaly


def cell_shading(light: np.ndarray, valid: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(gh, gw, 2) float32: the slope of L* along x and y (per cell) after smoothing the
    valid cells over ``_SHADE_SIGMA`` cells; (gh, gw) its length; and that smoothed L*.
    Masked cells take the lightness of the valid cells around them, so a mask's edge is no
    slope (the frame's median there would be a step wherever the ice beside the mask is
    lighter or darker than the frame as a whole)."""
    smooth = _masked_smooth(light, valid, lambda x: cv2.GaussianBlur(
        x, (0, 0), _SHADE_SIGMA, borderType=cv2.BORDER_REFLECT))
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REFLECT)
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REFLECT)
    gx *= np.float32(1.0 / 8.0)
    gy *= np.float32(1.0 / 8.0)
    return np.stack([gx, gy], axis=-1), np.hypot(gx, gy), smooth


# Thin lines (a crack, a lead, a sea whip, a cable): a cell or two wide, so the grid's cells
# average them into their surround and each cell alone is barely novel; along their length
# they are. A line's contrast is measured on each side of a cell along it: the mean L* of
# LINE_HALF cells one way minus the mean of the two parallel rows of cells _LINE_FLANK cells
# to either side, and likewise the other way; a line runs through the cell when both halves
# agree (a speck lies on one half only), in one of _LINE_ANGLES directions.
LINE_HALF, _LINE_FLANK, _LINE_ANGLES = 4, 2, 8


def _line_offsets() -> tuple[np.ndarray, np.ndarray]:
    """(K, LINE_HALF, 2) int64: per direction, the (row, column) offsets of one half's cells
    (1.._LINE_HALF cells along it, to the nearest cell); (K, 2) int64: the offset of the
    flanks (_LINE_FLANK cells across)."""
    along, flank = [], []
    for k in range(_LINE_ANGLES):
        angle = np.pi * k / _LINE_ANGLES
        dx, dy = np.cos(angle), np.sin(angle)
        along.append([(round(t * dy), round(t * dx)) for t in range(1, LINE_HALF + 1)])
        flank.append((round(_LINE_FLANK * dx), round(-_LINE_FLANK * dy)))
    return np.array(along, np.int64), np.array(flank, np.int64)


LINE_ALONG, LINE_FLANKS = _line_offsets()


def cell_lines(cells: CellGrid, where: np.ndarray | None = None) -> np.ndarray:
    """(gh, gw) float32: the contrast (L*, darker < 0) of the strongest thin line through
    each valid cell (or each cell of ``where``, a (gh, gw) bool; 0 elsewhere): of the two
    halves' and the cell's own contrasts, where they agree in sign, the weakest; 0 where no
    direction has them agree. Masked cells take the smoothed lightness of the valid cells
    around them (as the shading), so a mask's edge is no line. No line is measured where a
    half or a flank would leave the frame: mirrored, anything the edge cuts across (a
    bubble's sides) would be doubled into a line."""
    light = cells.lab[..., 0]
    filled = light if cells.valid.all() else np.where(cells.valid, light, cells.smooth)
    pick = cells.valid if where is None else where & cells.valid
    idx = np.flatnonzero(pick)
    values = np.zeros(len(idx), np.float32)
    line_contrast(np.ascontiguousarray(filled, np.float32), idx, LINE_ALONG, LINE_FLANKS,
                  values)
    out = np.zeros(light.shape, np.float32)
    out.ravel()[idx] = values
    return out


def _masked_smooth(values: np.ndarray, valid: np.ndarray, smooth) -> np.ndarray:
    """``smooth`` (a linear filter) of the valid cells' ``values`` alone: a normalised
    convolution, smooth(values * valid) / smooth(valid). Cells with no valid cell within the
    filter's reach take the valid cells' median. All cells valid: ``smooth(values)``."""
    if valid.all() or not valid.any():
        return smooth(values)
    weight = valid.astype(np.float32)
    total = smooth(weight)
    out = smooth(np.where(valid, values, 0.0).astype(np.float32))
    reached = total > 1e-3
    out[reached] /= total[reached]
    out[~reached] = np.median(values[valid])
    return out


def valid_cells(valid_px: np.ndarray | None, grid: tuple[int, int]) -> np.ndarray:
    """(gh, gw) bool: cells all of whose pixels are analysed. The last answer is kept: a run's
    frames share one mask, and a frame's pixels cost more to average than to compare."""
    if valid_px is None:
        return np.ones(grid, bool)
    last = _LAST.get("cells")
    if (last is not None and last[1] == tuple(grid) and last[0].shape == valid_px.shape
            and np.array_equal(last[0], valid_px)):
        return last[2].copy()
    cover = cv2.resize(valid_px.astype(np.float32), grid[::-1], interpolation=cv2.INTER_AREA)
    valid = cover > 0.999
    _LAST["cells"] = (valid_px.copy(), tuple(grid), valid.copy())  # replaced whole
    return valid


_LAST: dict[str, tuple] = {}  # answers kept for the next frame of a run (see their users)


def exposure_level(small: np.ndarray, valid: np.ndarray) -> float:
    """A frame's exposure: the median grey (0..1) of its valid cells after the flat field
    (every third cell each way: as good a median). A bright anomaly smaller than half the
    frame does not move it."""
    v = valid[::3, ::3]
    if not v.any():
        return 0.0
    return float(np.median(_cells_of(small[::3, ::3], v) @ GREY))


def _cells_of(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``values[valid]``, the same rows in the same order; a copy without the boolean index
    when every cell is valid."""
    return values.reshape(-1, *values.shape[2:]) if valid.all() else values[valid]


def combined_valid(model: BackgroundModel, mask: np.ndarray | None) -> np.ndarray | None:
    """Analysed pixels (uint8 0/1): the user's mask and the model's static and optics masks."""
    analysed = model._analysed_u8
    if analysed is None:
        return mask
    return analysed if mask is None else analysed & mask


def frame_descriptor(cells: CellGrid) -> np.ndarray:
    """A frame's median colour and texture (every third cell each way: the median of a
    ninth of the cells is as good, at a ninth of the cost)."""
    v = cells.valid[::3, ::3]
    if not v.any():
        v = cells.valid
        if not v.any():
            return np.zeros(4)
        lab, tex = np.median(cells.lab[v], axis=0), np.median(cells.tex[v])
    else:
        lab = np.median(_cells_of(cells.lab[::3, ::3], v), axis=0)
        tex = np.median(_cells_of(cells.tex[::3, ::3], v))
    return np.array([*lab, KIND_TEXTURE_WEIGHT * tex], np.float64)
