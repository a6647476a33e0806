"""The adaptive method in whole runs: the model fitted once and shipped to every worker, the
static mask written and applied as ``pipeline.auto_mask`` says, resume, image inputs."""

from __future__ import annotations

import json
import signal

import cv2
import numpy as np
import pandas as pd
import pytest

from helpers import assert_same_tables, run, run_until_chunks, tables


PAPER_FRAME_COLUMNS = ["frame", "time_s", "texture_px", "texture_pct", "texture_spread", "n_gftt",
                       "n_surf", "nonice_pct", "n_points_anomalies", "n_hue_peaks_anomalies",
                       "n_hue_threshold_anomalies"]
ADAPTIVE_FRAME_COLUMNS = ["colour_novelty_pct", "texture_novelty", "scene_kind",
                          "n_adaptive_anomalies"]


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    path = tmp_path_factory.mktemp("adaptive-config") / "c.toml"
    path.write_text('[pipeline]\nchunk_frames = 10\n'
                    'methods = ["adaptive", "points", "hue-peaks", "hue-threshold"]\n')
    return path


def analyse(source, out, config, *args, env=None):
    result = run([source, "-o", out, "--config", config, "-q", "--no-report", *args], env=env)
    assert result.exit_code == 0, result.output
    return json.loads((out / "run.json").read_text())


@pytest.fixture(scope="module")
def reference(overlaid, config, tmp_path_factory):
    """One worker, local engine, default auto-mask."""
    out = tmp_path_factory.mktemp("adaptive-reference") / "out"
    info = analyse(overlaid, out, config, "--workers", 1)
    return out, info


def paper_part(out):
    t = tables(out)
    det = t["detections.csv"]
    return t["frames.csv"][PAPER_FRAME_COLUMNS], \
        det[det["method"] != "adaptive"].drop(columns="anomaly_id").reset_index(drop=True)


def adaptive_part(out):
    t = tables(out)
    det = t["detections.csv"]
    return t["frames.csv"][["frame", *ADAPTIVE_FRAME_COLUMNS]], \
        det[det["method"] == "adaptive"].drop(columns="anomaly_id").reset_index(drop=True)


def test_the_model_is_fitted_once_stored_and_its_static_mask_written(reference):
    out, info = reference
    entry = info["adaptive_model"]
    model_file = out / ".icemap" / "adaptive_model.npz"
    assert model_file.exists() and entry["file"] == ".icemap/adaptive_model.npz"
    assert entry["model"]["n_sample"] == len(entry["sample_frames"]) <= 48
    assert entry["fit_s"] > 0 and not entry["reused"]
    assert info["timings"]["model_fit_s"] == entry["fit_s"]
    # static_mask.png is the model's static mask, white = analysed, the frame's size
    png = cv2.imread(str(out / "static_mask.png"), cv2.IMREAD_UNCHANGED)
    with np.load(model_file) as arrays:
        static = arrays["static_mask"]
    W, H = info["inputs"]["source"]["width"], info["inputs"]["source"]["height"]
    assert png.shape == (H, W) and png.dtype == np.uint8 and set(np.unique(png)) <= {0, 255}
    assert ((png == 255) == static).all()
    assert entry["static_mask"] == dict(path="static_mask.png",
                                        masked_px=int((png == 0).sum()), auto_mask="adaptive",
                                        applied_to=["adaptive"])
    # optics_mask.png apart: this clip's dark vehicle part holds one corner only, so it is an
    # object in view (static), not the optics; the mask covers 5 % of the frame: no warning
    optics = cv2.imread(str(out / "optics_mask.png"), cv2.IMREAD_UNCHANGED)
    assert optics.shape == (H, W) and (optics == 255).all()
    assert entry["optics_mask"] == dict(path="optics_mask.png", masked_px=0,
                                        applied_to=["adaptive"])
    assert (png[H - 20:, :36] == 0).all() and entry["model"]["optics_mask_pct"] == 0.0
    assert entry["warnings"] == []
    frames = tables(out)["frames.csv"]
    for column in ADAPTIVE_FRAME_COLUMNS:
        assert column in frames, column
    # adaptive leads: anomalies.csv starts with its anomalies, run.json counts them
    assert info["anomalies"]["primary"] == "adaptive"


def test_the_paper_methods_keep_their_columns_beside_adaptive(overlaid, reference, tmp_path):
    paper_only = tmp_path / "paper.toml"
    paper_only.write_text('[pipeline]\nchunk_frames = 10\n'
                          'methods = ["points", "hue-peaks", "hue-threshold"]\n')
    out = tmp_path / "paper"
    info = analyse(overlaid, out, paper_only, "--workers", 1)
    assert info["adaptive_model"] is None and not (out / "static_mask.png").exists()
    assert not (out / ".icemap" / "adaptive_model.npz").exists()
    ref_frames, ref_det = paper_part(reference[0])
    frames, det = paper_part(out)
    pd.testing.assert_frame_equal(frames, ref_frames)
    # the same values; adaptive's empty cells make the reference's integer columns float
    pd.testing.assert_frame_equal(det, ref_det[det.columns], check_dtype=False)


@pytest.mark.slow
def test_tables_do_not_depend_on_workers_or_engine(overlaid, config, reference, tmp_path):
    out = tmp_path / "two"
    analyse(overlaid, out, config, "--workers", 2)
    assert_same_tables(reference[0], out)
    pytest.importorskip("distributed")
    out = tmp_path / "dask"
    analyse(overlaid, out, config, "--workers", 2, "--engine", "dask")
    assert_same_tables(reference[0], out)


@pytest.mark.slow
def test_resume_reuses_the_stored_model(overlaid, config, reference, tmp_path):
    out = tmp_path / "part"
    # Ctrl-C from outside once two chunks are saved (the model was fitted before the chunks)
    status, stderr = run_until_chunks([overlaid, "-o", out, "--config", config, "--workers", 1,
                                       "-q", "--no-report"], out, sig=signal.SIGINT, chunks=2)
    assert status == 130, stderr
    model_file = out / ".icemap" / "adaptive_model.npz"
    before = model_file.stat().st_mtime_ns, model_file.read_bytes()
    info = analyse(overlaid, out, config, "--workers", 1, "--resume")
    assert (model_file.stat().st_mtime_ns, model_file.read_bytes()) == before
    assert info["adaptive_model"]["reused"] and info["adaptive_model"]["fit_s"] == 0
    assert info["adaptive_model"]["model"] == reference[1]["adaptive_model"]["model"]
    assert_same_tables(reference[0], out)
    # other adaptive settings: the resume is refused, in one line
    other = tmp_path / "other.toml"
    other.write_text(config.read_text() + "[adaptive]\nsensitivity = 2.0\n")
    again = run([overlaid, "-o", out, "--config", other, "--resume", "-q",
                 "--no-report"])
    assert again.exit_code == 2 and "cannot resume" in again.output and "config" in again.output


@pytest.mark.slow
def test_auto_mask_modes_change_exactly_the_masks_they_should(overlaid, config, reference,
                                                              tmp_path):
    ref = reference[0]
    assert (cv2.imread(str(ref / "static_mask.png"), cv2.IMREAD_GRAYSCALE) == 0).any(), \
        "the clip's label and vehicle part should be in the static mask"
    # all: the paper's methods see the static mask as if it were the user's --mask ...
    everything = tmp_path / "all"
    info = analyse(overlaid, everything, config, "--workers", 1, "--auto-mask", "all")
    assert info["adaptive_model"]["static_mask"]["applied_to"] == \
        ["adaptive", "points", "hue-peaks", "hue-threshold"]
    as_user = tmp_path / "as-user"
    analyse(overlaid, as_user, config, "--workers", 1, "--no-auto-mask",
            "--mask", ref / "static_mask.png")
    for a, b in zip(paper_part(everything), paper_part(as_user)):
        pd.testing.assert_frame_equal(a, b)
    with pytest.raises(AssertionError):
        pd.testing.assert_frame_equal(paper_part(everything)[0], paper_part(ref)[0])
    # ... and the adaptive method sees what it saw by default (an empty table read back from
    # a CSV has no column types to compare: on this clip of plain ice there may be none)
    for a, b in zip(adaptive_part(everything), adaptive_part(ref)):
        pd.testing.assert_frame_equal(a, b, check_dtype=not (a.empty and b.empty))
    # off: the paper's methods as by default, the adaptive method without the static mask
    off = tmp_path / "off"
    info = analyse(overlaid, off, config, "--workers", 1, "--no-auto-mask")
    assert info["adaptive_model"]["static_mask"]["applied_to"] == []
    assert info["config"]["pipeline"]["auto_mask"] == "off"
    # (the paper's columns are empty on adaptive rows: whether the adaptive method found
    # anything in a run changes their type when read back, not their values)
    for a, b in zip(paper_part(off), paper_part(ref)):
        pd.testing.assert_frame_equal(a, b, check_dtype=False)
    both = run([overlaid, "-o", tmp_path / "x", "--auto-mask", "all", "--no-auto-mask"])
    assert both.exit_code == 2 and "contradict" in both.output


def test_an_image_folder_is_its_own_sample(mission, config, tmp_path):
    out = tmp_path / "stills"
    info = analyse(mission["images"], out, config, "--workers", 1, "--fps", 2)
    assert info["adaptive_model"]["sample_frames"] == list(range(12))
    assert (out / "static_mask.png").exists()
    assert len(tables(out)["frames.csv"]) == 12


def test_a_single_image_has_no_static_mask(mission, config, tmp_path):
    out = tmp_path / "one"
    info = analyse(mission["images"] / "img3.png", out, config, "--workers", 1)
    assert info["adaptive_model"]["sample_frames"] == [0]
    assert info["adaptive_model"]["static_mask"] is None
    assert not (out / "static_mask.png").exists()
    frames = tables(out)["frames.csv"]
    assert len(frames) == 1 and frames["scene_kind"].iloc[0] == 0
