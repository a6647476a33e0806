"""All four paper algorithms on one frame, sharing the grey and HSV planes they need."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from icemap.config import AnalysisConfig
from icemap.core.color import HuePlanes, _hue_anomalies, _nonice_pct, hue_planes
from icemap.core.features import _gftt, _surf, all_points, to_gray
from icemap.core.points import point_anomalies
from icemap.core.results import Detection, FrameResult, Keypoints
from icemap.core.texture import _point_cover
from icemap.core.validate import check_frame, check_mask


@dataclass(frozen=True, eq=False)
class FrameContext:
    """What the anomaly methods may read about one frame; computed once, shared by all."""

    shape: tuple[int, int]
    gftt: Keypoints
    surf: Keypoints
    planes: HuePlanes
    config: AnalysisConfig


def _points_method(ctx: FrameContext) -> tuple[Detection, ...]:
    pts = all_points(ctx.gftt, ctx.surf, ctx.config.points.detectors)
    return point_anomalies(pts, shape=ctx.shape, params=ctx.config.points)


def _hue_method(name: str) -> Callable[[FrameContext], tuple[Detection, ...]]:
    def run(ctx: FrameContext) -> tuple[Detection, ...]:
        return _hue_anomalies(ctx.planes, name, ctx.config.hue)

    run.__name__ = f"_{name.replace('-', '_')}_method"
    return run


# The anomaly detection methods by name; the CLI, the config and the evaluation list these.
ANOMALY_METHODS: dict[str, Callable[[FrameContext], tuple[Detection, ...]]] = {
    "points": _points_method,
    "hue-peaks": _hue_method("hue-peaks"),
    "hue-threshold": _hue_method("hue-threshold"),
}


def analyze_frame(frame: np.ndarray, /, *, mask: np.ndarray | None = None,
                  config: AnalysisConfig = AnalysisConfig(), keep_keypoints: bool = False,
                  keep_cover: bool = False) -> FrameResult:
    """Run the texture, point-anomaly, colour and hue-anomaly algorithms on one frame.

    Parameters
    ----------
    frame : (H, W, 3) uint8 BGR array
    mask : (H, W) array, optional
        Valid pixels (non-zero); every algorithm ignores the others (SPEC 1).
    config : AnalysisConfig
        Parameters; ``config.pipeline.methods`` chooses the anomaly methods that run.
    keep_keypoints, keep_cover : bool
        Keep the keypoints and the point-cover mask in the result (for pictures).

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
    check_frame(frame)
    shape = frame.shape[:2]
    valid = check_mask(mask, shape)
    gray = to_gray(frame)
    gftt = _gftt(gray, valid, config.gftt)
    surf = _surf(gray, valid, config.surf)
    texture = _point_cover(gftt, surf, shape, valid, config.texture, keep_cover)
    planes = hue_planes(frame, valid, config.color)
    ctx = FrameContext(shape=shape, gftt=gftt, surf=surf, planes=planes, config=config)
    detections = {name: ANOMALY_METHODS[name](ctx) for name in config.pipeline.methods}
    return FrameResult(
        texture=texture, n_gftt=len(gftt), n_surf=len(surf), nonice_pct=_nonice_pct(planes),
        detections=detections, gftt=gftt if keep_keypoints else None,
        surf=surf if keep_keypoints else None)
