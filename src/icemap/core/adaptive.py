"""icemap's ``adaptive`` method: flag what is unusual for this run's own background.

Beyond the paper (whose hue band and point rule assume evenly lit blue ice). A background model
is fitted once per run on a sample of its frames (:func:`fit_background`): a static mask (burned-in
text, vehicle parts: pixels that do not change with the scene), a flat field (vignetting, the
lamp's hot spot), and scene kinds (frames of similar colour and texture), each with a few
background modes of colour (CIELAB) and texture (log gradient energy). Each frame is then scored
alone against that model (:func:`adaptive_anomalies`): regions that no background mode explains,
in colour, brightness or texture, are detections. docs/algorithms.md describes it.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from icemap.config import AdaptiveParams
from icemap.core._adaptive_kernels import cell_novelty
from icemap.core.results import Detection
from icemap.core.validate import check_frame, check_mask
from icemap.errors import InputError

METHOD = "adaptive"
# Texture (log RMS gradient, ~0..5) is weighed x 10 against CIELAB units when scene kinds are
# told apart: a change of 0.5 (gradients 1.6 x stronger) counts as much as 5 colour units.
_KIND_TEXTURE_WEIGHT = 10.0
# A flat field corrects illumination by at most this factor: beyond it (black water outside
# the lamp's cone) correcting would only amplify noise and marine snow.
_MAX_GAIN = 2.0
# Look-up tables of colour distance: CIELAB quantised to 2 units, a* and b* clipped to +-64
# (anything beyond is far from every under-water background anyway).
_L_BINS, _AB_BINS, _STEP, _AB_MIN = 51, 64, 2.0, -64.0
_REASONS = ("colour", "brightness", "texture")
_GREY = np.array([0.114, 0.587, 0.299], np.float32)  # OpenCV's BGR -> grey weights


@dataclass(frozen=True, eq=False)
class BackgroundModel:
    """What one run's background looks like; fitted by :func:`fit_background`.

    Attributes
    ----------
    shape : (H, W)
        Frame size the model was fitted on.
    static_mask : (H, W) bool array or None
        True = analysed; False = static (overlays, vehicle parts). None for a single image.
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
        if self.static_mask is not None:
            out["static_mask"] = self.static_mask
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
                min_lightness=float(get["min_lightness"]))
        except KeyError as exc:
            raise InputError(f"adaptive background model lacks {exc.args[0]!r}: it was not "
                             "written by BackgroundModel.to_arrays; fit it again") from None

    def describe(self) -> dict:
        """A JSON-able summary (run.json, the report)."""
        masked = (0.0 if self.static_mask is None
                  else round(100.0 * float(1.0 - self.static_mask.mean()), 3))
        gain = (None if self.flat_field is None else
                [round(float(self.flat_field.min()), 3), round(float(self.flat_field.max()), 3)])
        kinds = []
        for k, centre in enumerate(self.kind_centres):
            kinds.append(dict(
                kind=k, sample_frames=int(self.kind_frames[k]),
                lab=[round(float(v), 1) for v in centre[:3]],
                texture=round(float(centre[3] / _KIND_TEXTURE_WEIGHT), 3),
                modes=int(np.count_nonzero(self.mode_kind == k))))
        return dict(method=METHOD, frame_size=[self.shape[1], self.shape[0]],
                    n_sample=self.n_sample, grid=[self.grid[1], self.grid[0]],
                    static_mask_pct=masked, flat_field_gain=gain,
                    reference_kind=self.reference_kind, kinds=kinds)

    @functools.cached_property
    def _texture_centre(self) -> np.ndarray:
        return np.ascontiguousarray(self.mode_texture[:, 0])

    @functools.cached_property
    def _texture_below(self) -> np.ndarray:
        return np.ascontiguousarray(self.mode_texture[:, 1])

    @functools.cached_property
    def _texture_above(self) -> np.ndarray:
        return np.ascontiguousarray(self.mode_texture[:, 2])

    @functools.cached_property
    def _tables(self) -> tuple[np.ndarray, np.ndarray]:
        """Colour distance of every quantised CIELAB colour to every mode: (M, L, a, b) for the
        full colour, (M, a, b) for chroma alone. Built once per model, not stored."""
        lc = (np.arange(_L_BINS) + 0.5) * _STEP
        abc = _AB_MIN + (np.arange(_AB_BINS) + 0.5) * _STEP
        grid = np.stack(np.meshgrid(lc, abc, abc, indexing="ij"), axis=-1)
        n = len(self.mode_mean)
        lab = np.empty((n, _L_BINS, _AB_BINS, _AB_BINS), np.float32)
        ab = np.empty((n, _AB_BINS, _AB_BINS), np.float32)
        dark = lc < self.min_lightness
        ab_grid = grid[0, :, :, 1:]
        for m in range(n):
            icov = np.linalg.inv(self.mode_cov[m])
            diff = grid - self.mode_mean[m]
            lab[m] = np.sqrt(np.einsum("...i,ij,...j->...", diff, icov, diff))
            # Too dark to have a colour: only lightness tells it from the background.
            lab[m, dark] = (np.abs(lc[dark] - self.mode_mean[m, 0])
                            / np.sqrt(self.mode_cov[m, 0, 0]))[:, None, None]
            icov_ab = np.linalg.inv(self.mode_cov[m, 1:, 1:])
            dab = ab_grid - self.mode_mean[m, 1:]
            ab[m] = np.sqrt(np.einsum("...i,ij,...j->...", dab, icov_ab, dab))
        return lab, ab


@dataclass(frozen=True)
class AdaptiveResult:
    """What the adaptive method says about one frame."""

    detections: tuple[Detection, ...]
    colour_novelty_pct: float
    texture_novelty: float
    scene_kind: int

    def as_record(self) -> dict:
        return dict(colour_novelty_pct=self.colour_novelty_pct,
                    texture_novelty=self.texture_novelty, scene_kind=self.scene_kind)


# --------------------------------------------------------------------------- features
def _grid_size(shape: tuple[int, int], width: int) -> tuple[int, int]:
    h, w = shape
    gw = min(w, width)
    return max(1, round(h * gw / w)), gw


@dataclass(frozen=True, eq=False)
class _Cells:
    lab: np.ndarray     # (gh, gw, 3) float32 CIELAB after the flat field
    tex: np.ndarray     # (gh, gw) float32 log RMS gradient after the flat field
    valid: np.ndarray   # (gh, gw) bool: every pixel of the cell analysed


def _cells(frame: np.ndarray, grid: tuple[int, int], flat: np.ndarray | None,
           valid_px: np.ndarray | None, gray: np.ndarray | None = None) -> _Cells:
    gh, gw = grid
    small = cv2.resize(frame, (gw, gh), interpolation=cv2.INTER_AREA).astype(np.float32)
    small *= 1.0 / 255.0
    if gray is None:
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    # Texture: gradients at twice the grid's resolution (fine enough for platelets and
    # frazil crystals, 4x fewer pixels than the frame), their energy averaged into cells.
    th, tw = min(gray.shape[0], 2 * gh), min(gray.shape[1], 2 * gw)
    fine = cv2.resize(gray, (tw, th), interpolation=cv2.INTER_AREA).astype(np.float32)
    gx = cv2.Sobel(fine, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(fine, cv2.CV_32F, 0, 1, ksize=3)
    energy = gx * gx + gy * gy
    if th > 2 and tw > 2:
        # The derivative across the frame's edge is not measured there: take the next row's.
        energy[0], energy[-1] = energy[1], energy[-2]
        energy[:, 0], energy[:, -1] = energy[:, 1], energy[:, -2]
    energy = cv2.resize(energy, (gw, gh), interpolation=cv2.INTER_AREA)
    # Texture is a property of a neighbourhood: the energy of one cell alone is as noisy as a
    # chi-square of a few pixels.
    energy = cv2.blur(energy, (3, 3), borderType=cv2.BORDER_REFLECT)
    tex = 0.5 * np.log1p(energy)
    if flat is not None:
        small /= flat
        np.clip(small, 0.0, 1.0, out=small)
        # Gradients scale with the illumination: remove its log gain.
        tex -= np.log(flat @ _GREY)
    lab = cv2.cvtColor(small, cv2.COLOR_BGR2Lab)
    if valid_px is None:
        valid = np.ones(grid, bool)
    else:
        cover = cv2.resize(valid_px.astype(np.float32), (gw, gh), interpolation=cv2.INTER_AREA)
        valid = cover > 0.999
    return _Cells(lab=lab, tex=tex.astype(np.float32), valid=valid)


def _combined_valid(model: BackgroundModel, mask: np.ndarray | None) -> np.ndarray | None:
    """Analysed pixels (uint8 0/1): the user's mask and the model's static mask."""
    if model.static_mask is None or model.static_mask.all():
        return mask
    static = model.static_mask.astype(np.uint8)
    return static if mask is None else static & mask


def _descriptor(cells: _Cells) -> np.ndarray:
    """A frame's median colour and texture (every third cell each way: the median of a
    ninth of the cells is as good, at a ninth of the cost)."""
    v = cells.valid[::3, ::3]
    if not v.any():
        v = cells.valid
        if not v.any():
            return np.zeros(4)
        lab, tex = np.median(cells.lab[v], axis=0), np.median(cells.tex[v])
    else:
        lab = np.median(cells.lab[::3, ::3][v], axis=0)
        tex = np.median(cells.tex[::3, ::3][v])
    return np.array([*lab, _KIND_TEXTURE_WEIGHT * tex], np.float64)


# --------------------------------------------------------------------------- fit
def fit_background(frames: Sequence[np.ndarray], /, *, mask: np.ndarray | None = None,
                   params: AdaptiveParams = AdaptiveParams()) -> BackgroundModel:
    """Fit a run's background model on a sample of its frames.

    Parameters
    ----------
    frames : sequence of (H, W, 3) uint8 BGR arrays
        A sample spread over the input, in time order, all of one size.
    mask : (H, W) array, optional
        The user's valid pixels (non-zero = analysed).
    params : AdaptiveParams

    Returns
    -------
    BackgroundModel
        One frame gives no static mask and a single scene kind whose modes are the frame's own
        dominant colours. The same sample always gives the same model.

    Examples
    --------
    >>> frame = np.zeros((90, 160, 3), np.uint8); frame[:] = (200, 80, 20)
    >>> model = fit_background([frame])
    >>> model.n_kinds, model.static_mask is None
    (1, True)
    """
    frames = list(frames)
    if not frames:
        raise InputError("fit_background needs at least one frame, got none")
    for i, f in enumerate(frames):
        check_frame(f, f"frames[{i}]")
        if f.shape != frames[0].shape:
            raise InputError(f"frames[{i}] has shape {f.shape} but frames[0] has "
                             f"{frames[0].shape}: the sample must be of one frame size")
    shape = frames[0].shape[:2]
    user = check_mask(mask, shape)
    grid = _grid_size(shape, params.grid_width)
    smalls = np.stack([cv2.resize(f, (grid[1], grid[0]), interpolation=cv2.INTER_AREA)
                       for f in frames]).astype(np.float32) / 255.0
    user_grid = (np.ones(grid, bool) if user is None else
                 cv2.resize(user.astype(np.float32), (grid[1], grid[0]),
                            interpolation=cv2.INTER_AREA) > 0.999)
    median = np.median(smalls, axis=0) if len(frames) > 1 else smalls[0]
    flat = _flat_field(median, user_grid, params.flat_degree)
    static_mask = None
    if len(frames) > 1:
        static = _static_pixels(frames, user, flat, params)
        static_mask = ~static
        if static.any():
            # Refit the illumination without the static pixels.
            static_grid = cv2.resize(static.astype(np.float32), (grid[1], grid[0]),
                                     interpolation=cv2.INTER_AREA) > 0.0
            flat = _flat_field(median, user_grid & ~static_grid, params.flat_degree)
    model_valid = user if static_mask is None else (
        static_mask.astype(np.uint8) if user is None else static_mask.astype(np.uint8) & user)
    cells = [_cells(f, grid, flat, model_valid) for f in frames]
    desc = np.stack([_descriptor(c) for c in cells])
    centres, labels = _scene_kinds(desc, params.kind_radius, params.max_kinds)
    modes = []
    for k in range(len(centres)):
        members = [c for c, lab in zip(cells, labels) if lab == k]
        for mode in _background_modes(members, params):
            modes.append((k, *mode))
    counts = np.bincount(labels, minlength=len(centres)).astype(np.int64)
    return BackgroundModel(
        shape=shape, static_mask=static_mask, flat_field=flat, n_sample=len(frames), grid=grid,
        kind_centres=centres, kind_frames=counts,
        reference_kind=_reference_kind(centres, counts, params.min_lightness),
        mode_kind=np.array([m[0] for m in modes], np.int64),
        mode_mean=np.array([m[1] for m in modes], np.float64).reshape(-1, 3),
        mode_cov=np.array([m[2] for m in modes], np.float64).reshape(-1, 3, 3),
        mode_texture=np.array([m[3] for m in modes], np.float64).reshape(-1, 3),
        mode_share=np.array([m[4] for m in modes], np.float64),
        min_lightness=params.min_lightness)


def _reference_kind(centres: np.ndarray, counts: np.ndarray, min_lightness: float) -> int:
    """The run's clean-ice background: of the kinds holding at least a tenth of the sample and
    light enough to have a colour, the least yellow (lowest b*). What colours ice - algae,
    sediment - absorbs blue first, so it raises b*; the water and clean ice are blue."""
    common = [k for k in range(len(centres))
              if counts[k] >= 0.1 * counts.sum() and centres[k, 0] >= min_lightness]
    if not common:
        return int(np.argmax(counts))
    return min(common, key=lambda k: (centres[k, 2], k))


def _poly_terms(x: np.ndarray, y: np.ndarray, degree: int) -> np.ndarray:
    return np.stack([x ** i * y ** j for i in range(degree + 1) for j in range(degree + 1 - i)],
                    axis=-1)


def _flat_field(median: np.ndarray, valid: np.ndarray, degree: int) -> np.ndarray | None:
    """Illumination gain (gh, gw, 3), mean 1 over valid cells: a robust polynomial fit to the
    log of the sample's per-cell median. Scene content averages out over a moving sample; what
    stays is the lamp and the lens."""
    if degree == 0 or not valid.any():
        return None
    gh, gw = median.shape[:2]
    y, x = np.mgrid[0:gh, 0:gw]
    x = (x + 0.5) / gw * 2 - 1
    y = (y + 0.5) / gh * 2 - 1
    terms = _poly_terms(x, y, degree)
    # Every other cell each way is plenty for a smooth surface of a few terms.
    sub = np.zeros((gh, gw), bool)
    sub[::2, ::2] = True
    valid = valid & sub if (valid & sub).sum() >= 100 else valid
    flat = np.empty(median.shape, np.float32)
    for ch in range(3):
        value = np.log(np.maximum(median[..., ch], 1.0 / 255.0))
        use = valid & (median[..., ch] > 4.0 / 255.0)
        if use.sum() < terms.shape[-1] * 4:
            return None
        for _ in range(4):
            coef, *_ = np.linalg.lstsq(terms[use], value[use], rcond=None)
            fit = terms @ coef
            resid = value - fit
            spread = 1.4826 * np.median(np.abs(resid[use])) + 0.02
            use = valid & (np.abs(resid) < 3.0 * spread) & (median[..., ch] > 4.0 / 255.0)
        gain = np.exp(fit)
        gain /= gain[valid].mean()
        flat[..., ch] = np.maximum(gain, 1.0 / _MAX_GAIN)
    return flat


def _static_pixels(frames: list[np.ndarray], user: np.ndarray | None,
                   flat: np.ndarray | None, params: AdaptiveParams) -> np.ndarray:
    """(H, W) bool: pixels that keep one colour, unlike the scene, while the scene changes.

    Between two sampled frames in which the scene changed (mean absolute change above
    ``static_scene_change``) a pixel is *steady* when it changed by at most
    ``static_tolerance`` and differs from both frames' median colour by more than
    ``static_contrast`` (after the flat field): smooth ice is steady too, but looks like the
    scene. A pixel steady in at least ``static_min_share`` of those pairs is static. A moving
    animal is never steady for long at one place; a caption shown for part of the run is.
    """
    h, w = frames[0].shape[:2]
    sh, sw = _grid_size((h, w), params.static_width)
    stack = np.stack([cv2.resize(f, (sw, sh), interpolation=cv2.INTER_AREA) for f in frames])
    stack = stack.astype(np.float32)
    valid = (np.ones((sh, sw), bool) if user is None else
             cv2.resize(user, (sw, sh), interpolation=cv2.INTER_NEAREST) != 0)
    corrected = stack
    if flat is not None:
        corrected = stack / cv2.resize(flat, (sw, sh), interpolation=cv2.INTER_LINEAR)
    modes = np.stack([np.median(c[valid], axis=0) for c in corrected])
    distinct = np.abs(corrected - modes[:, None, None, :]).max(axis=-1) > params.static_contrast
    change = np.abs(np.diff(stack, axis=0)).max(axis=-1)
    # How much the scene changed between two sampled frames, smoothed first: sensor and
    # compression noise and a pixel of jitter are no change of the scene.
    smooth = [cv2.GaussianBlur(g, (0, 0), 2.0) for g in stack @ _GREY]
    scene = np.array([np.quantile(np.abs(b - a)[valid], 0.9)
                      for a, b in zip(smooth, smooth[1:])])
    informative = scene > params.static_scene_change
    steady = (change <= params.static_tolerance) & distinct[1:] & distinct[:-1]
    static = _steady_share(steady, informative, params) & valid
    if static.any():
        # Did the scene change at all during the sample (the view moved by 2 % of its width,
        # or the scene itself changed)? While the camera only jitters over a still scene, its
        # objects keep still too and nothing tells them from an overlay (a 1-s ROV clip).
        gray = stack @ _GREY
        hidden = cv2.dilate((static | ~valid).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        rng = np.random.default_rng(0)
        if not any(_view_changed(gray[0], gray[i], hidden, rng, 0.02 * sw,
                                 params.static_scene_change) for i in range(1, len(gray))):
            static[:] = False
    if not static.any():
        return np.zeros((h, w), bool)
    static = cv2.dilate(static.astype(np.uint8), np.ones((5, 5), np.uint8))
    return cv2.resize(static, (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)


def _steady_share(steady: np.ndarray, informative: np.ndarray, params: AdaptiveParams
                  ) -> np.ndarray:
    if informative.sum() < 2:
        return np.zeros(steady.shape[1:], bool)
    return steady[informative].mean(axis=0) >= params.static_min_share


def _view_changed(a: np.ndarray, b: np.ndarray, hidden: np.ndarray,
                  rng: np.random.Generator, shift_px: float, min_change: float) -> bool:
    """Did the scene change between two grey frames, leaving out their ``hidden`` (static or
    invalid) pixels: did the view shift by ``shift_px`` or more, change beyond recognition, or
    still differ by more than ``min_change`` DN on average once aligned (a fixed camera over
    ice that changes)? Jitter of a pixel or two, sensor noise and marine snow are no change.
    Hidden pixels are filled with noise drawn anew for each frame: they favour no shift."""
    frames = []
    for g in (a, b):
        g = g.copy()
        shown = g[~hidden]
        g[hidden] = rng.normal(shown.mean(), shown.std() + 1.0, int(hidden.sum()))
        frames.append(g.astype(np.float32))
    window = cv2.createHanningWindow(a.shape[::-1], cv2.CV_32F)
    (dx, dy), response = cv2.phaseCorrelate(frames[0], frames[1], window)
    if response < 0.2 or np.hypot(dx, dy) >= shift_px:
        return True
    shift = np.float32([[1, 0, -dx], [0, 1, -dy]])
    aligned = cv2.warpAffine(b.astype(np.float32), shift, a.shape[::-1],
                             flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    # Compared smoothed: fine texture differs after any sub-pixel shift and compression.
    diff = cv2.GaussianBlur(a.astype(np.float32) - aligned, (0, 0), 2.0)
    m = int(np.ceil(max(abs(dx), abs(dy)))) + 6
    keep = ~hidden[m:-m, m:-m]
    return float(np.abs(diff[m:-m, m:-m])[keep].mean()) > min_change


def _scene_kinds(desc: np.ndarray, radius: float, max_kinds: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """k-means on the frames' descriptors, adding the farthest frame as a new kind until every
    frame lies within ``radius`` of its kind's centre (or ``max_kinds`` is reached)."""
    centres = np.median(desc, axis=0)[None]
    while True:
        for _ in range(20):
            dist = np.linalg.norm(desc[:, None] - centres[None], axis=-1)
            labels = dist.argmin(axis=1)
            new = np.stack([np.median(desc[labels == k], axis=0) if (labels == k).any()
                            else centres[k] for k in range(len(centres))])
            if np.allclose(new, centres):
                break
            centres = new
        dist = np.linalg.norm(desc - centres[labels], axis=-1)
        if dist.max() <= radius or len(centres) >= max_kinds:
            break
        centres = np.vstack([centres, desc[dist.argmax()]])
    # Drop kinds left without frames; number kinds by first appearance in the sample.
    order = list(dict.fromkeys(labels.tolist()))
    remap = {old: new for new, old in enumerate(order)}
    return centres[order], np.array([remap[v] for v in labels.tolist()], np.int64)


def _background_modes(cells: list[_Cells], params: AdaptiveParams):
    """The background modes of one scene kind: (mean, cov, texture (centre, sigma), share).

    As few modes as explain the kind's sampled cells: one robust Gaussian first, more (k-means
    in colour and texture) only while over 5 % of the cells lie beyond 3 standard deviations of
    every mode. Splitting a unimodal cloud would leave its tails to narrow modes, and make the
    ordinary extremes of the background novel.
    """
    lab = np.concatenate([c.lab[c.valid] for c in cells]).astype(np.float64)
    tex = np.concatenate([c.tex[c.valid] for c in cells]).astype(np.float64)
    if len(lab) > 60000:  # an even subsample: deterministic, and enough for a few modes
        keep = np.linspace(0, len(lab) - 1, 60000).astype(np.int64)
        lab, tex = lab[keep], tex[keep]
    feats = np.column_stack([lab, _KIND_TEXTURE_WEIGHT * tex]).astype(np.float32)
    best = None
    for k in range(1, max(1, min(params.max_modes, len(feats) // 50)) + 1):
        if k > 1:
            cv2.setRNGSeed(0)
            criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 0.01)
            _, labels, _ = cv2.kmeans(feats, k, None, criteria, 1, cv2.KMEANS_PP_CENTERS)
            labels = labels.ravel()
        else:
            labels = np.zeros(len(feats), np.int64)
        modes, dist = _fit_modes(lab, tex, labels, k, params)
        best = modes
        if np.mean(dist > 3.0) < 0.05:
            break
    return best


# Consistency factor of a covariance estimated from the cells within 3 standard deviations in
# 3-D (chi-square: P(chi2_3 <= 9) / P(chi2_5 <= 9)): the trimmed cloud is narrower than the mode.
_TRIM_D2, _TRIM_FACTOR = 9.0, 0.9707 / 0.8909
_Z99 = 2.3263  # standard normal quantile of 0.99
_CHI2_3_95 = 7.8147  # chi-square (3 degrees of freedom) quantile of 0.95


def _fit_modes(lab, tex, labels, k, params: AdaptiveParams):
    floor = params.colour_floor ** 2 * np.eye(3)
    shares = np.bincount(labels, minlength=k) / len(labels)
    modes = []
    dist = np.full(len(lab), np.inf)
    for m in np.argsort(-shares, kind="stable"):
        if shares[m] < params.min_mode_share and modes:
            continue
        x, t = lab[labels == m], tex[labels == m]
        keep = np.ones(len(x), bool)
        for _ in range(3):  # trimmed estimate: the anomalies in the sample do not widen it
            mean = np.median(x[keep], axis=0)
            cov = np.cov(x[keep].T) * _TRIM_FACTOR if keep.sum() > 3 else np.zeros((3, 3))
            cov = cov + floor
            diff = x - mean
            d2 = np.einsum("ni,ij,nj->n", diff, np.linalg.inv(cov), diff)
            keep = d2 < _TRIM_D2
        # Heavy tails: widen the mode until 95 % of its cells lie within the Gaussian's 95 %
        # (a Gaussian is left as it is; anomalies of the sample are fewer than 5 %).
        q95 = float(np.quantile(d2, 0.95))
        if q95 > _CHI2_3_95:
            cov = cov * (q95 / _CHI2_3_95)
            keep = d2 * (_CHI2_3_95 / q95) < _TRIM_D2
        # Texture: the median and a spread on each side from the 1st and 99th percentiles
        # (log gradient energy is skewed, and its tails are the background's own).
        lo, t_c, hi = (float(v) for v in np.quantile(t[keep], [0.01, 0.5, 0.99]))
        below = float(np.hypot((t_c - lo) / _Z99, params.texture_floor))
        above = float(np.hypot((hi - t_c) / _Z99, params.texture_floor))
        modes.append((mean, cov, (t_c, below, above), float(shares[m])))
        diff = lab - mean
        d_col = np.sqrt(np.einsum("ni,ij,nj->n", diff, np.linalg.inv(cov), diff))
        d_tex = np.where(tex > t_c, (tex - t_c) / above, (t_c - tex) / below)
        dist = np.minimum(dist, np.maximum(d_col, d_tex))
    return modes, dist


# --------------------------------------------------------------------------- per frame
def adaptive_anomalies(frame: np.ndarray, /, *, model: BackgroundModel,
                       mask: np.ndarray | None = None,
                       params: AdaptiveParams = AdaptiveParams(),
                       gray: np.ndarray | None = None) -> AdaptiveResult:
    """Regions of one frame that the run's background does not explain.

    Parameters
    ----------
    frame : (H, W, 3) uint8 BGR array
        Of the size the model was fitted on.
    model : BackgroundModel
        From :func:`fit_background`.
    mask : (H, W) array, optional
        The user's valid pixels (non-zero); the model's static mask is applied as well.
    params : AdaptiveParams
    gray : (H, W) uint8 array, optional
        The frame's grey plane when the caller has it already (OpenCV's BGR -> grey).

    Returns
    -------
    AdaptiveResult
        Detections (``method="adaptive"``, ``score`` 0..1, ``extra["reason"]``), the share of
        valid pixels whose colour the run's reference background does not explain, the share
        of valid pixels of novel texture for the frame's scene kind, and that kind.
    """
    check_frame(frame)
    if frame.shape[:2] != tuple(model.shape):
        raise InputError(f"frame is {frame.shape[1]}x{frame.shape[0]} but the adaptive model "
                         f"was fitted on {model.shape[1]}x{model.shape[0]} frames: fit it on "
                         "frames of this input")
    valid_px = _combined_valid(model, check_mask(mask, frame.shape[:2]))
    return _adaptive(frame, model, valid_px, params, gray)


def _adaptive(frame, model: BackgroundModel, valid_px, params: AdaptiveParams, gray=None
              ) -> AdaptiveResult:
    cells = _cells(frame, model.grid, model.flat_field, valid_px, gray)
    desc = _descriptor(cells)
    kind = int(np.linalg.norm(model.kind_centres - desc, axis=1).argmin())
    lab = cells.lab.reshape(-1, 3)
    valid = cells.valid.ravel()
    lab_lut, ab_lut = model._tables
    out = np.empty((7, len(lab)), np.float32)
    allowed = _kinds_around(cells, model, kind).ravel()
    cell_novelty(lab, cells.tex.ravel(), valid, allowed, lab_lut, ab_lut,
                 model._texture_centre, model._texture_below, model._texture_above,
                 model.mode_kind, model.reference_kind, model.min_lightness, _STEP, _AB_MIN,
                 out)
    threshold = params.novelty_threshold / params.sensitivity
    n_valid = int(valid.sum())
    if n_valid == 0:
        return AdaptiveResult((), 0.0, 0.0, kind)
    # Colour novelty against the reference background: graded from half the threshold
    # (explained) to the threshold (not explained), so slow greening ranks smoothly.
    dref = out[5][valid]
    unexplained = np.clip((np.nan_to_num(dref, nan=0.0) - 0.5 * threshold) / (0.5 * threshold),
                          0.0, 1.0)
    colour_pct = float(round(100.0 * unexplained.sum() / n_valid, 6))
    texture_pct = float(round(100.0 * np.count_nonzero(out[4][valid] > threshold) / n_valid, 6))
    detections = _components(out, cells.lab, cells.valid, model, threshold, params)
    return AdaptiveResult(detections, colour_pct, texture_pct, kind)


# Blocks of the local scene-kind map: an eighth of the grid's width, so that an anomaly of
# the paper's sizes (a hole, a sponge group) stays a minority of its block.
_BLOCKS_ACROSS = 8


def _kinds_around(cells: _Cells, model: BackgroundModel, frame_kind: int) -> np.ndarray:
    """(gh, gw) int64 bit sets: the scene kinds a cell is judged against.

    The grid is cut into blocks; each block takes the kind nearest to its median colour and
    texture, and a cell is judged against the frame's kind, its block's and its 8 neighbouring
    blocks'. Where two kinds of ice meet in one frame, each side is judged against its own
    background; a small anomaly does not move its block's median.
    """
    gh, gw = model.grid
    bits = np.full((gh, gw), 1 << frame_kind, np.int64)
    if model.n_kinds == 1:
        return bits
    side = 2 * max(2, -(-gw // (2 * _BLOCKS_ACROSS)))  # even: blocks of whole cell pairs
    ny, nx = -(-gh // side), -(-gw // side)
    # Every other cell of each block (as good a median), blocks padded with NaN at the edges.
    feats = np.concatenate([cells.lab, _KIND_TEXTURE_WEIGHT * cells.tex[..., None]], axis=-1)
    feats = np.where(cells.valid[..., None], feats, np.nan)[::2, ::2]
    half = side // 2
    padded = np.full((ny * half, nx * half, 4), np.nan, np.float32)
    padded[:feats.shape[0], :feats.shape[1]] = feats[:ny * half, :nx * half]
    blocks = padded.reshape(ny, half, nx, half, 4).transpose(0, 2, 1, 3, 4).reshape(
        ny, nx, half * half, 4)
    enough = np.count_nonzero(~np.isnan(blocks[..., 0]), axis=-1) >= 8
    block = np.full((ny, nx), -1, np.int64)
    if enough.any():
        med = np.nanmedian(blocks[enough], axis=1)
        dist = np.linalg.norm(med[:, None, :] - model.kind_centres[None], axis=-1)
        block[enough] = dist.argmin(axis=1)
    mask = np.where(block >= 0, np.left_shift(1, np.maximum(block, 0)), 0)
    padded = np.pad(mask, 1)
    around = np.zeros_like(mask)
    for dy in range(3):
        for dx in range(3):
            around |= padded[dy:dy + ny, dx:dx + nx]
    bits |= np.repeat(np.repeat(around, side, axis=0), side, axis=1)[:gh, :gw]
    return bits


def _components(out: np.ndarray, cells_lab: np.ndarray, valid: np.ndarray,
                model: BackgroundModel, threshold: float, params: AdaptiveParams
                ) -> tuple[Detection, ...]:
    gh, gw = model.grid
    h, w = model.shape
    novelty = out[0].reshape(gh, gw)
    strong = novelty > threshold
    if not strong.any():
        return ()
    weak = (novelty > params.hysteresis * threshold).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
        weak, 8, cv2.CV_32S, cv2.CCL_GRANA)
    cell_area = h * w / (gh * gw)
    min_cells = params.min_area_fraction * valid.sum()
    sx, sy = w / gw, h / gh
    lab_d, ab_d, tex_d = (out[r].reshape(gh, gw) for r in (2, 3, 4))
    best = out[1].reshape(gh, gw).astype(np.int64)
    found = []
    for i in range(1, n):
        x, y, bw, bh, area = (int(v) for v in stats[i])
        if area <= min_cells:
            continue
        box = (slice(y, y + bh), slice(x, x + bw))
        own = labels[box] == i
        values = novelty[box][own]
        # The region's core, not its hysteresis fringe, must be larger than noise.
        if np.count_nonzero(values > threshold) <= min_cells:
            continue
        peak = float(values.max())
        mode = best[box][own]
        greyer = _towards_grey(cells_lab[box][own], mode, model)
        reason = _reason(lab_d[box][own], ab_d[box][own], tex_d[box][own], greyer, threshold)
        ys, xs = np.nonzero(own)
        x0, y0 = int(np.floor(x * sx)), int(np.floor(y * sy))
        x1, y1 = min(w, int(np.ceil((x + bw) * sx))), min(h, int(np.ceil((y + bh) * sy)))
        found.append(Detection(
            method=METHOD, x0=x0, y0=y0, x1=x1, y1=y1,
            cx=float(round((xs.mean() + x + 0.5) * sx, 3)),
            cy=float(round((ys.mean() + y + 0.5) * sy, 3)),
            area_px=int(round(area * cell_area)),
            score=float(round(1.0 - threshold / peak, 6)), extra=dict(reason=reason)))
    found.sort(key=lambda det: (det.y0, det.x0))
    return tuple(found)


def _towards_grey(lab: np.ndarray, mode: np.ndarray, model: BackgroundModel) -> bool:
    """Is a region less colourful than its background, with no other colour of its own (white,
    black, grey: the background's hue washed out), rather than of another colour?"""
    ab = model.mode_mean[mode, 1:].mean(axis=0)
    own = lab[:, 1:].mean(axis=0)
    size, chroma = np.linalg.norm(ab), np.linalg.norm(own)
    if chroma < 8.0:  # CIELAB chroma of a grey, whatever the background
        return True
    if chroma >= 0.7 * size:
        return False
    return bool(own @ ab > np.cos(np.pi / 4) * chroma * size)


def _reason(lab_d, ab_d, tex_d, greyer: bool, threshold: float) -> str:
    """Why a region is novel: colour (another chroma), brightness (lightness, or only less of
    the background's colour), texture; every cue that a quarter of its cells show, joined with
    '+'."""
    chroma = ab_d > threshold
    cue = np.stack([chroma & ~greyer, ((lab_d > threshold) & ~chroma) | (chroma & greyer),
                    tex_d > threshold])
    share = cue.mean(axis=1)
    picked = [r for r, s in zip(_REASONS, share) if s >= 0.25]
    if not picked:
        strength = np.array([0.0 if greyer else ab_d.max(), lab_d.max(), tex_d.max()])
        picked = [_REASONS[int(strength.argmax())]]
    return "+".join(picked)


def adaptive_method(ctx) -> AdaptiveResult:
    """The ``adaptive`` entry of :mod:`icemap.methods`: this frame against ``ctx.model`` (or,
    without one, against a model fitted on the frame alone), reusing its grey plane."""
    model = ctx.model
    if model is None:
        model = fit_background([ctx.frame], mask=ctx.valid, params=ctx.config.adaptive)
    elif tuple(model.shape) != tuple(ctx.shape):
        raise InputError(f"frame is {ctx.shape[1]}x{ctx.shape[0]} but the adaptive model was "
                         f"fitted on {model.shape[1]}x{model.shape[0]} frames: fit it on "
                         "frames of this input")
    return _adaptive(ctx.frame, model, _combined_valid(model, ctx.valid), ctx.config.adaptive,
                     ctx.gray)


def colour_novelty_pct(frame: np.ndarray, /, *, model: BackgroundModel,
                       mask: np.ndarray | None = None,
                       params: AdaptiveParams = AdaptiveParams()) -> float:
    """Share (%) of the valid pixels whose colour the run's reference background does not
    explain (see :func:`adaptive_anomalies`)."""
    return adaptive_anomalies(frame, model=model, mask=mask, params=params).colour_novelty_pct


def texture_novelty(frame: np.ndarray, /, *, model: BackgroundModel,
                    mask: np.ndarray | None = None,
                    params: AdaptiveParams = AdaptiveParams()) -> float:
    """Share (%) of the valid pixels whose texture is novel for the frame's scene kind."""
    return adaptive_anomalies(frame, model=model, mask=mask, params=params).texture_novelty


def scene_kind(frame: np.ndarray, /, *, model: BackgroundModel,
               mask: np.ndarray | None = None) -> int:
    """Index of the model's scene kind nearest to the frame (median colour and texture)."""
    check_frame(frame)
    valid_px = _combined_valid(model, check_mask(mask, frame.shape[:2]))
    cells = _cells(frame, model.grid, model.flat_field, valid_px)
    return int(np.linalg.norm(model.kind_centres - _descriptor(cells), axis=1).argmin())
