"""Linking per-frame detections into unique anomalies, and flagging static ones.

Two detections belong to one anomaly when they are close in time and space (consecutive frames,
overlapping or nearby boxes; or nearby world positions when the vehicle's position is known, also
when the vehicle comes back to the same place later). A detection that keeps returning at the
same pixels through most of the run - burned-in text, a vehicle part, a tether - is *static*:
those are linked by pixel position whatever the world position, and flagged, so the analyst can
mask them.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.cluster.hierarchy import DisjointSet
from scipy.spatial import cKDTree

from icemap.config import PipelineParams

# Resolution of the persistence map that finds detections recurring at the same pixels.
_STATIC_CELL_PX = 4


def _static_candidates(det: pd.DataFrame, n_frames: int, params: PipelineParams) -> np.ndarray:
    """Boolean per detection: its box centre lies where boxes sit in most analysed frames.

    Every frame's boxes are painted once into a coarse map of the image; cells covered in more
    than ``static_min_fraction`` of the analysed frames are static, and so is a detection whose
    centre falls in one. A moving object covers each cell briefly and never qualifies.
    """
    if det.empty or n_frames == 0:
        return np.zeros(len(det), bool)
    c = _STATIC_CELL_PX
    x0 = (det["x0"].to_numpy() // c).astype(np.int64)
    y0 = (det["y0"].to_numpy() // c).astype(np.int64)
    x1 = (-(-det["x1"].to_numpy() // c)).astype(np.int64)
    y1 = (-(-det["y1"].to_numpy() // c)).astype(np.int64)
    persistence = np.zeros((y1.max() + 1, x1.max() + 1), np.int32)
    covered = np.zeros_like(persistence, bool)
    frames = det["frame"].to_numpy()
    order = np.argsort(frames, kind="stable")
    bounds = np.flatnonzero(np.diff(frames[order])) + 1
    for rows in np.split(order, bounds):
        covered[:] = False
        for i in rows:
            covered[y0[i]:y1[i], x0[i]:x1[i]] = True
        persistence += covered
    cx = (det["cx"].to_numpy() // c).astype(np.int64)
    cy = (det["cy"].to_numpy() // c).astype(np.int64)
    return persistence[cy, cx] > params.static_min_fraction * n_frames


def _union_pairs(ds: DisjointSet, pairs: np.ndarray) -> None:
    for a, b in pairs:
        ds.merge(int(a), int(b))


def link_detections(det: pd.DataFrame, *, n_frames: int, frame_step: int = 1,
                    params: PipelineParams = PipelineParams()) -> tuple[np.ndarray, np.ndarray]:
    """Give every detection an anomaly id.

    Parameters
    ----------
    det : DataFrame
        ``frame``, ``x0``, ``y0``, ``x1``, ``y1``, ``cx``, ``cy``; with positions also
        ``world_x``, ``world_y`` and ``m_per_px`` (NaN where unknown).
    n_frames : int
        Frames analysed in the run (for the static rule).
    frame_step : int
        Source frames between two analysed frames (the stride), so the gap rule counts
        analysed frames.
    params : PipelineParams

    Returns
    -------
    anomaly_id : (N,) int array
        1, 2, ... in order of first appearance.
    static : (N,) bool array
        Whether the detection belongs to a static anomaly.
    """
    n = len(det)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, bool)
    det = det.reset_index(drop=True)
    ds = DisjointSet(range(n))
    static = _static_candidates(det, n_frames, params)
    frame = det["frame"].to_numpy()
    cx, cy = det["cx"].to_numpy(float), det["cy"].to_numpy(float)
    half_diag = 0.5 * np.hypot(det["x1"] - det["x0"], det["y1"] - det["y0"]).to_numpy(float)
    has_world = "world_x" in det and det["world_x"].notna().any()
    if has_world:
        wx, wy = det["world_x"].to_numpy(float), det["world_y"].to_numpy(float)
        radius_m = half_diag * det["m_per_px"].to_numpy(float)
        located = np.isfinite(wx) & np.isfinite(wy) & np.isfinite(radius_m)
    else:
        located = np.zeros(n, bool)

    # Static detections: one anomaly per connected region of recurring pixels.
    idx = np.flatnonzero(static)
    if len(idx) > 1:
        tree = cKDTree(np.stack([cx[idx], cy[idx]], 1))
        pairs = tree.query_pairs(2 * half_diag[idx].max() + params.link_max_distance_px,
                                 output_type="ndarray")
        _union_pairs(ds, idx[pairs])

    # Moving detections, near in time: overlapping pixel boxes (grown), or near on the ice.
    moving = np.flatnonzero(~static)
    max_gap = (params.link_max_gap_frames + 1) * frame_step
    order = moving[np.argsort(frame[moving], kind="stable")]
    f_sorted = frame[order]
    for pos, i in enumerate(order):
        lo = np.searchsorted(f_sorted, frame[i] - max_gap, side="left")
        cand = order[lo:pos]
        if not len(cand):
            continue
        pix = np.hypot(cx[cand] - cx[i], cy[cand] - cy[i]) <= (
            half_diag[cand] + half_diag[i] + params.link_max_distance_px)
        near = pix
        if located[i]:
            both = located[cand]
            world = np.hypot(wx[cand] - wx[i], wy[cand] - wy[i]) <= (
                radius_m[cand] + radius_m[i] + params.link_max_distance_m)
            # With positions, the world decides; pixels only where a position is missing.
            near = np.where(both, world, pix)
        for j in cand[near]:
            ds.merge(int(i), int(j))

    # Revisits: the vehicle sees the same place again later.
    loc = moving[located[moving]]
    if len(loc) > 1:
        tree = cKDTree(np.stack([wx[loc], wy[loc]], 1))
        reach = radius_m[loc].max() * 2 + params.link_max_distance_m
        pairs = tree.query_pairs(reach, output_type="ndarray")
        if len(pairs):
            a, b = loc[pairs[:, 0]], loc[pairs[:, 1]]
            ok = np.hypot(wx[a] - wx[b], wy[a] - wy[b]) <= (
                radius_m[a] + radius_m[b] + params.link_max_distance_m)
            _union_pairs(ds, np.stack([a[ok], b[ok]], 1))

    roots = np.array([ds[i] for i in range(n)])
    # Number anomalies by first appearance (frame, then position in the table).
    first = pd.DataFrame({"root": roots, "frame": frame, "row": np.arange(n)})
    first = first.sort_values(["frame", "row"]).drop_duplicates("root")
    ids = {root: k + 1 for k, root in enumerate(first["root"])}
    anomaly_id = np.array([ids[r] for r in roots], np.int64)
    static_ids = set(anomaly_id[static])
    return anomaly_id, np.isin(anomaly_id, list(static_ids))


def summarise_anomalies(det: pd.DataFrame, static: np.ndarray) -> pd.DataFrame:
    """One row per anomaly (docs/outputs.md, ``anomalies.csv``)."""
    columns = ["anomaly_id", "methods", "n_detections", "n_frames", "first_frame", "last_frame",
               "best_frame", "first_time_s", "last_time_s", "best_time_s", "best_method",
               "best_x0", "best_y0", "best_x1", "best_y1", "best_score", "static"]
    if det.empty:
        return pd.DataFrame(columns=columns)
    det = det.assign(_static=static, _box=(det["x1"] - det["x0"]) * (det["y1"] - det["y0"]))
    best = (det.sort_values(["anomaly_id", "score", "area_px", "frame"],
                            ascending=[True, False, False, True])
            .drop_duplicates("anomaly_id").set_index("anomaly_id"))
    g = det.groupby("anomaly_id")
    out = pd.DataFrame({
        "methods": g["method"].agg(lambda m: ";".join(sorted(set(m)))),
        "n_detections": g.size(),
        "n_frames": g["frame"].nunique(),
        "first_frame": g["frame"].min(),
        "last_frame": g["frame"].max(),
    })
    out["best_frame"] = best["frame"]
    times = det.drop_duplicates("frame").set_index("frame")["time_s"]
    out["first_time_s"] = times.reindex(out["first_frame"]).to_numpy()
    out["last_time_s"] = times.reindex(out["last_frame"]).to_numpy()
    out["best_time_s"] = best["time_s"]
    out["best_method"] = best["method"]
    for c in ("x0", "y0", "x1", "y1"):
        out[f"best_{c}"] = best[c]
    out["best_score"] = best["score"]
    if "world_x" in det and det["world_x"].notna().any():
        out["world_x"] = g["world_x"].mean()
        out["world_y"] = g["world_y"].mean()
        extent = np.maximum(det["x1"] - det["x0"], det["y1"] - det["y0"]) * det["m_per_px"]
        out["size_m"] = extent.groupby(det["anomaly_id"]).max()
        columns += ["world_x", "world_y", "size_m"]
    out["static"] = g["_static"].any()
    return out.reset_index()[columns]
