"""icemap's ``fusion`` method: the paper's colour detections, plus its point-feature detections
where the ice is smooth (beyond the paper: its section V.C suggests it)."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

from icemap.core.results import Detection

if TYPE_CHECKING:
    from icemap.core.frame import FrameContext

__all__ = ["fusion_method"]


def fusion_method(ctx: FrameContext) -> tuple[Detection, ...]:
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
