"""The method registry: one list read by the config, the analysis, the tables, the evaluation and
the report; adding a method is one module plus one entry."""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

import numpy as np
import pytest

from icemap.config import AnalysisConfig, FusionParams, PipelineParams
from icemap.core.frame import analyze_frame
from icemap.core.results import Detection
from icemap.errors import ConfigError
from icemap.evaluate.scoring import scored_classes
from icemap.evaluate.truth import COLOR_CLASSES
from icemap.methods import (METHODS, AnomalyMethod, default_methods, get_method, hue_methods,
                            kernel_modules, model_methods, primary_default)
from icemap.report.style import method_colour, method_label
from icemap.schema import Column, count_column, output_columns, table_columns


def scene():
    rng = np.random.default_rng(3)
    frame = np.zeros((240, 320, 3), np.uint8)
    frame[:] = (200, 90, 20)
    for _ in range(40):
        x, y, r = rng.integers(20, 300), rng.integers(20, 220), rng.integers(3, 9)
        frame[max(y - r, 0):y + r, max(x - r, 0):x + r] = (255, 200, 120) if r % 2 else (90, 40, 10)
    frame[100:130, 140:180] = (0, 220, 230)
    return frame


def test_defaults_are_the_papers_methods_and_adaptive():
    assert default_methods() == ("points", "hue-peaks", "hue-threshold", "adaptive")
    assert AnalysisConfig().pipeline.methods == default_methods()
    assert all(get_method(m).paper for m in default_methods()[:3])
    assert not get_method("fusion").paper and not get_method("adaptive").paper
    assert AnalysisConfig().pipeline.lead == "adaptive"


def test_config_accepts_exactly_the_registered_names():
    AnalysisConfig.from_dict({"pipeline": {"methods": list(METHODS)}})
    names = ", ".join(METHODS)
    with pytest.raises(ConfigError, match=re.escape(
            f"pipeline.methods contains ['corners']: choose from {names}") + "$"):
        AnalysisConfig.from_dict({"pipeline": {"methods": ["points", "corners"]}})


def test_unknown_method_names_the_valid_ones():
    with pytest.raises(ConfigError, match=re.escape(
            f"unknown anomaly method 'corners': choose from {', '.join(METHODS)}") + "$"):
        get_method("corners")


def test_evaluation_and_report_read_the_entries():
    assert scored_classes("hue-peaks") == ("non-blue",)
    assert scored_classes("points") == COLOR_CLASSES
    assert scored_classes("fusion") == COLOR_CLASSES
    for m in METHODS.values():
        assert method_colour(m.name) == m.colour
        assert method_label(m.name) == m.label
    assert len({m.colour for m in METHODS.values()}) == len(METHODS)


def test_detection_extras_are_declared_columns():
    config = AnalysisConfig.from_dict({"pipeline": {"methods": list(METHODS)}})
    result = analyze_frame(scene(), config=config)
    assert all(result.detections[m] for m in ("points", "hue-peaks", "fusion"))
    for method, found in result.detections.items():
        declared = {c.name for c in get_method(method).detection_columns}
        for det in found:
            assert set(det.extra) <= declared, (method, det.extra)
    detection_table = {c.name for c in table_columns("detections")}
    for rec in result.detection_records():
        assert set(rec) <= detection_table


@dataclass(frozen=True)
class _QuarterResult:
    detections: tuple[Detection, ...]
    corners: int


def quarter_method(ctx):
    """A method of the test: the top-left quarter of the frame, and its GFTT corner count."""
    h, w = ctx.shape
    found = (Detection("quarter", 0, 0, w // 2, h // 2, w / 4, h / 4, w * h // 4, 1.0,
                       extra=dict(corner="top-left")),)
    return _QuarterResult(detections=found, corners=len(ctx.gftt))


def test_a_new_method_is_one_function_and_one_entry(monkeypatch):
    entry = AnomalyMethod(
        name="quarter", source="icemap", label="top-left quarter", colour="#123456",
        scored_on="non-blue", target=f"{__name__}:quarter_method",
        detection_columns=(Column("corner", "text", "", "which corner"),),
        frame_columns=(Column("corners", "int", "", "GFTT corners"),))
    monkeypatch.setitem(METHODS, "quarter", entry)
    config = AnalysisConfig.from_dict({"pipeline": {"methods": ["points", "quarter"]}})
    result = analyze_frame(scene(), config=config)
    record = result.as_record()
    assert record[count_column("quarter")] == 1
    assert record["corners"] == result.n_gftt > 0
    assert result.detections["quarter"][0].extra == {"corner": "top-left"}
    frames = output_columns("frames", list(record) + ["frame", "time_s"], ["points", "quarter"])
    assert frames[-3:] == ["corners", "n_points_anomalies", "n_quarter_anomalies"]
    names = [c.name for c in table_columns("detections")]
    assert names.index("corner") == names.index("reason") + 1  # after the other methods'
    assert method_colour("quarter") == "#123456" and method_label("quarter") == "top-left quarter"
    assert scored_classes("quarter") == ("non-blue",)


_WARMED = []


def toy_warm_up(frame, *, full):
    """The test method's warm-up: it only records how it was called."""
    _WARMED.append((frame.shape, full))


def test_a_method_with_a_run_model_is_wired_by_its_entry(monkeypatch):
    # Everything the pipeline does for `adaptive` comes from the entry, for any method: fitting
    # a run model, the auto-mask's applied methods, the frame-of-interest colour series, the
    # warm-up group and the kernel stamp.
    import pandas as pd

    from icemap.pipeline.background import RunModel, needs_model
    from icemap.pipeline.interest import frames_of_interest
    from icemap.pipeline.warmup import groups, sample_frame

    entry = AnomalyMethod(
        name="toy", source="icemap", label="toy", colour="#654321", scored_on="all",
        target=f"{__name__}:quarter_method", run_model=True, colour_series="corners",
        warm_up=f"{__name__}:toy_warm_up", kernels=("icemap.core.texture",),
        frame_columns=(Column("corners", "int", "", "GFTT corners"),))
    monkeypatch.setitem(METHODS, "toy", entry)
    assert model_methods(["points", "toy", "adaptive"]) == ("toy", "adaptive")
    assert needs_model(AnalysisConfig.from_dict({"pipeline": {"methods": ["points", "toy"]}}))
    assert not needs_model(AnalysisConfig.from_dict({"pipeline": {"methods": ["points"]}}))
    run_model = RunModel(path="m.npz", summary={}, sample=(0,), fit_s=0.0, reused=False,
                         static_mask="static_mask.png", masked_px=10)
    assert run_model.describe("toy", ["points", "toy"])["static_mask"]["applied_to"] == ["toy"]
    assert run_model.describe("all", ["points", "toy"])["static_mask"]["applied_to"] == [
        "points", "toy"]
    # its warm-up is one group among the others, called on the sample frame
    _WARMED.clear()
    groups()["toy"](sample_frame())
    assert _WARMED == [((240, 320, 3), True)]
    assert "icemap.core.texture" in kernel_modules()
    # as the primary method, its own colour series brings the colour peaks
    frames = pd.DataFrame({"frame": np.arange(100), "time_s": np.arange(100) / 10.0,
                           "texture_pct": np.ones(100), "nonice_pct": np.zeros(100),
                           "corners": np.zeros(100), "n_toy_anomalies": 0})
    frames.loc[60, "corners"] = 50.0
    none = pd.DataFrame({"anomaly_id": [], "method": [], "best_frame": [], "best_score": [],
                         "static": []})
    foi = frames_of_interest(frames, none, fps=10, primary="toy")
    assert list(foi["frame"]) == [60] and foi.loc[0, "reason"] == "colour-peak"
    assert frames_of_interest(frames, none, fps=10, primary="points").empty


def test_the_registry_names_the_defaults_and_sections():
    assert primary_default() == PipelineParams().primary
    assert PipelineParams().auto_mask in model_methods()
    assert set(hue_methods()) == {m for m in METHODS if get_method(m).family == "hue"}
    assert FusionParams().hue_method in hue_methods()
    sections = {f.name for f in dataclasses.fields(AnalysisConfig)}
    for m in METHODS.values():
        assert m.section is None or m.section in sections, m.name
    assert sum(m.primary for m in METHODS.values()) <= 1
