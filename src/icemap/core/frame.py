"""Every method on one frame - the paper's four algorithms and icemap's own - sharing the grey
and HSV planes they need."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from icemap.config import AnalysisConfig
from icemap.core.color import HuePlanes, hue_planes, nonice_pct_of
from icemap.core.features import gftt_keypoints, surf_keypoints, to_gray
from icemap.core.results import Detection, FrameResult, Keypoints, TextureResult
from icemap.core.texture import cover_of_keypoints
from icemap.core.validate import check_frame, check_mask
from icemap.methods import get_method

__all__ = ["FrameContext", "TextureSteps", "analyze_frame", "texture_steps"]


@dataclass(frozen=True, eq=False)
class FrameContext:
    """What the anomaly methods may read about one frame; computed once, shared by all.

    A method (see :mod:`icemap.methods`) is a function of this context; it may ask for the
    detections of another method with :meth:`detections`, which runs each method once.
    """

    shape: tuple[int, int]
    gftt: Keypoints
    surf: Keypoints
    planes: HuePlanes
    texture: TextureResult
    config: AnalysisConfig
    frame: np.ndarray | None = None   # the (H, W, 3) uint8 BGR frame
    gray: np.ndarray | None = None    # its grey plane
    valid: np.ndarray | None = None   # the valid-pixel mask, uint8 0/1 (None: all valid)
    model: Any = None                 # the run's background model, for the methods that use one
    # Detections of the methods that already ran on this frame, so fusion reuses them.
    found: dict[str, tuple[Detection, ...]] = field(default_factory=dict)
    # What methods with frame columns returned (an object with ``detections`` and the columns).
    outputs: dict[str, Any] = field(default_factory=dict)

    def detections(self, method: str) -> tuple[Detection, ...]:
        """``method``'s detections on this frame (computed on first request)."""
        if method not in self.found:
            spec = get_method(method)
            out = spec.function(self)
            if spec.frame_columns:
                self.outputs[method] = out
                out = out.detections
            self.found[method] = tuple(out)
        return self.found[method]

    def frame_values(self) -> dict[str, Any]:
        """The frame columns of the methods that ran (:attr:`AnomalyMethod.frame_columns`)."""
        return {c.name: getattr(out, c.name) for method, out in self.outputs.items()
                for c in get_method(method).frame_columns}


@dataclass(frozen=True, eq=False)
class TextureSteps:
    """The texture measure's steps on one frame: its valid mask and grey plane, its GFTT and
    SURF keypoints and their point cover."""

    valid: np.ndarray | None
    gray: np.ndarray
    gftt: Keypoints
    surf: Keypoints
    texture: TextureResult


def texture_steps(frame: np.ndarray, /, *, mask: np.ndarray | None = None,
                  config: AnalysisConfig = AnalysisConfig(), keep_cover: bool = False
                  ) -> TextureSteps:
    """The texture measure on one frame, as :func:`analyze_frame` runs it (and the report,
    which redraws a frame's keypoints and cover without running the anomaly methods)."""
    check_frame(frame)
    shape = frame.shape[:2]
    valid = check_mask(mask, shape)
    gray = to_gray(frame)
    gftt = gftt_keypoints(gray, valid, config.gftt)
    surf = surf_keypoints(gray, valid, config.surf)
    texture = cover_of_keypoints(gftt, surf, shape, valid, config.texture, keep_cover)
    return TextureSteps(valid=valid, gray=gray, gftt=gftt, surf=surf, texture=texture)


def analyze_frame(frame: np.ndarray, /, *, mask: np.ndarray | None = None,
                  config: AnalysisConfig = AnalysisConfig(), model: Any = None,
                  keep_keypoints: bool = False, keep_cover: bool = False) -> FrameResult:
    """Run the texture and colour measures and the chosen anomaly methods on one frame.

    Parameters
    ----------
    frame : (H, W, 3) uint8 BGR array
    mask : (H, W) array, optional
        Valid pixels (non-zero); every algorithm ignores the others.
    config : AnalysisConfig
        Parameters; ``config.pipeline.methods`` chooses the anomaly methods that run.
    keep_keypoints, keep_cover : bool
        Keep the keypoints and the point-cover mask in the result (for pictures).
    model : icemap.core.adaptive.BackgroundModel, optional
        The run's background model (``FrameContext.model``) for the methods that use one
        (``adaptive``); without one it is fitted on this frame alone (a single image: its
        dominant mode is the background).

    Returns
    -------
    FrameResult

    Examples
    --------
    >>> frame = np.zeros((90, 160, 3), np.uint8); frame[:] = (200, 80, 20)  # plain blue
    >>> result = analyze_frame(frame)
    >>> result.nonice_pct, result.n_gftt, result.detections["hue-peaks"]
    (0.0, 0, ())
    """
    steps = texture_steps(frame, mask=mask, config=config, keep_cover=keep_cover)
    shape, valid, gray = frame.shape[:2], steps.valid, steps.gray
    gftt, surf, texture = steps.gftt, steps.surf, steps.texture
    planes = hue_planes(frame, valid, config.color)
    ctx = FrameContext(shape=shape, gftt=gftt, surf=surf, planes=planes, texture=texture,
                       config=config, frame=frame, gray=gray, valid=valid, model=model)
    detections = {name: ctx.detections(name) for name in config.pipeline.methods}
    return FrameResult(
        texture=texture, n_gftt=len(gftt), n_surf=len(surf), nonice_pct=nonice_pct_of(planes),
        detections=detections, values=ctx.frame_values(), gftt=gftt if keep_keypoints else None,
        surf=surf if keep_keypoints else None)
