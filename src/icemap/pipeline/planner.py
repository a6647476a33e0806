"""Cutting a run into chunks that keep every worker busy, whatever the video's keyframe spacing.

A chunk that starts on a keyframe decodes only its own frames. One that starts between
keyframes first decodes (without converting them to arrays) the frames since the keyframe
before its start: with keyframes every 250 frames (x264's default) or 10 s and more (long-GOP
recorders), chunks on keyframes only are so long that a short video becomes one or two chunks
and one worker analyses while the others wait. The planner weighs the two by a cost model:

- analysing a selected frame costs 1 (decoding, conversion and the four algorithms);
- decoding a frame that is not analysed (one the stride skips, or one before a chunk's start
  that only leads up to it) costs ``decode_share``: about a fifth of a frame's work for H.264
  at 720p and 1080p (``docs/performance.md``: 5.1 of 27.3 ms and 10.0 of 59.1 ms), more for
  H.265;
- the workers take the chunks in order, each the next one when it is free (as the local and
  Dask engines do), and the run lasts until the last worker is done.

Frames differ in cost (textured ice takes about twice as long as smooth ice), so a plan is
judged by its mean duration over a few fixed patterns of cost varying from second to second:
this rewards small chunks at the end, where one worker would otherwise finish a long chunk
alone. The planner starts from chunks on keyframes and cuts chunks between keyframes while
that shortens the modelled run. Everything is deterministic: the same video, range and
workers give the same plan.
"""

from __future__ import annotations

import heapq
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from icemap.io.atomic import write_json

# The plan a run chose, in OUT/.icemap: ``--resume`` continues with the same chunks.
PLAN_FILE = "chunk_plan.json"
# Decoding a frame without analysing it, as a share of analysing one (see the module text).
# icemap's choice from the profile of docs/performance.md: H.264 5.1/27.3 ms (720p) and
# 10.0/59.1 ms (1080p) per frame; H.265 and other codecs decode more slowly, so more.
DECODE_SHARE = {"h264": 0.2, "hevc": 0.35}
DEFAULT_DECODE_SHARE = 0.3
# Opening the video, seeking and writing a chunk's tables, in frames of work.
CHUNK_OVERHEAD = 2.0
# The end of a run is cut this much finer, into chunks of at least this many frames.
_TAIL_SPLIT, _MIN_TAIL_FRAMES = 4, 10
# Cost variation: a factor per block of 120 frames (4 s at 30 frames/s: ice of one kind
# lasts seconds), drawn once per pattern from a fixed seed.
_PATTERNS, _BLOCK_FRAMES, _SPREAD = 3, 120, 0.5
# Only the last chunks of a long plan are considered for cutting (the body balances itself).
_REFINE_LAST = 48
_MAX_CHANGES = 64


@dataclass(frozen=True)
class Chunk:
    """Source frames ``start <= index < stop`` (those with ``index % stride == 0``)."""

    id: int
    start: int
    stop: int

    @property
    def name(self) -> str:
        return f"chunk-{self.id:06d}"


@dataclass(frozen=True)
class ChunkPlan:
    """The chunks of a run and how they were chosen (stored in ``OUT`` for ``--resume``)."""

    chunks: list[Chunk]
    strategy: str                 # "nominal", "keyframes" or "between keyframes"
    workers: int
    decode_share: float
    keyframes: int                # keyframes inside the range (0: not known or not a video)
    between: int                  # chunks that start between keyframes
    modelled: dict[str, float] = field(default_factory=dict)

    def describe(self) -> dict[str, Any]:
        """JSON-able record: the chunks as ``[start, stop]`` pairs and the choice."""
        return {"strategy": self.strategy, "workers": self.workers,
                "decode_share": self.decode_share, "keyframes": self.keyframes,
                "chunks_between_keyframes": self.between,
                "modelled_frames_of_work": {k: round(float(v), 1)
                                            for k, v in self.modelled.items()},
                "chunks": [[c.start, c.stop] for c in self.chunks]}

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> ChunkPlan:
        chunks = [Chunk(i, int(lo), int(hi)) for i, (lo, hi) in enumerate(record["chunks"])]
        return cls(chunks=chunks, strategy=str(record.get("strategy", "stored")),
                   workers=int(record.get("workers", 1)),
                   decode_share=float(record.get("decode_share", DEFAULT_DECODE_SHARE)),
                   keyframes=int(record.get("keyframes", 0)),
                   between=int(record.get("chunks_between_keyframes", 0)),
                   modelled=dict(record.get("modelled_frames_of_work", {})))


def stored_or_new(state_dir: str | Path, *, resume: bool, start: int, stop: int, stride: int,
                  chunk_frames: int, keyframes=None, workers: int = 1,
                  decode_share: float = DEFAULT_DECODE_SHARE) -> ChunkPlan:
    """The plan stored in ``state_dir`` by the run being resumed, or a new one, stored there.

    A resumed run keeps its chunks even when it is resumed with other ``--workers``, so every
    chunk already finished still counts. A stored plan that does not cover ``[start, stop)``
    with this stride (another run's) is replaced.
    """
    path = Path(state_dir) / PLAN_FILE
    if resume:
        try:
            record = json.loads(path.read_text())
            stored = ChunkPlan.from_record(record)
        except (OSError, ValueError, KeyError, TypeError):
            stored = None
        if (stored is not None and (record.get("start"), record.get("stop"),
                                    record.get("stride")) == (start, stop, stride)
                and _covers(stored.chunks, start, stop)):
            return stored
    new = plan(start, stop, stride=stride, chunk_frames=chunk_frames, keyframes=keyframes,
               workers=workers, decode_share=decode_share)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, {"start": start, "stop": stop, "stride": stride, **new.describe()},
               indent=1)
    return new


def _covers(chunks: list[Chunk], start: int, stop: int) -> bool:
    edges = [c.start for c in chunks] + [chunks[-1].stop] if chunks else []
    return (bool(chunks) and edges[0] == start and edges[-1] == stop
            and all(c.start < c.stop for c in chunks)
            and all(a.stop == b.start for a, b in zip(chunks[:-1], chunks[1:])))


def decode_share_of(codec: str | None) -> float:
    """The modelled cost of decoding a frame without analysing it, for a codec name."""
    return DECODE_SHARE.get((codec or "").lower(), DEFAULT_DECODE_SHARE)


def nominal_edges(start: int, stop: int, *, stride: int, chunk_frames: int) -> list[int]:
    """Chunk edges at multiples of ``chunk_frames * stride``, the last two spans cut finer.

    They depend on neither the workers nor where a resumed run restarts. The last two spans are
    cut four times finer (when that leaves at least 10 frames a chunk), so that the workers run
    out of work at about the same time.
    """
    span = chunk_frames * stride
    edges = list(range((start // span) * span, stop, span)) + [stop]
    fine = chunk_frames // _TAIL_SPLIT
    if len(edges) > 3 and fine >= _MIN_TAIL_FRAMES:
        edges = edges[:-3] + list(range(edges[-3], stop, fine * stride)) + [stop]
    edges[0] = max(edges[0], start)
    return edges


def plan(start: int, stop: int, *, stride: int, chunk_frames: int, keyframes=None,
         workers: int = 1, decode_share: float = DEFAULT_DECODE_SHARE) -> ChunkPlan:
    """Plan the chunks of source frames ``[start, stop)``.

    Parameters
    ----------
    start, stop : int
        Source frame range.
    stride : int
        Every ``stride``-th frame is analysed (aligned to absolute indices).
    chunk_frames : int
        Selected frames per chunk in the body of the run.
    keyframes : sequence of int, optional
        Sorted source indices where decoding can start (``VideoSource.keyframe_indices()``).
        Without them (image folders, or when unknown) every frame is its own keyframe: the
        nominal edges are used as they are.
    workers : int
        Processes that will take the chunks.
    decode_share : float
        Cost of decoding a frame without analysing it, as a share of analysing one.

    Returns
    -------
    ChunkPlan
    """
    edges = nominal_edges(start, stop, stride=stride, chunk_frames=chunk_frames)
    if keyframes is None or len(keyframes) == 0:
        return ChunkPlan(_chunks(edges, start, stop), "nominal", workers, decode_share, 0, 0)
    kf = np.unique(np.asarray(keyframes, np.int64))
    if kf[0] > start:
        kf = np.concatenate([[np.int64(0)], kf])  # decoding can always start at the start
    model = _CostModel(start, stop, stride, kf, decode_share)
    aligned = _on_keyframes(edges, kf)
    # starting points: chunks on keyframes only, and the same with the nominal edges of the
    # last chunks kept between keyframes
    window = edges[max(0, len(edges) - 1 - _REFINE_LAST):]
    seeds = [aligned, sorted(set(aligned) | set(window))]
    if len(aligned) - 1 < 2 * workers:
        # few keyframes for the workers: also from one piece per worker (cut further below)
        seeds.append(sorted({start + (stop - start) * i // workers for i in range(workers)}
                            | {stop}))
    refined = [_refine(seed, model, workers) for seed in seeds]
    best = min(refined, key=lambda e: model.expected(e, workers))
    n_kf = int(np.count_nonzero((kf >= start) & (kf < stop)))
    cost_aligned, cost_best = model.expected(aligned, workers), model.expected(best, workers)
    between = sum(1 for e in best[:-1] if not model.on_keyframe(e))
    strategy = "between keyframes" if between else "keyframes"
    # durations of the run (frames of work of the busiest worker) and the work in all
    modelled = {"plan": cost_best, "keyframes_only": cost_aligned,
                "work": float(model.total(best))}
    return ChunkPlan(_chunks(best, start, stop), strategy, workers, decode_share, n_kf,
                     between, modelled)


def _chunks(edges: list[int], start: int, stop: int) -> list[Chunk]:
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        lo, hi = max(lo, start), min(hi, stop)
        if lo < hi:
            out.append(Chunk(len(out), lo, hi))
    return out


def _on_keyframes(edges: list[int], kf: np.ndarray) -> list[int]:
    """Each inner edge moved forward to the first keyframe before the next edge; an edge with
    no keyframe before the next one is dropped (its chunk joins the one before)."""
    out = [edges[0]]
    for k in range(1, len(edges) - 1):
        i = int(np.searchsorted(kf, edges[k]))
        if i < len(kf) and kf[i] < edges[k + 1] and kf[i] > out[-1]:
            out.append(int(kf[i]))
    out.append(edges[-1])
    return out


class _CostModel:
    """Frames of work of a chunk, and the modelled duration of a plan on ``workers``."""

    def __init__(self, start: int, stop: int, stride: int, kf: np.ndarray, share: float):
        self.start, self.stop, self.stride, self.kf, self.share = start, stop, stride, kf, share
        self.kf_set = set(kf.tolist())
        # cumulative cost factors per pattern: frame f of pattern p weighs w[p, f // block]
        n_blocks = (stop - start) // _BLOCK_FRAMES + 2
        rng = np.random.default_rng(20261215)
        weights = 1.0 + _SPREAD * (2 * rng.random((_PATTERNS, n_blocks)) - 1)
        weights = np.vstack([np.ones(n_blocks), weights])  # pattern 0: every frame alike
        self.cum = np.concatenate([np.zeros((len(weights), 1)),
                                   np.cumsum(weights * _BLOCK_FRAMES, axis=1)], axis=1)
        self.weights = weights
        self._memo: dict[tuple[int, int, int], float] = {}

    def on_keyframe(self, edge: int) -> bool:
        return edge in self.kf_set

    def _weighted(self, p: int, lo: int, hi: int) -> float:
        """Sum of the cost factors of frames ``lo..hi-1`` (relative to the start) in pattern p."""
        def at(x):
            b, r = divmod(x - self.start, _BLOCK_FRAMES)
            return self.cum[p, b] + r * self.weights[p, b]
        return at(hi) - at(lo)

    def cost(self, lo: int, hi: int, p: int = 0) -> float:
        """Frames of work of the chunk ``[lo, hi)`` under cost pattern ``p`` (0: uniform)."""
        key = (lo, hi, p)
        if key not in self._memo:
            self._memo[key] = self._cost(lo, hi, p)
        return self._memo[key]

    def _cost(self, lo: int, hi: int, p: int) -> float:
        stride = self.stride
        first = -(-lo // stride) * stride
        if first >= hi:
            return 0.0
        selected = (hi - 1 - first) // stride + 1
        key = self.kf[max(0, int(np.searchsorted(self.kf, first, side="right")) - 1)]
        lead = max(0, first - int(key))
        mean = self._weighted(p, lo, hi) / (hi - lo)
        # analysed frames, frames the stride skips, frames decoded to reach the first one
        work = selected + self.share * ((hi - lo - selected) + lead)
        return work * mean + CHUNK_OVERHEAD

    def total(self, edges: list[int]) -> float:
        return sum(self.cost(lo, hi) for lo, hi in zip(edges[:-1], edges[1:]))

    def finish_times(self, costs, free) -> list[float]:
        """When each worker is done, starting from ``free``, taking ``costs`` in order."""
        free = list(free)
        heapq.heapify(free)
        for c in costs:
            heapq.heappush(free, heapq.heappop(free) + c)
        return free

    def makespan(self, costs, workers: int, free=None) -> float:
        return max(self.finish_times(costs, [0.0] * max(workers, 1) if free is None else free))

    def expected(self, edges: list[int], workers: int) -> float:
        """Mean modelled duration of the run over the cost patterns, in frames of work."""
        spans = list(zip(edges[:-1], edges[1:]))
        return float(np.mean([self.makespan([self.cost(lo, hi, p) for lo, hi in spans],
                                            workers) for p in range(len(self.weights))]))


def _refine(edges: list[int], model: _CostModel, workers: int) -> list[int]:
    """Cut chunks (between keyframes where none lies inside) while the modelled run shortens.

    Only the last chunks of a long plan are changed: the run's body keeps every worker busy by
    itself. Each step tries, for each of them, a cut at a keyframe inside it near its middle,
    at its middle, at its thirds and where the two halves cost the same given the frames the
    second decodes to reach its start, and all the largest chunks at once; it keeps the change
    that shortens the run most. Plans are ranked by the workers' finishing times, latest first
    (so that a cut that makes one of two equally late workers earlier counts).
    """
    if workers <= 1 or len(edges) < 2:
        return edges
    edges = list(edges)
    n_fixed = max(0, len(edges) - 1 - _REFINE_LAST)
    patterns = range(len(model.weights))
    # worker loads after the fixed body, per pattern: computed once
    body = [model.finish_times([model.cost(lo, hi, p) for lo, hi in
                                zip(edges[:n_fixed], edges[1:n_fixed + 1])], [0.0] * workers)
            for p in patterns]
    rank = 0.1 ** np.arange(workers)
    min_gap = _MIN_TAIL_FRAMES * model.stride

    def score(tail: list[int]) -> float:
        spans = list(zip(tail[:-1], tail[1:]))
        total = 0.0
        for p in patterns:
            free = model.finish_times([model.cost(lo, hi, p) for lo, hi in spans], body[p])
            total += float(np.sort(free)[::-1] @ rank)
        return total

    tail = edges[n_fixed:]
    current = score(tail)
    for _ in range(_MAX_CHANGES):
        best, best_tail = current, None
        trials, halves = [], []
        for k in range(len(tail) - 1):
            lo, hi = tail[k], tail[k + 1]
            cuts = [cut for cut in _cut_points(lo, hi, model)
                    if cut - lo >= min_gap and hi - cut >= min_gap]
            trials += [tail[:k + 1] + [cut] + tail[k + 1:] for cut in cuts]
            balanced = _balanced_cut(lo, hi, model)
            if balanced in cuts:
                halves.append((model.cost(lo, hi), balanced))
        # and every chunk as large as the largest cut at once (one cut alone may gain
        # nothing when two chunks of that size end the run on two workers)
        if halves:
            largest = max(c for c, _ in halves)
            trials.append(sorted(set(tail) | {x for c, x in halves if c >= 0.98 * largest}))
        for trial in trials:
            s = score(trial)
            if s < best - 1e-9 * current:
                best, best_tail = s, trial
        if best_tail is None:
            break
        tail, current = best_tail, best
    return edges[:n_fixed] + tail


def _balanced_cut(lo: int, hi: int, model: _CostModel) -> int:
    """A keyframe inside the chunk nearest its middle, or else the point where the two halves
    cost the same: ``(x - lo) = (hi - x) + share * (x - key)``."""
    inside = model.kf[(model.kf > lo) & (model.kf < hi)]
    if len(inside):
        return int(inside[np.argmin(np.abs(inside - (lo + hi) // 2))])
    key = int(model.kf[max(0, int(np.searchsorted(model.kf, lo, side="right")) - 1)])
    return int(round((hi + lo - model.share * key) / (2 - model.share)))


def _cut_points(lo: int, hi: int, model: _CostModel) -> set[int]:
    points = {(lo + hi) // 2, _balanced_cut(lo, hi, model)}
    if not np.any((model.kf > lo) & (model.kf < hi)):
        points.update({lo + (hi - lo) // 3, lo + 2 * (hi - lo) // 3})
    return points
