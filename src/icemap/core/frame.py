"""All four paper algorithms on one frame, sharing the grey and HSV planes they need."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from icemap.config import AnalysisConfig
from icemap.core.color import HuePlanes, _hue_anomalies, _nonice_pct, hue_planes
from icemap.core.features import _gftt, _surf, all_points, to_gray
from icemap.core.points import point_anomalies
from icemap.core.results import Detection, FrameResult, Keypoints, TextureResult
from icemap.core.texture import _point_cover
from icemap.core.validate import check_frame, check_mask


@dataclass(frozen=True, eq=False)
class FrameContext:
    """What the anomaly methods may read about one frame; computed once, shared by all."""

    shape: tuple[int, int]
    gftt: Keypoints
    surf: Keypoints
    planes: HuePlanes
    texture: TextureResult
    config: AnalysisConfig
    # Detections of the methods that already ran on this frame, so fusion reuses them.
    found: dict[str, tuple[Detection, ...]]

    def detections(self, method: str) -> tuple[Detection, ...]:
        if method not in self.found:
            self.found[method] = ANOMALY_METHODS[method](self)
        return self.found[method]


def _points_method(ctx: FrameContext) -> tuple[Detection, ...]:
    pts = all_points(ctx.gftt, ctx.surf, ctx.config.points.detectors)
    return point_anomalies(pts, shape=ctx.shape, params=ctx.config.points)


def _hue_method(name: str) -> Callable[[FrameContext], tuple[Detection, ...]]:
    def run(ctx: FrameContext) -> tuple[Detection, ...]:
        return _hue_anomalies(ctx.planes, name, ctx.config.hue)

    run.__name__ = f"_{name.replace('-', '_')}_method"
    return run


def _fusion_method(ctx: FrameContext) -> tuple[Detection, ...]:
    """Colour detections always; point-feature detections only where the ice is smooth.

    The paper's texture-based method misses or invents anomalies in platelet and frazil ice,
    where the ice's own texture swamps the anomaly's (V.B, V.C); its hue methods miss
    colourless anomalies (cracks, holes, white and black features). The paper suggests
    favouring the hue method when the point cover says the ice is textured: so a frame's
    point-feature detections are kept only when its point cover is at most
    ``fusion.max_texture_pct``. A point box that overlaps a hue box merges into it.
    """
    params = ctx.config.fusion
    hue = list(ctx.detections(params.hue_method))
    if ctx.texture.texture_pct > params.max_texture_pct:
        points = []
    else:
        points = [d for d in ctx.detections("points") if d.score >= params.min_points_score]
    fused = [replace(d, method="fusion", extra=dict(mean_hue=d.extra.get("mean_hue"),
                                                    sources=params.hue_method))
             for d in hue]
    for p in points:
        hit = next((i for i, h in enumerate(fused) if _overlap(p, h)), None)
        if hit is None:
            fused.append(replace(p, method="fusion", extra=dict(
                n_box_points=p.extra["n_box_points"], cluster_size=p.extra["cluster_size"],
                sources="points")))
        else:
            h = fused[hit]
            fused[hit] = replace(h, score=max(h.score, p.score),
                                 extra={**h.extra, "sources": f"{params.hue_method}+points"})
    fused.sort(key=lambda det: (det.y0, det.x0))
    return tuple(fused)


def _overlap(a: Detection, b: Detection) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


# The anomaly detection methods by name; the CLI, the config and the evaluation list these.
ANOMALY_METHODS: dict[str, Callable[[FrameContext], tuple[Detection, ...]]] = {
    "points": _points_method,
    "hue-peaks": _hue_method("hue-peaks"),
    "hue-threshold": _hue_method("hue-threshold"),
    "fusion": _fusion_method,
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
    ctx = FrameContext(shape=shape, gftt=gftt, surf=surf, planes=planes, texture=texture,
                       config=config, found={})
    detections = {name: ctx.detections(name) for name in config.pipeline.methods}
    return FrameResult(
        texture=texture, n_gftt=len(gftt), n_surf=len(surf), nonice_pct=_nonice_pct(planes),
        detections=detections, gftt=gftt if keep_keypoints else None,
        surf=surf if keep_keypoints else None)
