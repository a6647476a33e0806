"""Frames of interest: peaks of the texture and colour series, the best frame of each anomaly of
the primary method, and changes of scene.

The paper (V.A, V.D) points the analyst at local maxima of the texture and non-ice colour series;
icemap finds them with SciPy's peak finder, keeping peaks that rise well above the series' running
median, and adds the best frame of every (non-static) anomaly of the run's primary method
(``pipeline.primary``; the other methods' anomalies stay in ``anomalies.csv``). Where the frames
have a ``scene_kind`` (the ``adaptive`` method's kinds of scene), a sustained change of kind -
the dive passing from one ice type to another - is one ``transition`` frame.
"""

from __future__ import annotations

import bisect

import numpy as np
import pandas as pd
from scipy.ndimage import median_filter
from scipy.signal import find_peaks

from icemap.config import PipelineParams
from icemap.methods import get_method
from icemap.schema import count_column

_SERIES = {"texture-peak": "texture_pct", "colour-peak": "nonice_pct"}


def robust_sigma(values: np.ndarray) -> float:
    """Standard deviation of a series estimated robustly (1.4826 x median absolute deviation)."""
    values = values[np.isfinite(values)]
    if len(values) < 3:
        return 0.0
    return float(1.4826 * np.median(np.abs(values - np.median(values))))


def series_peaks(values: np.ndarray, *, distance: int, baseline: int, params: PipelineParams
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Local maxima that rise ``foi_height_sigma`` robust sigmas above the running median.

    Parameters
    ----------
    values : (N,) array
        The series (NaN counts as 0).
    distance : int
        Peaks closer than this many samples are merged (the higher is kept).
    baseline : int
        Window of the running median, samples.

    Returns
    -------
    indices : int array
    strength : float array
        ``excess / (excess + threshold)`` in 0.5..1, where excess is the height above the
        running median.
    """
    values = np.nan_to_num(np.asarray(values, float), nan=0.0)
    if len(values) < 3:
        return np.zeros(0, np.int64), np.zeros(0)
    size = min(len(values), max(3, baseline) | 1)
    excess = values - median_filter(values, size=size, mode="nearest")
    # A floor keeps a perfectly flat series (an all-blue dive) from turning jitter into peaks.
    threshold = max(params.foi_height_sigma * robust_sigma(excess), 1e-3)
    peaks, props = find_peaks(excess, height=threshold, distance=max(distance, 1))
    height = props["peak_heights"]
    return peaks, height / (height + threshold)


def anomaly_views(anomalies: pd.DataFrame, detections: pd.DataFrame | None, *,
                  window: int) -> dict[int, int]:
    """The frame in which to show each non-static anomaly: ``{anomaly_id: frame}``.

    An anomaly is shown in its best frame, unless a stronger anomaly's chosen frame within
    ``window`` source frames shows it too (it has a detection there): then it joins that one,
    so a group of sponges seen together becomes one frame of interest, not five neighbours.
    """
    moving = anomalies[~anomalies["static"].astype(bool)]
    moving = moving.sort_values(["best_score", "anomaly_id"], ascending=[False, True])
    if moving.empty:
        return {}
    if detections is None or detections.empty:
        seen = np.zeros(0, np.int64)
        span = 1
    else:
        # (anomaly, frame) pairs as one sorted key, to ask "is it seen in frame g?"
        frame = detections["frame"].to_numpy(np.int64)
        span = int(max(frame.max(), moving["best_frame"].max() + window)) + 1
        seen = np.unique(detections["anomaly_id"].to_numpy(np.int64) * span + frame)
    chosen: list[int] = []  # sorted
    when: dict[int, int] = {}  # chosen frame -> the order it was chosen in (ties: earliest)
    view: dict[int, int] = {}
    for aid, best in zip(moving["anomaly_id"].to_numpy(np.int64),
                         moving["best_frame"].to_numpy(np.int64)):
        aid, best = int(aid), int(best)
        near = chosen[bisect.bisect_left(chosen, best - window):
                      bisect.bisect_right(chosen, best + window)]
        if near:
            keys = aid * span + np.asarray(near, np.int64)
            at = np.searchsorted(seen, keys)
            hit = at < len(seen)
            hit[hit] = seen[at[hit]] == keys[hit]
            near = [g for g, h in zip(near, hit) if h]
        if near:
            view[aid] = min(near, key=lambda g: (abs(g - best), when[g]))
        else:
            bisect.insort(chosen, best)
            when[best] = len(when)
            view[aid] = best
    return view


def scene_transitions(kinds: np.ndarray, *, dwell: int) -> tuple[np.ndarray, np.ndarray]:
    """Where a sequence of scene kinds changes for good: the first sample of each new kind that
    lasts at least ``dwell`` samples in a row.

    Runs shorter than ``dwell`` (flicker between kinds) neither count as a change nor end the
    current kind; missing kinds (NaN) are skipped. The run the sequence starts in is the
    starting kind, not a change.

    Returns
    -------
    indices : int array
        Positions in ``kinds`` where a transition starts.
    strength : float array
        ``length / (length + dwell)`` of the new kind's run, in 0.5..1.
    """
    kinds = np.asarray(kinds, float)
    keep = np.flatnonzero(np.isfinite(kinds))
    dwell = max(int(dwell), 1)
    if len(keep) == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    k = kinds[keep]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    lengths = np.diff(np.r_[starts, len(k)])
    current = k[starts[0]]
    found, strength = [], []
    for start, length in zip(starts[1:], lengths[1:]):
        if k[start] != current and length >= dwell:
            found.append(keep[start])
            strength.append(length / (length + dwell))
            current = k[start]
    return np.asarray(found, np.int64), np.asarray(strength, float)


def frames_of_interest(frames: pd.DataFrame, anomalies: pd.DataFrame, *, fps: float,
                       frame_step: int = 1, params: PipelineParams = PipelineParams(),
                       detections: pd.DataFrame | None = None,
                       primary: str | None = None) -> pd.DataFrame:
    """Rank the frames worth a look (docs/outputs.md, ``frames_of_interest.csv``).

    ``score`` is the strongest reason's strength (a peak's or a transition's 0.5..1, an
    anomaly's best detection score) plus 0.1 for every further reason the frame has. Frames
    with a detection of ``primary`` or a transition rank first, then the peaks alone, each by
    score. Only the
    anomalies of ``primary`` (default: ``params.lead``) bring frames; with ``detections``
    (their ``frame`` and ``anomaly_id``), anomalies seen together share one frame
    (:func:`anomaly_views`). ``n_detections`` counts the primary method's detections.
    """
    primary = primary or params.lead
    reasons: dict[int, list[tuple[str, float]]] = {}
    ids: dict[int, list[int]] = {}
    per_s = fps / max(frame_step, 1)
    window = int(round(params.foi_min_separation_s * fps))
    series = dict(_SERIES)
    own = get_method(primary).colour_series  # a primary method's own colour series, if any
    if own is not None and own in frames:
        series["colour-peak"] = own
    if len(frames):
        distance = int(round(params.foi_min_separation_s * per_s))
        baseline = int(round(params.foi_baseline_s * per_s))
        for reason, column in series.items():
            peaks, strength = series_peaks(frames[column].to_numpy(), distance=distance,
                                           baseline=baseline, params=params)
            for p, s in zip(frames["frame"].to_numpy()[peaks], strength):
                reasons.setdefault(int(p), []).append((reason, float(s)))
        if "scene_kind" in frames:
            at, strength = scene_transitions(
                frames["scene_kind"].to_numpy(float),
                dwell=int(round(params.transition_min_dwell_s * per_s)))
            for p, s in zip(frames["frame"].to_numpy()[at], strength):
                reasons.setdefault(int(p), []).append(("transition", float(s)))
    if "method" in anomalies:
        anomalies = anomalies[anomalies["method"] == primary]
    view = anomaly_views(anomalies, detections, window=window) if len(anomalies) else {}
    for row in anomalies.itertuples():
        if row.static:
            continue
        frame = view[int(row.anomaly_id)]
        reasons.setdefault(frame, []).append((f"detection:{row.method}", float(row.best_score)))
        ids.setdefault(frame, []).append(int(row.anomaly_id))
    columns = ["rank", "frame", "time_s", "score", "reason", "n_detections", "anomaly_ids"]
    if not reasons:
        return pd.DataFrame(columns=columns + ["texture_pct", "nonice_pct"])
    rows = []
    for frame, found in reasons.items():
        names = list(dict.fromkeys(r for r, _ in found))
        score = max(s for _, s in found) + 0.1 * (len(names) - 1)
        rows.append(dict(frame=frame, score=round(score, 6), reason=";".join(names),
                         anomaly_ids=";".join(str(i) for i in sorted(ids.get(frame, [])))))
    foi = pd.DataFrame(rows)
    keep = [c for c in ("frame", "time_s", "texture_pct", "nonice_pct", "colour_novelty_pct",
                        "scene_kind", "x", "y", "lat", "lon") if c in frames]
    count = count_column(primary)
    n_det = (frames.set_index("frame")[count] if count in frames
             else pd.Series(0, index=frames["frame"]))
    foi = foi.merge(frames[keep], on="frame", how="left")
    foi["n_detections"] = n_det.reindex(foi["frame"]).fillna(0).astype(int).to_numpy()
    # A frame with something in it - a detection of the primary method, or a change of scene -
    # ranks above a peak of a series alone (a colour peak of blank ice, 0 detections).
    seen = (foi["n_detections"] > 0) | foi["reason"].str.contains("detection:|transition")
    foi = (foi.assign(_seen=seen).sort_values(["_seen", "score", "frame"],
                                              ascending=[False, False, True])
           .drop(columns="_seen").reset_index(drop=True))
    foi.insert(0, "rank", np.arange(1, len(foi) + 1))
    first = ["rank", "frame", "time_s", "score", "reason", "n_detections", "anomaly_ids"]
    return foi[first + [c for c in foi if c not in first]].reset_index(drop=True)
