"""The plain definition of linking that :mod:`icemap.pipeline.linking` computes fast: the moving
and revisit steps' candidate pairs found by one radius (twice the largest box's), the static
step's sightings in plain lists, each join checked box by box in Python. Kept for the tests,
which check that the fast linking gives the same anomalies on small random tables; too slow for
long runs (the pairs grow as the square of the detections when one box is large).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from icemap.config import PipelineParams
from icemap.pipeline.linking import (_STATIC_CELL_PX, COLOUR_COLUMNS, STATIC_MIN_FRAMES,
                                     _appearance_agrees, _touches_edge, link_inputs)


def _static_candidates(det: pd.DataFrame, n_frames: int, params: PipelineParams) -> np.ndarray:
    """Boolean per detection: its box centre lies where boxes sit in most analysed frames.

    Every frame's boxes are painted once into a coarse map of the image; cells covered in more
    than ``static_min_fraction`` of the analysed frames (and in at least ``STATIC_MIN_FRAMES``)
    are static, and so is a detection whose centre falls in one. A moving object covers each
    cell briefly and never qualifies.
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
    seen = persistence[cy, cx]
    return (seen > params.static_min_fraction * n_frames) & (seen >= STATIC_MIN_FRAMES)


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


def link_one(det: pd.DataFrame, *, n_frames: int, frame_step: int, params: PipelineParams,
              frame_size: tuple[int, int] | None) -> tuple[np.ndarray, np.ndarray]:
    """Group roots and static flags for the detections of one method."""
    li = link_inputs(det)
    frame, boxes, cx, cy = li.frame, li.boxes, li.cx, li.cy
    bw, bh, half_diag = li.bw, li.bh, li.half_diag
    located, off, unoriented = li.located, li.off, li.unoriented
    wx, wy, m_per_px, radius_m = li.wx, li.wy, li.m_per_px, li.radius_m
    groups = _Groups(frame, boxes)
    static = _static_candidates(det, n_frames, params)

    # Static detections, frame by frame: each is tried with every sighting within its reach,
    # best first; a sighting is a detection of an earlier frame that no detection of a later
    # frame has joined yet (or been in one group with).
    rows = np.flatnonzero(static)
    rows = rows[np.argsort(frame[rows], kind="stable")]
    sightings: list[int] = []
    for f in np.unique(frame[rows]):
        now = rows[frame[rows] == f]
        links = []
        for d in now:
            for q in sightings:
                reach = half_diag[d] + half_diag[q] + params.link_max_distance_px
                dist = np.hypot(cx[d] - cx[q], cy[d] - cy[q])
                if dist <= reach:
                    links.append((dist / reach if reach > 0 else 0.0, min(d, q), max(d, q)))
        for _, a, b in sorted(links):
            groups.join(int(a), int(b))
        joined = {q for _, a, b in links for q in (a, b)
                  if q not in now and groups.find(int(a)) == groups.find(int(b))}
        sightings = [q for q in sightings if q not in joined] + now.tolist()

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
