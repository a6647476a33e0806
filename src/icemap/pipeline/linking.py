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
vehicle part, a tether - is linked by pixel position whatever the world position, and flagged
*static*, so the analyst can mask it, when there is evidence it is in view and fixed
(:func:`static_on_evidence`): a thing that stays at one place because the camera and it are
both still is no overlay. Static detections are taken frame by frame,
each tried with the *latest sightings* within its reach (the detections of earlier frames that no
later detection has joined yet), not with every earlier detection: a place in view all run is
compared once a frame, so the step is linear in the run's length.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from icemap.config import PipelineParams

logger = logging.getLogger(__name__)

# Resolution of the persistence map that finds detections recurring at the same pixels.
_STATIC_CELL_PX = 4
# ... and the fewest frames a place must recur in: in a run of one or two frames every box is
# "in most frames", which says nothing of it being fixed in the picture (icemap's choice: three,
# the fewest in which a thing can be seen to stay while something else changes).
STATIC_MIN_FRAMES = 3
# Columns of a detection's mean colour (CIELAB), when the table has them.
COLOUR_COLUMNS = ("mean_l", "mean_a", "mean_b")


# Pairs (or map cells) handled at once: bounds the memory of a step on any length of run.
_BLOCK = 1 << 22


def _window_pairs(keys: np.ndarray, window: float):
    """Every pair of positions ``(p, q)``, ``q < p``, of the sorted ``keys`` with
    ``keys[p] - keys[q] <= window``, in blocks of about ``_BLOCK`` pairs: ``(p, q)`` arrays."""
    n = len(keys)
    lo = np.searchsorted(keys, keys - window, side="left")
    count = np.arange(n) - lo
    ends = np.cumsum(count)
    start = 0
    while start < n:
        before = ends[start - 1] if start else 0
        stop = max(int(np.searchsorted(ends, before + _BLOCK, side="right")), start + 1)
        cnt = count[start:stop]
        p = np.repeat(np.arange(start, stop), cnt)
        q = lo[p] + np.arange(len(p)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        yield p, q
        start = stop


def _scale_classes(r: np.ndarray, pad: float) -> list[np.ndarray]:
    """The indices of ``r`` in classes of radius, each spanning a factor of 2 (from ``pad``
    up), so that a whole-frame box widens the search of its own class only."""
    positive = r[r > 0]
    scale = pad if pad > 0 else (positive.min() if len(positive) else 1.0)
    cls = np.floor(np.log2(np.maximum(r, scale) / scale)).astype(np.int64)
    order = np.argsort(cls, kind="stable")
    bounds = np.flatnonzero(np.diff(cls[order])) + 1
    return [np.sort(part) for part in np.split(order, bounds)]


def _candidate_pairs(x: np.ndarray, y: np.ndarray, r: np.ndarray, pad: float, *,
                     short: np.ndarray | None = None, ratio: float = np.inf):
    """Pairs ``(a, b)``, ``a < b``, that may lie within ``r[a] + r[b] + pad`` of each other
    (every pair that does is among them, each once), yielded in parts.

    The points are searched by classes of radius (:func:`_scale_classes`), each pair of
    classes with the largest reach between them, so the work follows each point's own radius.
    With ``short``, two points whose ``short`` differ by more than ``ratio`` are never a pair
    (a revisit's size rule), which keeps huge boxes from being compared with small ones.
    """
    if len(r) < 2:
        return
    classes = _scale_classes(r, pad)
    points = np.stack([x, y], 1)
    trees = [cKDTree(points[c]) for c in classes]
    reach = [float(r[c].max()) for c in classes]
    for j, cj in enumerate(classes):
        # a hair wider than the furthest reach, so rounding never loses a pair at the limit
        within = (2 * reach[j] + pad) * (1 + 1e-9) + 1e-12
        pairs = trees[j].query_pairs(within, output_type="ndarray")
        yield cj[pairs[:, 0]], cj[pairs[:, 1]]
        for k in range(j + 1, len(classes)):
            ck = classes[k]
            tj, tk = trees[j], trees[k]
            if short is not None:
                sj, sk = short[cj], short[ck]
                pick_k = ck[sk <= ratio * sj.max()]
                pick_j = cj[sj >= sk.min() / ratio]
                if not len(pick_k) or not len(pick_j):
                    continue
                tj, tk = cKDTree(points[pick_j]), cKDTree(points[pick_k])
            else:
                pick_j, pick_k = cj, ck
            radius = (reach[j] + reach[k] + pad) * (1 + 1e-9) + 1e-12
            found = tj.sparse_distance_matrix(tk, radius, output_type="ndarray")
            a, b = pick_j[found["i"]], pick_k[found["j"]]
            yield np.minimum(a, b), np.maximum(a, b)


def _static_candidates(det: pd.DataFrame, n_frames: int, params: PipelineParams) -> np.ndarray:
    """Boolean per detection: its box centre lies where boxes sit in most analysed frames.

    Every frame's boxes are painted once into a coarse map of the image; cells covered in more
    than ``static_min_fraction`` of the analysed frames (and in at least ``STATIC_MIN_FRAMES``)
    are static, and so is a detection whose centre falls in one. A moving object covers each
    cell briefly and never qualifies.

    A frame counts once per cell however many of its boxes cover it: boxes that overlap no
    other box of their frame are counted all together, the frames with overlapping boxes are
    painted frame by frame.
    """
    if det.empty or n_frames == 0:
        return np.zeros(len(det), bool)
    c = _STATIC_CELL_PX
    x0 = (det["x0"].to_numpy() // c).astype(np.int64)
    y0 = (det["y0"].to_numpy() // c).astype(np.int64)
    x1 = (-(-det["x1"].to_numpy() // c)).astype(np.int64)
    y1 = (-(-det["y1"].to_numpy() // c)).astype(np.int64)
    shape = (int(y1.max()) + 1, int(x1.max()) + 1)
    frames = det["frame"].to_numpy()
    order = np.argsort(frames, kind="stable")
    crowded = np.zeros(len(det), bool)
    for p, q in _window_pairs(frames[order], 0):
        i, j = order[p], order[q]
        hit = (x0[i] < x1[j]) & (x0[j] < x1[i]) & (y0[i] < y1[j]) & (y0[j] < y1[i])
        crowded[i[hit]] = True
        crowded[j[hit]] = True
    alone = ~crowded
    persistence = _cover_counts(shape, np.zeros(alone.sum(), np.int64), x0[alone], y0[alone],
                                x1[alone], y1[alone], layers=1)[0]
    rows = np.flatnonzero(crowded)
    rows = rows[np.argsort(frames[rows], kind="stable")]
    layer = np.r_[0, np.cumsum(np.diff(frames[rows]) != 0)] if len(rows) else rows
    per_batch = max(1, _BLOCK // ((shape[0] + 1) * (shape[1] + 1)))
    for first in range(0, int(layer[-1]) + 1 if len(rows) else 0, per_batch):
        sel = slice(np.searchsorted(layer, first), np.searchsorted(layer, first + per_batch))
        i = rows[sel]
        counts = _cover_counts(shape, layer[sel] - first, x0[i], y0[i], x1[i], y1[i],
                               layers=per_batch)
        persistence += (counts > 0).sum(0)
    cx = (det["cx"].to_numpy() // c).astype(np.int64)
    cy = (det["cy"].to_numpy() // c).astype(np.int64)
    seen = persistence[cy, cx]
    return (seen > params.static_min_fraction * n_frames) & (seen >= STATIC_MIN_FRAMES)


def _cover_counts(shape: tuple[int, int], layer: np.ndarray, x0: np.ndarray, y0: np.ndarray,
                  x1: np.ndarray, y1: np.ndarray, *, layers: int) -> np.ndarray:
    """(layers, H, W) counts of the boxes ``[y0:y1, x0:x1]`` covering each cell, each box in
    its ``layer``: by corner differences summed along both axes."""
    h, w = shape[0] + 1, shape[1] + 1
    base = layer * (h * w)
    flat = np.concatenate([base + y0 * w + x0, base + y0 * w + x1, base + y1 * w + x0,
                           base + y1 * w + x1])
    sign = np.repeat(np.array([1, -1, -1, 1], np.int32), len(x0))
    diff = np.bincount(flat, weights=sign, minlength=layers * h * w)
    diff = diff.astype(np.int32).reshape(layers, h, w)
    return diff.cumsum(1, dtype=np.int32).cumsum(2, dtype=np.int32)[:, :-1, :-1]


class _Groups:
    """Detections joined into groups (union-find) whose boxes in any one frame stay at one
    place: connected by overlaps. Joins run in ``_linking_kernels.join_pairs``."""

    def __init__(self, frame: np.ndarray, boxes: np.ndarray):
        n = len(frame)
        self.parent = np.arange(n, dtype=np.int64)
        self.size = np.ones(n, np.int64)
        self.ring = np.arange(n, dtype=np.int64)
        self.seen = np.zeros(n, np.int64)
        self.by_frame = np.argsort(frame, kind="stable").astype(np.int64)
        f = frame[self.by_frame]
        starts = np.flatnonzero(np.r_[True, f[1:] != f[:-1]])
        ends = np.r_[starts[1:], n]
        run = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, n]))
        self.block_lo = np.empty(n, np.int64)
        self.block_hi = np.empty(n, np.int64)
        self.block_lo[self.by_frame] = starts[run]
        self.block_hi[self.by_frame] = ends[run]
        self.boxes = np.ascontiguousarray(boxes, np.int64)
        # a writeable copy: a read-only array (pandas' to_numpy) is another numba type, which
        # would compile the kernels again instead of using the warm-up's
        self.frame = np.array(frame, np.int64)

    def join_in_order(self, a: np.ndarray, b: np.ndarray, cost: np.ndarray) -> tuple[int, int]:
        """Try the candidate links ``(a, b)`` best (lowest cost) first, ties by index; return
        how many joined and how many were refused."""
        if not len(a):
            return 0, 0
        from icemap.pipeline._linking_kernels import join_pairs

        order = np.lexsort((b, a, cost))
        joins, refusals = join_pairs(self.parent, self.size, self.ring, self.seen,
                                     np.ascontiguousarray(a[order], np.int64),
                                     np.ascontiguousarray(b[order], np.int64),
                                     self.block_lo, self.block_hi, self.by_frame, self.boxes)
        logger.debug("%d candidate links: %d joined, %d refused", len(a), joins, refusals)
        return joins, refusals

    def join_latest_sightings(self, rows: np.ndarray, x: np.ndarray, y: np.ndarray,
                              r: np.ndarray, pad: float) -> tuple[int, int]:
        """Join the detections ``rows`` frame by frame with the latest sightings within reach
        (``_linking_kernels.join_latest_sightings``); return how many joined and how many
        were refused."""
        if len(rows) < 2:
            return 0, 0
        from icemap.pipeline._linking_kernels import join_latest_sightings

        order = rows[np.argsort(self.frame[rows], kind="stable")].astype(np.int64)
        links, joins, refusals = join_latest_sightings(
            # writeable copies, as self.frame
            self.parent, self.size, self.ring, self.seen, order,
            np.array(x, float), np.array(y, float), np.array(r, float), float(pad),
            self.frame, self.block_lo,
            self.block_hi, self.by_frame, self.boxes)
        logger.debug("%d candidate links: %d joined, %d refused", links, joins, refusals)
        return joins, refusals

    def roots(self) -> np.ndarray:
        from icemap.pipeline._linking_kernels import roots

        return roots(self.parent)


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


def _concat(parts: list[np.ndarray], dtype) -> np.ndarray:
    return np.concatenate(parts).astype(dtype, copy=False) if parts else np.zeros(0, dtype)


@dataclass(frozen=True)
class LinkInputs:
    """What every step of linking reads from one method's detections (:func:`link_inputs`)."""

    frame: np.ndarray
    boxes: np.ndarray  # (N, 4) int64: x0, y0, x1, y1
    cx: np.ndarray
    cy: np.ndarray
    bw: np.ndarray
    bh: np.ndarray
    half_diag: np.ndarray
    has_world: bool
    wx: np.ndarray | None
    wy: np.ndarray | None
    m_per_px: np.ndarray | None
    radius_m: np.ndarray | None
    located: np.ndarray
    off: np.ndarray
    unoriented: np.ndarray


def link_inputs(det: pd.DataFrame) -> LinkInputs:
    """Positions, sizes and search radii of one method's detections, for linking (the fast
    steps here and the plain ones of :mod:`icemap.pipeline.linking_reference` alike)."""
    n = len(det)
    frame = det["frame"].to_numpy()
    boxes = det[["x0", "y0", "x1", "y1"]].to_numpy(np.int64)
    bw = (boxes[:, 2] - boxes[:, 0]).astype(float)
    bh = (boxes[:, 3] - boxes[:, 1]).astype(float)
    half_diag = 0.5 * np.hypot(bw, bh)
    has_world = "world_x" in det and bool(det["world_x"].notna().any())
    wx = wy = m_per_px = radius_m = None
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
    return LinkInputs(frame=frame, boxes=boxes, cx=det["cx"].to_numpy(float),
                      cy=det["cy"].to_numpy(float), bw=bw, bh=bh, half_diag=half_diag,
                      has_world=has_world, wx=wx, wy=wy, m_per_px=m_per_px,
                      radius_m=radius_m, located=located, off=off,
                      unoriented=located & np.isfinite(off).all(axis=1))


def _link_one(det: pd.DataFrame, *, n_frames: int, frame_step: int, params: PipelineParams,
              frame_size: tuple[int, int] | None) -> tuple[np.ndarray, np.ndarray]:
    """Group roots and static flags for the detections of one method.

    Three steps, each trying its candidate links best first (:class:`_Groups`): static
    detections by pixel position with the latest sightings within reach, frame by frame;
    moving ones a few frames apart; revisits. Candidates are
    found around each detection by its own size, never the largest box's.
    """
    li = link_inputs(det)
    frame, boxes, cx, cy = li.frame, li.boxes, li.cx, li.cy
    bw, bh, half_diag = li.bw, li.bh, li.half_diag
    has_world, located, off, unoriented = li.has_world, li.located, li.off, li.unoriented
    wx, wy, m_per_px, radius_m = li.wx, li.wy, li.m_per_px, li.radius_m
    groups = _Groups(frame, boxes)
    static = _static_candidates(det, n_frames, params)
    pad_px, pad_m = params.link_max_distance_px, params.link_max_distance_m

    # Static detections: each joins the latest sightings of the places within its reach.
    groups.join_latest_sightings(np.flatnonzero(static), cx, cy, half_diag, pad_px)

    # Moving detections, near in time: overlapping pixel boxes (grown), or near on the ice.
    moving = np.flatnonzero(~static)
    max_gap = (params.link_max_gap_frames + 1) * frame_step
    order = moving[np.argsort(frame[moving], kind="stable")]
    found_a, found_b, found_cost = [], [], []
    for p, q in _window_pairs(frame[order], max_gap):
        i, c = order[p], order[q]
        reach = half_diag[c] + half_diag[i] + pad_px
        cost = np.hypot(cx[c] - cx[i], cy[c] - cy[i]) / np.maximum(reach, 1e-9)
        if has_world:
            with np.errstate(invalid="ignore"):
                reach_m = radius_m[c] + radius_m[i] + pad_m
                dist = np.hypot(wx[c] - wx[i], wy[c] - wy[i])
                either = unoriented[c] | unoriented[i]
                if either.any():
                    # the heading is unknown but steady over a few frames: one place on the ice
                    # moves in the image as far as the vehicle moved (rotation keeps lengths);
                    # NaN, no link, between an unoriented and an oriented detection
                    moved = np.hypot(off[c, 0] - off[i, 0], off[c, 1] - off[i, 1])
                    dist = np.where(either, np.abs(dist - moved), dist)
                # With positions, the world decides; pixels only where a position is missing.
                cost = np.where(located[i] & located[c], dist / np.maximum(reach_m, 1e-12),
                                cost)
        same = frame[c] == frame[i]
        # in one frame, only boxes that overlap (the same place) link
        overlap = ((boxes[c, 0] < boxes[i, 2]) & (boxes[i, 0] < boxes[c, 2])
                   & (boxes[c, 1] < boxes[i, 3]) & (boxes[i, 1] < boxes[c, 3]))
        keep = np.where(same, overlap, cost <= 1.0)
        gap = (frame[i[keep]] - frame[c[keep]]) // max(frame_step, 1)
        found_a.append(i[keep])
        found_b.append(c[keep])
        # the nearest frame first, then the nearest box
        found_cost.append(gap + cost[keep])
    groups.join_in_order(_concat(found_a, np.int64), _concat(found_b, np.int64),
                         _concat(found_cost, float))

    # Revisits: the vehicle sees the same place again later, and the two look alike.
    loc = moving[located[moving] & ~unoriented[moving]]  # unoriented: no place to compare
    if len(loc) > 1:
        short = np.minimum(bw, bh) * m_per_px
        long = np.maximum(bw, bh) * m_per_px
        truncated = _touches_edge(boxes, frame_size)
        colour = (det[list(COLOUR_COLUMNS)].to_numpy(float)
                  if set(COLOUR_COLUMNS) <= set(det) else None)
        hue = det["mean_hue"].to_numpy(float) if "mean_hue" in det else None
        found_a, found_b, found_cost = [], [], []
        for a, b in _candidate_pairs(wx[loc], wy[loc], radius_m[loc], pad_m, short=short[loc],
                                     ratio=params.link_revisit_size_ratio):
            a, b = loc[a], loc[b]
            reach_m = radius_m[a] + radius_m[b] + pad_m
            dist = np.hypot(wx[a] - wx[b], wy[a] - wy[b])
            ok = (dist <= reach_m) & (frame[a] != frame[b])
            a, b, dist, reach_m = a[ok], b[ok], dist[ok], reach_m[ok]
            ok = _appearance_agrees(a, b, size=(short, long), truncated=truncated,
                                    colour=colour, hue=hue, params=params)
            found_a.append(a[ok])
            found_b.append(b[ok])
            found_cost.append(dist[ok] / reach_m[ok])
        groups.join_in_order(_concat(found_a, np.int64), _concat(found_b, np.int64),
                             _concat(found_cost, float))

    roots = groups.roots()
    return roots, np.isin(roots, np.unique(roots[static]))


def _touches_edge(boxes: np.ndarray, frame_size: tuple[int, int] | None) -> np.ndarray:
    """Boxes that touch the frame's edge; with no frame size, the extent of all the boxes."""
    if frame_size is None:
        width, height = boxes[:, 2].max(), boxes[:, 3].max()
    else:
        width, height = frame_size
    return ((boxes[:, 0] <= 0) | (boxes[:, 1] <= 0) | (boxes[:, 2] >= width)
            | (boxes[:, 3] >= height))


def static_on_evidence(det: pd.DataFrame, roots: np.ndarray, recurring: np.ndarray,
                       frame_size: tuple[int, int] | None) -> np.ndarray:
    """The anomalies of ``recurring`` detections (at the same pixels through most of the run)
    that are static on evidence: in view and fixed - burned-in text, a vehicle part, a
    tether - not a thing that stays at one place because the camera and it are both still (a
    sole on the sea floor under a hovering ROV, an animal in front of a buoy's camera).

    An anomaly is static when, over its recurring detections, the world moved behind it (the
    world positions of its detections spread farther than its own size: the vehicle moved
    while it held its place in the picture), or its boxes touch the frame's edge in most of
    them (a vehicle part, a tether, a rod), or they are text-like (a line: the median box at
    least 3 times as wide as it is tall).
    """
    flagged = np.zeros(len(roots), bool)
    if not recurring.any():
        return flagged
    boxes = det[["x0", "y0", "x1", "y1"]].to_numpy(np.int64)
    edge = _touches_edge(boxes, frame_size)
    width, height = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    if {"world_x", "world_y", "m_per_px"} <= set(det):
        world = det[["world_x", "world_y"]].to_numpy(float)
        size_m = np.hypot(width, height) * det["m_per_px"].to_numpy(float)
        located = np.isfinite(world).all(axis=1) & np.isfinite(size_m)
    else:
        located = np.zeros(len(det), bool)
    for root in np.unique(roots[recurring]).tolist():
        mine = recurring & (roots == root)
        text = np.median(width[mine]) >= 3 * np.median(height[mine])
        moved = False
        here = mine & located
        if np.count_nonzero(here) >= 2:
            moved = bool(np.hypot(*np.ptp(world[here], axis=0)) > np.median(size_m[here]))
        if moved or text or 2 * np.count_nonzero(edge[mine]) > np.count_nonzero(mine):
            flagged |= roots == root
    return flagged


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
    method = (pd.Categorical(det["method"].astype(str)) if "method" in det
              else pd.Categorical(np.full(n, "", object)))
    codes = np.asarray(method.codes)
    anomaly_id = np.zeros(n, np.int64)
    static = np.zeros(n, bool)
    next_id = 1
    for m in method_order(list(method.categories), methods or params.methods, params.primary):
        rows = np.flatnonzero(codes == method.categories.get_loc(m))
        sub = det.iloc[rows].reset_index(drop=True)
        roots, sub_static = _link_one(sub, n_frames=n_frames, frame_step=frame_step,
                                      params=params, frame_size=frame_size)
        sub_static = static_on_evidence(sub, roots, sub_static, frame_size)
        # Number this method's anomalies by first appearance (frame, then table position).
        by_time = np.lexsort((np.arange(len(sub)), sub["frame"].to_numpy()))
        groups, first = np.unique(roots[by_time], return_index=True)
        number = np.empty(len(groups), np.int64)
        number[np.argsort(first, kind="stable")] = np.arange(next_id, next_id + len(groups))
        next_id += len(groups)
        anomaly_id[rows] = number[np.searchsorted(groups, roots)]
        static[rows] = sub_static
    return anomaly_id, static


def summarise_anomalies(det: pd.DataFrame, static: np.ndarray) -> pd.DataFrame:
    """One row per anomaly (docs/outputs.md, ``anomalies.csv``), in order of ``anomaly_id``."""
    columns = ["anomaly_id", "method", "n_detections", "n_frames", "first_frame", "last_frame",
               "best_frame", "first_time_s", "last_time_s", "best_time_s", "best_x0", "best_y0",
               "best_x1", "best_y1", "best_score", "static"]
    if det.empty:
        return pd.DataFrame(columns=columns)
    # only the columns summarised: a long run's detections table is large
    used = ["anomaly_id", "method", "frame", "time_s", "score", "area_px", "x0", "y0", "x1",
            "y1", "world_x", "world_y", "m_per_px"]
    det = det[[c for c in used if c in det]].assign(_static=static)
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
