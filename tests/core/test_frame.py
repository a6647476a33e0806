"""analyze_frame: the four algorithms together agree with each called alone."""

import numpy as np
import pytest

from icemap.config import AnalysisConfig
from icemap.core.color import hue_anomalies, nonice_fraction
from icemap.core.features import detect_gftt, detect_surf, to_gray
from icemap.core.frame import analyze_frame
from icemap.core.points import point_anomalies
from icemap.core.texture import point_cover

BLUE = (200, 90, 20)


def scene(seed=0):
    rng = np.random.default_rng(seed)
    frame = np.zeros((240, 320, 3), np.uint8)
    frame[:] = BLUE
    for _ in range(25):  # dark and bright blobs: keypoints for both detectors
        x, y, r = rng.integers(20, 300), rng.integers(20, 220), rng.integers(3, 9)
        frame[max(y - r, 0):y + r, max(x - r, 0):x + r] = (255, 200, 120) if r % 2 else (90, 40, 10)
    frame[100:130, 140:180] = (0, 220, 230)  # a yellow sponge
    return frame


def test_plain_blue_frame():
    frame = np.zeros((90, 160, 3), np.uint8)
    frame[:] = BLUE
    result = analyze_frame(frame)
    assert result.nonice_pct == 0.0 and result.n_gftt == 0 and result.n_surf == 0
    assert result.texture.texture_px == 0
    assert all(found == () for found in result.detections.values())
    rec = result.as_record()
    assert set(rec) == {"texture_px", "texture_pct", "texture_spread", "n_gftt", "n_surf",
                        "nonice_pct", "n_points_anomalies", "n_hue_peaks_anomalies",
                        "n_hue_threshold_anomalies", "n_adaptive_anomalies",
                        "colour_novelty_pct", "texture_novelty", "scene_kind"}
    # one plain frame is its own background: nothing novel, one scene kind
    assert (rec["colour_novelty_pct"], rec["texture_novelty"], rec["scene_kind"]) == (0, 0, 0)


@pytest.mark.parametrize("with_mask", [False, True])
def test_combined_equals_separate_calls(with_mask):
    frame = scene()
    mask = None
    if with_mask:
        mask = np.ones(frame.shape[:2], np.uint8)
        mask[:, 260:] = 0
    config = AnalysisConfig()
    result = analyze_frame(frame, mask=mask, config=config, keep_keypoints=True)
    gray = to_gray(frame)
    gftt = detect_gftt(gray, mask=mask, params=config.gftt)
    surf = detect_surf(gray, mask=mask, params=config.surf)
    np.testing.assert_array_equal(result.gftt.xy, gftt.xy)
    np.testing.assert_array_equal(result.surf.xy, surf.xy)
    texture = point_cover(gftt, surf, shape=frame.shape[:2], mask=mask)
    assert result.texture == texture
    assert result.nonice_pct == nonice_fraction(frame, mask=mask)
    for method in ("hue-peaks", "hue-threshold"):
        assert result.detections[method] == hue_anomalies(frame, method=method, mask=mask)
    points = np.concatenate([gftt.xy, surf.xy])
    assert result.detections["points"] == point_anomalies(points, shape=frame.shape[:2])
    assert len(result.detections["hue-threshold"]) == 1


def test_methods_can_be_chosen():
    config = AnalysisConfig().with_values(pipeline__methods=["hue-threshold"])
    result = analyze_frame(scene(), config=config)
    assert list(result.detections) == ["hue-threshold"]
    assert "n_points_anomalies" not in result.as_record()


def fusion_config(**fusion):
    methods = ["points", "hue-peaks", "fusion"]
    return AnalysisConfig().with_values(pipeline__methods=methods,
                                        **{f"fusion__{k}": v for k, v in fusion.items()})


def test_fusion_keeps_hue_and_points_on_smooth_ice():
    frame = scene()
    result = analyze_frame(frame, config=fusion_config(max_texture_pct=100.0))
    hue, points, fused = (result.detections[m] for m in ("hue-peaks", "points", "fusion"))
    assert all(d.method == "fusion" for d in fused)
    # Every hue box is in the fusion; a points box overlapping one merges into it.
    hue_boxes = {(d.x0, d.y0, d.x1, d.y1) for d in hue}
    assert hue_boxes <= {(d.x0, d.y0, d.x1, d.y1) for d in fused}
    alone = [p for p in points if not any(p.x0 < h.x1 and h.x0 < p.x1 and p.y0 < h.y1
                                          and h.y0 < p.y1 for h in hue)]
    assert len(fused) == len(hue) + len(alone)


def test_fusion_drops_points_in_textured_frames():
    frame = scene()
    result = analyze_frame(frame, config=fusion_config(max_texture_pct=0.0))
    assert result.texture.texture_pct > 0
    fused = result.detections["fusion"]
    assert [(d.x0, d.y0, d.x1, d.y1) for d in fused] == [
        (d.x0, d.y0, d.x1, d.y1) for d in result.detections["hue-peaks"]]
    assert all(d.extra["sources"] == "hue-peaks" for d in fused)


def test_fusion_alone_runs_its_inputs_without_reporting_them():
    config = AnalysisConfig().with_values(pipeline__methods=["fusion"])
    result = analyze_frame(scene(), config=config)
    assert list(result.detections) == ["fusion"]
    assert "n_fusion_anomalies" in result.as_record()
