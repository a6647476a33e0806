"""The fast linking gives the anomalies of its plain definition (``linking_reference``): the
candidate pairs of one radius, joins checked box by box, on small random detection tables."""

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from icemap.config import PipelineParams
from icemap.pipeline import interest, linking, linking_reference


def _table(seed: int, *, n: int, frames: int, world: str, big: bool) -> pd.DataFrame:
    """Random detections of two methods: drifting boxes, boxes fixed at the same pixels (some
    become static), a few huge ones, every size of box; world positions along a track that
    comes back, or none, or without a heading (offsets)."""
    rng = np.random.default_rng(seed)
    frame = np.sort(rng.integers(0, frames, n))
    fixed = rng.random(n) < 0.3
    w = rng.integers(0, 40, n)
    h = rng.integers(0, 40, n)
    if big:
        huge = rng.random(n) < 0.08
        w[huge], h[huge] = rng.integers(150, 321, huge.sum()), rng.integers(100, 181, huge.sum())
    x0 = np.where(fixed, rng.choice([10, 12, 200], n), rng.integers(0, 320, n) // 2 * 2)
    y0 = np.where(fixed, rng.choice([5, 7, 100], n), rng.integers(0, 180, n))
    x1, y1 = np.minimum(x0 + w, 320), np.minimum(y0 + h, 180)
    det = pd.DataFrame({"frame": frame, "method": rng.choice(["points", "hue-peaks"], n),
                        "x0": x0, "y0": y0, "x1": x1, "y1": y1,
                        "cx": (x0 + x1) / 2, "cy": (y0 + y1) / 2,
                        "score": rng.random(n).round(2), "time_s": frame / 10.0})
    det["area_px"] = (det.x1 - det.x0) * (det.y1 - det.y0)
    if world != "none":
        # a track that comes back over its start: revisits
        t = frame / frames * 2 * np.pi
        det["world_x"] = np.cos(t) * 0.5 + (det.cx - 160) * 0.002
        det["world_y"] = np.sin(2 * t) * 0.3 + (det.cy - 90) * 0.002
        det["m_per_px"] = 0.002
        det.loc[rng.random(n) < 0.1, "world_x"] = np.nan
        det["mean_l"] = rng.choice([40.0, 60.0, np.nan], n)
        det["mean_a"], det["mean_b"] = rng.choice([0.0, 30.0], n), 5.0
        det["mean_hue"] = rng.choice([20.0, 100.0, 178.0, np.nan], n)
        if world == "unoriented":
            det["off_x"] = (det.cx - 160) * 0.002
            det["off_y"] = (det.cy - 90) * 0.002
            det.loc[rng.random(n) < 0.5, ["off_x", "off_y"]] = np.nan
    return det


def _both(det, monkeypatch, **kw):
    fast = linking.link_detections(det, **kw)
    with monkeypatch.context() as m:
        m.setattr(linking, "_link_one", linking_reference.link_one)
        plain = linking.link_detections(det, **kw)
    return fast, plain


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 120), frames=st.integers(1, 30),
       world=st.sampled_from(["none", "oriented", "unoriented"]), big=st.booleans(),
       gap=st.integers(0, 4), step=st.sampled_from([1, 3]), edge=st.booleans())
def test_fast_linking_gives_the_reference_anomalies(seed, n, frames, world, big, gap, step,
                                                    edge):
    det = _table(seed, n=n, frames=frames, world=world, big=big)
    params = PipelineParams(primary="points", link_max_gap_frames=gap)
    kw = dict(n_frames=frames, frame_step=step, params=params,
              frame_size=(320, 180) if edge else None)
    mp = pytest.MonkeyPatch()
    try:
        (ids, static), (ref_ids, ref_static) = _both(det, mp, **kw)
    finally:
        mp.undo()
    assert ids.tolist() == ref_ids.tolist()
    assert static.tolist() == ref_static.tolist()


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 150), frames=st.integers(1, 20),
       fraction=st.sampled_from([0.0, 0.2, 0.5]))
def test_the_persistence_map_counts_each_frame_once_per_cell(seed, n, frames, fraction):
    det = _table(seed, n=n, frames=frames, world="none", big=True)
    params = PipelineParams(static_min_fraction=fraction)
    fast = linking._static_candidates(det, frames, params)
    assert fast.tolist() == linking_reference._static_candidates(det, frames, params).tolist()


def test_a_whole_frame_box_does_not_widen_the_search_of_small_ones():
    # one whole-frame box and small boxes all over: the small ones' candidate pairs stay
    # those within their own reach (by hand: neighbours 12 px apart, reach 2 x 2.83 + 10)
    xs, ys = np.meshgrid(np.arange(0, 600, 12.0), np.arange(0, 360, 12.0))
    x, y = np.r_[xs.ravel(), 320.0], np.r_[ys.ravel(), 180.0]
    r = np.r_[np.full(xs.size, 2 * 2 ** 0.5), 0.5 * np.hypot(640, 360)]
    pairs = [np.stack(p, 1) for p in linking._candidate_pairs(x, y, r, 10.0)]
    pairs = np.concatenate(pairs)
    small = pairs[(pairs < xs.size).all(1)]
    # each small box: its 8 neighbours at most (4 at 12 px, 4 at 17 px) within 2 x 2.83 + 10
    assert len(small) <= 4 * xs.size
    # and the whole-frame box is paired with every small one
    assert ((pairs == xs.size).any(1)).sum() == xs.size


def _views_by_definition(anomalies, detections, *, window):
    # every chosen frame compared with every anomaly: the plain statement of anomaly_views
    moving = anomalies[~anomalies["static"].astype(bool)]
    moving = moving.sort_values(["best_score", "anomaly_id"], ascending=[False, True])
    seen = detections.groupby("anomaly_id")["frame"].agg(set).to_dict()
    chosen, view = [], {}
    for row in moving.itertuples():
        best = int(row.best_frame)
        shared = [g for g in chosen if abs(g - best) <= window and g in seen.get(row.anomaly_id)]
        if shared:
            view[int(row.anomaly_id)] = min(shared, key=lambda g: abs(g - best))
        else:
            chosen.append(best)
            view[int(row.anomaly_id)] = best
    return view


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 200), frames=st.integers(1, 60),
       window=st.integers(0, 12))
def test_anomaly_views_follow_their_definition(seed, n, frames, window):
    rng = np.random.default_rng(seed)
    det = pd.DataFrame({"anomaly_id": rng.integers(1, max(2, n // 3), n),
                        "frame": rng.integers(0, frames, n),
                        "score": rng.choice([0.5, 0.7, 0.9], n)})
    best = det.sort_values(["anomaly_id", "score"], ascending=[True, False])
    anomalies = best.drop_duplicates("anomaly_id").rename(
        columns={"frame": "best_frame", "score": "best_score"})
    anomalies["static"] = rng.random(len(anomalies)) < 0.1
    assert (interest.anomaly_views(anomalies, det, window=window)
            == _views_by_definition(anomalies, det, window=window))
