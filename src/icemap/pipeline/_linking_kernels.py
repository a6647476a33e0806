"""The numba kernel of linking: joining detections into groups, candidate links tried in order,
refusing a join that would leave a group's boxes in one frame unconnected by overlaps."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _find(parent, i):
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:
        nxt = parent[i]
        parent[i] = root
        i = nxt
    return root


@numba.njit(cache=True, nogil=True)
def _frame_allows(parent, ra, rb, lo, hi, by_frame, boxes):
    """Whether groups ``ra`` and ``rb`` may join as far as one frame (detections
    ``by_frame[lo:hi]``) is concerned: ``ra`` has no box there, or one of its boxes there
    overlaps one of ``rb``'s."""
    has_a = False
    for k in range(lo, hi):
        if _find(parent, by_frame[k]) == ra:
            has_a = True
            break
    if not has_a:
        return True
    for k in range(lo, hi):
        p = by_frame[k]
        if _find(parent, p) != rb:
            continue
        for k2 in range(lo, hi):
            q = by_frame[k2]
            if (_find(parent, q) == ra and boxes[p, 0] < boxes[q, 2] and boxes[q, 0] < boxes[p, 2]
                    and boxes[p, 1] < boxes[q, 3] and boxes[q, 1] < boxes[p, 3]):
                return True
    return False


@numba.njit(cache=True, nogil=True)
def _try_join(parent, size, ring, seen, token, ra, rb, block_lo, block_hi, by_frame, boxes):
    """Join root ``rb`` into root ``ra`` unless one of ``rb``'s frames refuses it (see
    :func:`join_pairs`); -1 when they joined, else the refusing frame (``by_frame`` position
    of its first detection). ``token``: above every mark in ``seen``."""
    p = rb
    while True:
        lo = block_lo[p]
        if seen[lo] != token:
            seen[lo] = token
            if not _frame_allows(parent, ra, rb, lo, block_hi[p], by_frame, boxes):
                return lo
        p = ring[p]
        if p == rb:
            break
    parent[rb] = ra
    size[ra] += size[rb]
    ring[ra], ring[rb] = ring[rb], ring[ra]
    return -1


@numba.njit(cache=True, nogil=True)
def join_pairs(parent, size, ring, seen, a, b, block_lo, block_hi, by_frame, boxes):
    """Try to join ``a[k]`` with ``b[k]`` for k = 0, 1, ... in turn; return (joins, refusals).

    ``parent``, ``size`` (detections per group, at its root) and ``ring`` (each group's members
    as a circular list: the next member) are the groups' state, changed in place; ``seen`` is
    scratch of one int64 per detection, all below the join counter (zeros at the start).
    ``by_frame`` lists the detections by frame; detection i's frame holds
    ``by_frame[block_lo[i]:block_hi[i]]``. ``boxes`` (N, 4): x0, y0, x1, y1.

    A join is refused when, in a frame where both groups have boxes, no box of one overlaps a
    box of the other (each group's boxes in a frame are connected by overlaps already, so
    that keeps them connected). The frames checked are those of the smaller group. A refusal
    is remembered until one of the two groups grows: the same two groups are refused again
    without checking (two static places side by side meet in every frame).
    """
    token = 0
    joins = 0
    refusals = 0
    # the groups' sizes when a join of the two roots was refused
    refused = {(np.int64(0), np.int64(0)): (np.int64(0), np.int64(0))}
    for k in range(len(a)):
        ra = _find(parent, a[k])
        rb = _find(parent, b[k])
        if ra == rb:
            continue
        if size[ra] < size[rb]:
            ra, rb = rb, ra
        key = (min(ra, rb), max(ra, rb))
        if key in refused:
            was = refused[key]
            if was[0] == size[key[0]] and was[1] == size[key[1]]:
                refusals += 1
                continue
        token += 1
        if _try_join(parent, size, ring, seen, token, ra, rb, block_lo, block_hi, by_frame,
                     boxes) < 0:
            joins += 1
        else:
            refused[key] = (size[key[0]], size[key[1]])
            refusals += 1
    # seen's values must stay below the next call's tokens: reset what this call marked
    seen[:] = 0
    return joins, refusals


@numba.njit(cache=True, nogil=True)
def join_latest_sightings(parent, size, ring, seen, order, x, y, r, pad, frame, block_lo,
                          block_hi, by_frame, boxes):
    """The static step: detections ``order`` (frame by frame) joined with the latest sightings
    within reach of them; return (candidate links, joins, refusals).

    A detection ``d`` and a sighting ``q`` are within reach when ``hypot(dx, dy) <= r[d] + r[q]
    + pad``; a frame's candidate links are tried best (lowest distance / reach) first, ties by
    the lower index, then the higher, as :func:`join_pairs` tries them. The sightings are the
    detections of earlier frames not yet joined by a detection of a later frame: after each
    frame, every sighting a detection of that frame joined (or was in one group with already)
    is retired, and the frame's detections become sightings. ``parent``, ``size``, ``ring``,
    ``seen``, ``block_lo``, ``block_hi``, ``by_frame`` and ``boxes`` are as in
    :func:`join_pairs`.
    """
    n = len(order)
    live = np.empty(n, np.int64)
    keep = np.zeros(n, np.bool_)
    m = 0
    cap = 64
    la = np.empty(cap, np.int64)
    lb = np.empty(cap, np.int64)
    lc = np.empty(cap, np.float64)
    lt = np.empty(cap, np.int64)
    token = 0
    links = 0
    joins = 0
    refusals = 0
    # per pair of roots once refused: the frame that refused them
    conflict = {(np.int64(0), np.int64(0)): np.int64(0)}
    s = 0
    while s < n:
        f = frame[order[s]]
        e = s
        while e < n and frame[order[e]] == f:
            e += 1
        k = 0
        for u in range(s, e):
            d = order[u]
            for t in range(m):
                q = live[t]
                reach = r[d] + r[q] + pad
                dist = np.hypot(x[d] - x[q], y[d] - y[q])
                if dist <= reach:
                    if k == cap:
                        cap *= 2
                        la = np.concatenate((la, np.empty(cap - k, np.int64)))
                        lb = np.concatenate((lb, np.empty(cap - k, np.int64)))
                        lc = np.concatenate((lc, np.empty(cap - k, np.float64)))
                        lt = np.concatenate((lt, np.empty(cap - k, np.int64)))
                    la[k] = min(d, q)
                    lb[k] = max(d, q)
                    lc[k] = dist / reach if reach > 0 else 0.0
                    lt[k] = t
                    k += 1
        links += k
        # best first, ties by (a, b): stable sorts from the last key to the first
        by = np.argsort(lb[:k], kind="mergesort")
        by = by[np.argsort(la[:k][by], kind="mergesort")]
        by = by[np.argsort(lc[:k][by], kind="mergesort")]
        for j in by:
            ra = _find(parent, la[j])
            rb = _find(parent, lb[j])
            if ra == rb:
                continue
            if size[ra] < size[rb]:
                ra, rb = rb, ra
            # two groups refused once are refused again while the frame that refused them
            # still does (only a join that brings boxes into that frame can change it)
            key = (min(ra, rb), max(ra, rb))
            if key in conflict:
                lo = conflict[key]
                if not _frame_allows(parent, ra, rb, lo, block_hi[by_frame[lo]], by_frame,
                                     boxes):
                    refusals += 1
                    continue
            token += 1
            lo = _try_join(parent, size, ring, seen, token, ra, rb, block_lo, block_hi,
                           by_frame, boxes)
            if lo < 0:
                joins += 1
            else:
                conflict[key] = lo
                refusals += 1
        for t in range(m):
            keep[t] = True
        for j in range(k):
            if _find(parent, la[j]) == _find(parent, lb[j]):
                keep[lt[j]] = False
        kept = 0
        for t in range(m):
            if keep[t]:
                live[kept] = live[t]
                kept += 1
        for u in range(s, e):
            live[kept] = order[u]
            kept += 1
        m = kept
        s = e
    seen[:] = 0
    return links, joins, refusals


@numba.njit(cache=True, nogil=True)
def roots(parent):
    """Each detection's group root."""
    out = np.empty(len(parent), np.int64)
    for i in range(len(parent)):
        out[i] = _find(parent, i)
    return out

