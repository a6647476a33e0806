"""Linking per-frame detections into unique anomalies, one method at a time, and flagging static
ones.

Each method's detections are linked on their own, so a method's anomalies (and their count) do
not depend on which other methods ran; an ``anomalies.csv`` row names its method. Within one
method, two detections belong to one anomaly when

* they are close in time and space: a few analysed frames apart, with overlapping or nearby
  boxes (or nearby world positions when the vehicle's position is known), or
* the vehicle comes back to the same place later (a *revisit*: nearby world positions) and the
  two look alike: similar size, and similar colour where the table says it.

Two detections of one frame are never one anomaly unless they are at the same place: their
boxes overlap, directly or through other boxes of that frame in the anomaly (an object's parts,
e.g. a coloured body and its textured rim found as separate boxes, each overlapping the body).
Linking joins whole groups, and a join that would leave an anomaly with boxes in one frame that
no chain of overlaps connects is refused. Candidate links are tried closest first, so a join
always takes the best match.

An elongated anomaly the vehicle follows (a crack along the track) is cut by the frame edges
into boxes of varying length; frames next to each other link by position as usual, and a
revisit compares only the boxes' short sides when a box touches the frame edge, so one crack
stays one anomaly.

A detection that keeps returning at the same pixels through most of the run - burned-in text, a
vehicle part, a tether - is *static*: those are linked by pixel position whatever the world
position, and flagged, so the analyst can mask them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from icemap.config import PipelineParams

# Resolution of the persistence map that finds detections recurring at the same pixels.
_STATIC_CELL_PX = 4
# Columns of a detection's mean colour (CIELAB), when the table has them.
COLOUR_COLUMNS = ("mean_l", "mean_a", "mean_b")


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


class _Groups:
    """Union-find over detections that keeps a group's boxes in any one frame at one place:
    connected by overlaps."""

    def __init__(self, frame: np.ndarray, boxes: np.ndarray):
        n = len(frame)
        self.parent = np.arange(n)
        self.boxes = boxes
        # per root: {frame: [detections of that frame in the group]}
        self.members: list[dict[int, list[int]] | None] = [
            {int(f): [i]} for i, f in enumerate(frame)]

    def find(self, i: int) -> int:
        parent = self.parent
        root = i
        while parent[root] != root:
            root = parent[root]
        while parent[i] != root:
            parent[i], i = root, parent[i]
        return int(root)

    def join(self, i: int, j: int) -> bool:
        a, b = self.find(i), self.find(j)
        if a == b:
            return True
        ma, mb = self.members[a], self.members[b]
        if len(ma) < len(mb):
            a, b, ma, mb = b, a, mb, ma
        # Each group's boxes in a frame are connected by overlaps already, so the union is
        # connected when one box of one group overlaps one of the other.
        for f, rows in mb.items():
            if f in ma and not any(self._overlap(p, q) for p in rows for q in ma[f]):
                return False
        for f, rows in mb.items():
            ma.setdefault(f, []).extend(rows)
        self.members[b] = None
        self.parent[b] = a
        return True

    def _overlap(self, p: int, q: int) -> bool:
        a, b = self.boxes[p], self.boxes[q]
        return bool(a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3])

    def roots(self) -> np.ndarray:
        return np.array([self.find(i) for i in range(len(self.parent))], np.int64)


def _join_in_order(groups: _Groups, pairs: np.ndarray, cost: np.ndarray) -> None:
    """Try the candidate links ``pairs`` best (lowest cost) first; ties by index."""
    if not len(pairs):
        return
    order = np.lexsort((pairs[:, 1], pairs[:, 0], cost))
    for a, b in pairs[order]:
        groups.join(int(a), int(b))


def _appearance_agrees(a: np.ndarray, b: np.ndarray, *, size: tuple[np.ndarray, np.ndarray],
                       truncated: np.ndarray, colour: np.ndarray | None,
                       hue: np.ndarray | None, params: PipelineParams) -> np.ndarray:
    """Per pair ``(a[k], b[k])``: do the two detections look alike (size; colour if known)?

    ``size`` is (short side, long side) of each box, m or px; the long sides are compared only
    when neither box touches the frame edge (``truncated``), since the edge cuts an elongated
    anomaly to any length.
    """
    short, long = size
    ratio = params.link_revisit_size_ratio
    ok = np.maximum(short[a], short[b]) <= ratio * np.minimum(short[a], short[b])
    whole = ~(truncated[a] | truncated[b])
    ok &= ~whole | (np.maximum(long[a], long[b]) <= ratio * np.minimum(long[a], long[b]))
    if colour is not None:
        known = np.isfinite(colour[a]).all(1) & np.isfinite(colour[b]).all(1)
        de = np.linalg.norm(colour[a] - colour[b], axis=1)
        ok &= ~known | (de <= params.link_revisit_colour_de)
    if hue is not None:
        known = np.isfinite(hue[a]) & np.isfinite(hue[b])
        d = np.abs(hue[a] - hue[b]) % 180
        ok &= ~known | (np.minimum(d, 180 - d) <= params.link_revisit_hue)
    return ok


def _link_one(det: pd.DataFrame, *, n_frames: int, frame_step: int, params: PipelineParams,
              frame_size: tuple[int, int] | None) -> tuple[np.ndarray, np.ndarray]:
    """Group roots and static flags for the detections of one method."""
    n = len(det)
    frame = det["frame"].to_numpy()
    boxes = det[["x0", "y0", "x1", "y1"]].to_numpy(np.int64)
    groups = _Groups(frame, boxes)
    static = _static_candidates(det, n_frames, params)
    cx, cy = det["cx"].to_numpy(float), det["cy"].to_numpy(float)
    bw = (boxes[:, 2] - boxes[:, 0]).astype(float)
    bh = (boxes[:, 3] - boxes[:, 1]).astype(float)
    half_diag = 0.5 * np.hypot(bw, bh)
    has_world = "world_x" in det and det["world_x"].notna().any()
    if has_world:
        wx, wy = det["world_x"].to_numpy(float), det["world_y"].to_numpy(float)
        m_per_px = det["m_per_px"].to_numpy(float)
        radius_m = half_diag * m_per_px
        located = np.isfinite(wx) & np.isfinite(wy) & np.isfinite(radius_m)
    else:
        located = np.zeros(n, bool)
    # Without a heading a detection sits at the vehicle's position, and only its offset from
    # the vehicle with the heading taken as 0 (off_x, off_y, m) is known.
    off = (det[["off_x", "off_y"]].to_numpy(float) if {"off_x", "off_y"} <= set(det)
           else np.full((n, 2), np.nan))
    unoriented = located & np.isfinite(off).all(axis=1)

    # Static detections: one anomaly per region of recurring pixels (and per place in a frame).
    idx = np.flatnonzero(static)
    if len(idx) > 1:
        tree = cKDTree(np.stack([cx[idx], cy[idx]], 1))
        pairs = idx[tree.query_pairs(2 * half_diag[idx].max() + params.link_max_distance_px,
                                     output_type="ndarray")]
        if len(pairs):
            a, b = pairs[:, 0], pairs[:, 1]
            reach = half_diag[a] + half_diag[b] + params.link_max_distance_px
            dist = np.hypot(cx[a] - cx[b], cy[a] - cy[b])
            near = (dist <= reach) & (frame[a] != frame[b])
            _join_in_order(groups, pairs[near], dist[near] / reach[near])

    # Moving detections, near in time: overlapping pixel boxes (grown), or near on the ice.
    moving = np.flatnonzero(~static)
    max_gap = (params.link_max_gap_frames + 1) * frame_step
    order = moving[np.argsort(frame[moving], kind="stable")]
    f_sorted = frame[order]
    near_a, near_b, near_cost = [], [], []
    for pos, i in enumerate(order):
        lo = np.searchsorted(f_sorted, frame[i] - max_gap, side="left")
        cand = order[lo:pos]
        if not len(cand):
            continue
        reach = half_diag[cand] + half_diag[i] + params.link_max_distance_px
        cost = np.hypot(cx[cand] - cx[i], cy[cand] - cy[i]) / np.maximum(reach, 1e-9)
        if located[i]:
            both = located[cand]
            reach_m = radius_m[cand] + radius_m[i] + params.link_max_distance_m
            dist = np.hypot(wx[cand] - wx[i], wy[cand] - wy[i])
            if unoriented[i] or unoriented[cand].any():
                # the heading is unknown but steady over a few frames: one place on the ice
                # moves in the image as far as the vehicle moved (rotation keeps lengths);
                # NaN, no link, between an unoriented and an oriented detection
                moved = np.hypot(off[cand, 0] - off[i, 0], off[cand, 1] - off[i, 1])
                dist = np.where(unoriented[cand] | unoriented[i], np.abs(dist - moved), dist)
            world = dist / np.maximum(reach_m, 1e-12)
            # With positions, the world decides; pixels only where a position is missing.
            cost = np.where(both, world, cost)
        same = frame[cand] == frame[i]
        # in one frame, only boxes that overlap (the same place) link
        overlap = ((boxes[cand, 0] < boxes[i, 2]) & (boxes[i, 0] < boxes[cand, 2])
                   & (boxes[cand, 1] < boxes[i, 3]) & (boxes[i, 1] < boxes[cand, 3]))
        keep = np.where(same, overlap, cost <= 1.0)
        gap = (frame[i] - frame[cand[keep]]) // max(frame_step, 1)
        near_a.append(np.full(keep.sum(), i))
        near_b.append(cand[keep])
        # the nearest frame first, then the nearest box
        near_cost.append(gap + cost[keep])
    if near_a:
        _join_in_order(groups, np.stack([np.concatenate(near_a), np.concatenate(near_b)], 1),
                       np.concatenate(near_cost))

    # Revisits: the vehicle sees the same place again later, and the two look alike.
    loc = moving[located[moving] & ~unoriented[moving]]  # unoriented: no place to compare
    if len(loc) > 1:
        tree = cKDTree(np.stack([wx[loc], wy[loc]], 1))
        reach = radius_m[loc].max() * 2 + params.link_max_distance_m
        pairs = loc[tree.query_pairs(reach, output_type="ndarray")]
        if len(pairs):
            a, b = pairs[:, 0], pairs[:, 1]
            reach_m = radius_m[a] + radius_m[b] + params.link_max_distance_m
            dist = np.hypot(wx[a] - wx[b], wy[a] - wy[b])
            ok = (dist <= reach_m) & (frame[a] != frame[b])
            short = np.minimum(bw, bh) * m_per_px
            long = np.maximum(bw, bh) * m_per_px
            ok &= _appearance_agrees(
                a, b, size=(short, long), truncated=_touches_edge(boxes, frame_size),
                colour=(det[list(COLOUR_COLUMNS)].to_numpy(float)
                        if set(COLOUR_COLUMNS) <= set(det) else None),
                hue=det["mean_hue"].to_numpy(float) if "mean_hue" in det else None,
                params=params)
            _join_in_order(groups, pairs[ok], dist[ok] / reach_m[ok])

    roots = groups.roots()
    static_roots = set(roots[static].tolist())
    return roots, np.isin(roots, list(static_roots))


def _touches_edge(boxes: np.ndarray, frame_size: tuple[int, int] | None) -> np.ndarray:
    """Boxes that touch the frame's edge; with no frame size, the extent of all the boxes."""
    if frame_size is None:
        width, height = boxes[:, 2].max(), boxes[:, 3].max()
    else:
        width, height = frame_size
    return ((boxes[:, 0] <= 0) | (boxes[:, 1] <= 0) | (boxes[:, 2] >= width)
            | (boxes[:, 3] >= height))


def method_order(present: Sequence[str], ran: Sequence[str] = (), primary: str | None = None
                 ) -> list[str]:
    """The methods in the order the outputs list them: the primary, the others as configured,
    then any others found, by name."""
    order = ([primary] if primary else []) + [m for m in ran if m != primary]
    order += sorted(set(present) - set(order))
    return [m for m in order if m in set(present)]


def link_detections(det: pd.DataFrame, *, n_frames: int, frame_step: int = 1,
                    params: PipelineParams = PipelineParams(),
                    frame_size: tuple[int, int] | None = None,
                    methods: Sequence[str] = ()) -> tuple[np.ndarray, np.ndarray]:
    """Give every detection an anomaly id, linking each method's detections on their own.

    Parameters
    ----------
    det : DataFrame
        ``frame``, ``method``, ``x0``, ``y0``, ``x1``, ``y1``, ``cx``, ``cy``; with positions
        also ``world_x``, ``world_y`` and ``m_per_px`` (NaN where unknown); optionally the
        appearance columns ``mean_l``, ``mean_a``, ``mean_b`` (CIELAB) and ``mean_hue``. Without
        a heading, ``world_x``, ``world_y`` are the vehicle's position and ``off_x``, ``off_y``
        the detection's offset from it as if the heading were 0, m: detections a few frames
        apart then link when the vehicle moved as far as they moved in the image, and revisits
        are not linked.
    n_frames : int
        Frames analysed in the run (for the static rule).
    frame_step : int
        Source frames between two analysed frames (the stride), so the gap rule counts
        analysed frames.
    params : PipelineParams
        ``params.primary`` names the method whose anomalies are numbered first.
    frame_size : (width, height), optional
        Of the frames, to tell boxes cut by the frame's edge.
    methods : sequence of str
        The order in which the other methods' anomalies are numbered (the configured order).

    Returns
    -------
    anomaly_id : (N,) int array
        1, 2, ...: the primary method's anomalies first, then each other method's, each in
        order of first appearance.
    static : (N,) bool array
        Whether the detection belongs to a static anomaly.
    """
    n = len(det)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, bool)
    det = det.reset_index(drop=True)
    method = (det["method"].astype(str).to_numpy() if "method" in det
              else np.full(n, "", object))
    anomaly_id = np.zeros(n, np.int64)
    static = np.zeros(n, bool)
    next_id = 1
    for m in method_order(pd.unique(method), methods or params.methods, params.primary):
        rows = np.flatnonzero(method == m)
        sub = det.iloc[rows].reset_index(drop=True)
        roots, sub_static = _link_one(sub, n_frames=n_frames, frame_step=frame_step,
                                      params=params, frame_size=frame_size)
        # Number this method's anomalies by first appearance (frame, then table position).
        first = pd.DataFrame({"root": roots, "frame": sub["frame"].to_numpy(),
                              "row": np.arange(len(sub))})
        first = first.sort_values(["frame", "row"]).drop_duplicates("root")
        ids = dict(zip(first["root"], range(next_id, next_id + len(first))))
        next_id += len(first)
        anomaly_id[rows] = [ids[r] for r in roots]
        static[rows] = sub_static
    return anomaly_id, static


def summarise_anomalies(det: pd.DataFrame, static: np.ndarray) -> pd.DataFrame:
    """One row per anomaly (docs/outputs.md, ``anomalies.csv``), in order of ``anomaly_id``."""
    columns = ["anomaly_id", "method", "n_detections", "n_frames", "first_frame", "last_frame",
               "best_frame", "first_time_s", "last_time_s", "best_time_s", "best_x0", "best_y0",
               "best_x1", "best_y1", "best_score", "static"]
    if det.empty:
        return pd.DataFrame(columns=columns)
    det = det.assign(_static=static, _box=(det["x1"] - det["x0"]) * (det["y1"] - det["y0"]))
    best = (det.sort_values(["anomaly_id", "score", "area_px", "frame"],
                            ascending=[True, False, False, True])
            .drop_duplicates("anomaly_id").set_index("anomaly_id"))
    g = det.groupby("anomaly_id")
    out = pd.DataFrame({
        "method": g["method"].first(),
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
