"""Linking detections into anomalies and ranking frames of interest, on hand-made tables."""

import numpy as np
import pandas as pd

from icemap.config import PipelineParams
from icemap.pipeline.chunks import plan_chunks
from icemap.pipeline.interest import frames_of_interest, series_peaks
from icemap.pipeline.linking import link_detections, summarise_anomalies


def dets(rows):
    df = pd.DataFrame(rows, columns=["frame", "method", "cx", "cy", "half", "score"])
    df["x0"] = (df.cx - df.half).astype(int)
    df["x1"] = (df.cx + df.half).astype(int)
    df["y0"] = (df.cy - df.half).astype(int)
    df["y1"] = (df.cy + df.half).astype(int)
    df["area_px"] = (df.x1 - df.x0) * (df.y1 - df.y0)
    df["time_s"] = df.frame / 10.0
    return df.drop(columns="half")


def test_a_blob_drifting_through_consecutive_frames_is_one_anomaly():
    rows = [(f, "hue-peaks", 100 + 5 * f, 200, 20, 0.9) for f in range(10)]
    rows += [(f, "points", 600, 100 + 3 * f, 15, 0.8) for f in range(3, 8)]
    d = dets(rows)
    ids, static = link_detections(d, n_frames=100)
    assert set(ids[:10]) == {1} and set(ids[10:]) == {2}
    assert not static.any()
    table = summarise_anomalies(d.assign(anomaly_id=ids), static)
    assert table.loc[0, "first_frame"] == 0 and table.loc[0, "last_frame"] == 9
    assert table.loc[1, "methods"] == "points" and table.loc[1, "n_frames"] == 5


def test_a_gap_longer_than_allowed_splits_an_anomaly():
    d = dets([(0, "points", 100, 100, 15, 1.0), (1, "points", 100, 100, 15, 1.0),
              (10, "points", 100, 100, 15, 1.0)])
    ids, _ = link_detections(d, n_frames=100, params=PipelineParams(link_max_gap_frames=3))
    assert list(ids) == [1, 1, 2]
    # With stride 5 the same frames are consecutive analysed frames apart by 2.
    ids, _ = link_detections(d, n_frames=100, frame_step=5)
    assert list(ids) == [1, 1, 1]


def test_two_methods_on_the_same_object_share_an_anomaly():
    d = dets([(4, "hue-peaks", 300, 300, 30, 0.9), (4, "points", 310, 305, 15, 0.7)])
    ids, _ = link_detections(d, n_frames=10)
    assert list(ids) == [1, 1]
    table = summarise_anomalies(d.assign(anomaly_id=ids), np.zeros(2, bool))
    assert table.loc[0, "methods"] == "hue-peaks;points"
    assert table.loc[0, "best_method"] == "hue-peaks"


def test_world_positions_link_a_revisit():
    d = dets([(0, "points", 100, 100, 10, 1.0), (500, "points", 900, 600, 10, 1.0),
              (250, "points", 100, 100, 10, 1.0)])
    d["world_x"] = [5.0, 5.1, 40.0]
    d["world_y"] = [2.0, 2.0, 9.0]
    d["m_per_px"] = 0.005
    ids, _ = link_detections(d, n_frames=600)
    assert ids[0] == ids[1] != ids[2]


def test_a_detection_at_the_same_pixels_all_run_is_static():
    rows = [(f, "points", 50, 680, 15, 0.9) for f in range(80)]  # 80 of 100 frames
    rows += [(30, "hue-peaks", 600, 300, 20, 0.9)]
    d = dets(rows)
    d["world_x"] = np.linspace(0, 50, len(d))  # the vehicle moves: world positions differ
    d["world_y"] = 0.0
    d["m_per_px"] = 0.005
    ids, static = link_detections(d, n_frames=100)
    assert len(set(ids[:-1])) == 1 and static[:-1].all() and not static[-1]


def test_chunk_plan_is_aligned_and_covers_the_range():
    chunks = plan_chunks(5, 103, stride=2, chunk_frames=10)
    assert [(c.start, c.stop) for c in chunks] == [(5, 20), (20, 40), (40, 60), (60, 80),
                                                    (80, 100), (100, 103)]
    assert [c.id for c in chunks] == list(range(6))


def test_series_peaks_find_bumps_not_noise():
    rng = np.random.default_rng(0)
    values = 5 + rng.normal(0, 0.1, 300)
    values[100] += 3
    values[200:205] += 2
    peaks, strength = series_peaks(values, distance=10, baseline=101, params=PipelineParams())
    assert list(peaks) in ([100, 200], [100, 201], [100, 202], [100, 203], [100, 204])
    assert (strength > 0.5).all() and (strength < 1).all()
    flat = series_peaks(np.zeros(50), distance=1, baseline=11, params=PipelineParams())
    assert len(flat[0]) == 0


def test_frames_of_interest_rank_detections_and_peaks():
    frames = pd.DataFrame({"frame": np.arange(100), "time_s": np.arange(100) / 10.0,
                           "texture_pct": np.ones(100), "nonice_pct": np.zeros(100),
                           "n_points_anomalies": 0})
    frames.loc[40, "nonice_pct"] = 8.0
    frames.loc[40, "n_points_anomalies"] = 1
    anomalies = pd.DataFrame({"anomaly_id": [1, 2], "methods": ["points", "points"],
                              "best_frame": [40, 70], "best_score": [0.9, 0.6],
                              "static": [False, True]})
    foi = frames_of_interest(frames, anomalies, fps=10)
    assert foi.loc[0, "frame"] == 40 and foi.loc[0, "rank"] == 1
    assert set(foi.loc[0, "reason"].split(";")) == {"colour-peak", "detection:points"}
    assert 70 not in set(foi["frame"])  # static anomalies are not frames of interest
    assert foi.loc[0, "anomaly_ids"] == "1" and foi.loc[0, "n_detections"] == 1


def test_anomalies_seen_together_share_one_frame_of_interest():
    frames = pd.DataFrame({"frame": np.arange(100), "time_s": np.arange(100) / 10.0,
                           "texture_pct": 1.0, "nonice_pct": 0.0})
    anomalies = pd.DataFrame({"anomaly_id": [1, 2, 3], "methods": ["hue-peaks"] * 3,
                              "best_frame": [40, 42, 90], "best_score": [0.9, 0.8, 0.7],
                              "static": [False, False, False]})
    detections = pd.DataFrame({"frame": [39, 40, 41, 40, 41, 42, 90],
                               "anomaly_id": [1, 1, 1, 2, 2, 2, 3]})
    foi = frames_of_interest(frames, anomalies, fps=10, detections=detections)
    assert list(foi["frame"]) == [40, 90]
    assert foi.loc[0, "anomaly_ids"] == "1;2"
    # Not detected in frame 40, anomaly 2 keeps its own frame.
    alone = frames_of_interest(frames, anomalies, fps=10,
                               detections=detections[detections.frame != 40])
    assert list(alone["frame"]) == [40, 42, 90]
