"""Pictures of single frames: frames of interest with boxes and keypoints (paper Fig. 7, 11, 13),
their point-cover masks (Fig. 7 right), and a thumbnail and chip of every anomaly's best frame.

The pixels come from the run's source (run.json ``inputs.source.path``); keypoints and cover are
recomputed with the run's configuration, the boxes are the ones in ``detections.csv``.  Nothing
here re-analyses the run: if the source is gone the report is built without these pictures.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from icemap.errors import IcemapError
from icemap.report.style import GFTT_COLOUR, SURF_COLOUR, hex_to_bgr, method_colour
from icemap.io.tables import RunTables

log = logging.getLogger(__name__)

THUMB_WIDTH = 480
ANOMALY_THUMB_WIDTH = 320
CHIP_SIZE = 160


@dataclass(frozen=True)
class FrameImages:
    """Files written for one frame of interest, relative to the output folder."""

    frame: int
    full: str              # full size, boxes (and keypoints on frames without a detection)
    thumb: str             # the same, thumbnail
    cover: str | None      # point-cover mask, thumbnail
    clean: str = ""        # full size, nothing drawn
    clean_thumb: str = ""  # thumbnail of it
    keypoints: str | None = None  # full size with keypoints, where ``full`` has none
    # (label, full, thumb) of each way to draw the boxes, the one of ``full``/``thumb`` first:
    # the primary method's, then each other method's, then every method's
    views: tuple[tuple[str, str, str], ...] = ()


@dataclass
class Gallery:
    """What :func:`render_frames` produced, and why anything is missing."""

    frames: dict[int, FrameImages] = field(default_factory=dict)
    anomaly_thumbs: dict[int, str] = field(default_factory=dict)
    anomaly_chips: dict[int, str] = field(default_factory=dict)
    problem: str | None = None
    # per method: (anomalies whose tile is drawn, anomalies listed without one)
    tiles: dict[str, tuple[int, int]] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class FrameFeatures:
    """Keypoints and point cover of one frame, recomputed for the picture."""

    gftt: np.ndarray | None = None  # (N, 2) x, y
    surf: np.ndarray | None = None
    cover: np.ndarray | None = None  # (H, W) 0/1


# ------------------------------------------------------------------ seams to io and core
def read_frames(path: Path, indices: list[int], *, fps: float | None = None,
                image_topic: str | None = None) -> Iterator[tuple[int, float, np.ndarray]]:
    """Yield ``(index, time_s, bgr)`` for the sorted ``indices`` of the source at ``path``
    (``image_topic``: the topic of a ROS bag)."""
    from icemap.io.sources import open_source

    # Image folders need a rate for their times (only used for logging here); videos have one.
    if image_topic is not None:
        source = open_source(path, image_topic=image_topic)
    else:
        source = open_source(path, fps=fps) if path.is_dir() and fps else open_source(path)
    try:
        yield from source.read_frames(indices)
    finally:
        close = getattr(source, "close", None)
        if close is not None:
            close()


def load_mask(path: Path, shape: tuple[int, int]) -> np.ndarray:
    """The valid-pixel mask at ``path`` for frames of ``shape`` (H, W)."""
    from icemap.io.masks import load_mask as _load_mask

    return _load_mask(path, shape)


def frame_features(frame: np.ndarray, *, mask: np.ndarray | None, config: Any) -> FrameFeatures:
    """The frame's GFTT and SURF keypoints and its point-cover mask, recomputed for the picture
    with the run's parameters: the texture measure's own steps, as ``analyze_frame`` runs them,
    and nothing else (the anomaly methods do not run: their boxes are in detections.csv)."""
    from icemap.core.frame import texture_steps

    steps = texture_steps(frame, mask=mask, config=config, keep_cover=True)
    return FrameFeatures(gftt=np.asarray(steps.gftt.xy), surf=np.asarray(steps.surf.xy),
                         cover=steps.texture.cover)


# ------------------------------------------------------------------ drawing
def _scaled(frame: np.ndarray, width: int) -> tuple[np.ndarray, float]:
    h, w = frame.shape[:2]
    if width >= w:
        return frame.copy(), 1.0
    s = width / w
    return cv2.resize(frame, (width, max(1, round(h * s))), interpolation=cv2.INTER_AREA), s


def annotate(frame: np.ndarray, boxes: pd.DataFrame, *, features: FrameFeatures | None = None,
             mask: np.ndarray | None = None, width: int | None = None,
             methods: tuple[str, ...] | list[str] = (), labels: bool = True) -> np.ndarray:
    """The frame (scaled to ``width``) with keypoints and method-coloured detection boxes.

    Boxes are drawn at the scale of the output, so they stay visible on thumbnails; a method's
    box is grown by its place in ``methods`` so that boxes of several methods on one object
    nest instead of hiding each other; each anomaly is labelled once (``#id``).  Masked pixels
    are dimmed.
    """
    img, s = _scaled(frame, width or frame.shape[1])
    h, w = img.shape[:2]
    if mask is not None:
        m = cv2.resize((mask != 0).astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
        img[m == 0] = (img[m == 0] * 0.35).astype(np.uint8)
    unit = max(1.0, w / 640)  # drawing unit: 1 px at 640 px wide, more on big frames
    if features is not None:
        base = img.copy()
        if features.gftt is not None and len(features.gftt):
            r = max(1, round(1.6 * unit))
            for x, y in np.round(features.gftt * s).astype(int):
                cv2.circle(img, (int(x), int(y)), r, hex_to_bgr(GFTT_COLOUR), -1, cv2.LINE_AA)
        if features.surf is not None and len(features.surf):
            r = max(2, round(3 * unit))
            for x, y in np.round(features.surf * s).astype(int):
                cv2.circle(img, (int(x), int(y)), r, hex_to_bgr(SURF_COLOUR),
                           max(1, round(unit)), cv2.LINE_AA)
        # Keypoints at 70 % opacity: the ice and the anomaly stay visible through them.
        img = cv2.addWeighted(img, 0.7, base, 0.3, 0)
    thick = max(2, round(2 * unit))
    font_scale = 0.42 * unit
    order = {m: i for i, m in enumerate(dict.fromkeys(methods or ()))}
    labelled: dict[Any, tuple[int, int, int, int]] = {}
    for row in boxes.itertuples(index=False):
        method = str(row.method)
        colour = hex_to_bgr(method_colour(method))
        # Methods that find the same object give the same box: nest them so each colour shows.
        grow = order.setdefault(method, len(order)) * (thick + 1)
        x0, y0 = round(row.x0 * s) - grow, round(row.y0 * s) - grow
        x1, y1 = round(row.x1 * s) - 1 + grow, round(row.y1 * s) - 1 + grow
        cv2.rectangle(img, (x0, y0), (x1, y1), colour, thick, cv2.LINE_8)
        aid = getattr(row, "anomaly_id", None)
        key = int(aid) if aid is not None and pd.notna(aid) else ("det", x0, y0)
        old = labelled.get(key)
        labelled[key] = (min(x0, old[0]), min(y0, old[1]), max(x1, old[2]), max(y1, old[3])) \
            if old else (x0, y0, x1, y1)
    if labels:
        _draw_labels(img, {k: b for k, b in labelled.items() if isinstance(k, int)},
                     font_scale=font_scale, lw=max(1, round(unit)), gap=thick)
    return img


def _label_groups(boxes: dict[int, tuple[int, int, int, int]]) -> list[tuple[list[int], tuple]]:
    """Anomalies whose boxes overlap by more than a third (one object found by several
    methods) share one label; returns (ids, union box) per label, in id order."""
    groups: list[tuple[list[int], list[int]]] = []
    for key in sorted(boxes):
        b = boxes[key]
        for ids, u in groups:
            iw = min(b[2], u[2]) - max(b[0], u[0])
            ih = min(b[3], u[3]) - max(b[1], u[1])
            small = min((b[2] - b[0]) * (b[3] - b[1]), (u[2] - u[0]) * (u[3] - u[1]))
            if iw > 0 and ih > 0 and iw * ih > small / 3:
                ids.append(key)
                u[:] = [min(b[0], u[0]), min(b[1], u[1]), max(b[2], u[2]), max(b[3], u[3])]
                break
        else:
            groups.append(([key], list(b)))
    return [(ids, tuple(u)) for ids, u in groups]


def _draw_labels(img: np.ndarray, boxes: dict[int, tuple[int, int, int, int]], *,
                 font_scale: float, lw: int, gap: int) -> list[tuple[int, int, int, int]]:
    """``#id`` labels at a corner of their boxes, moved to another corner (or pushed down)
    where they would cover a label already drawn."""
    h, w = img.shape[:2]
    placed: list[tuple[int, int, int, int]] = []

    def free(r):
        return all(r[2] < q[0] or r[0] > q[2] or r[3] < q[1] or r[1] > q[3] for q in placed)

    for ids, (x0, y0, x1, y1) in _label_groups(boxes):
        text = "#" + "/".join(str(i) for i in ids)
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, font_scale, lw)
        spots = [(x0, y0 - gap), (x1 - tw, y0 - gap), (x0, y1 + th + gap + 2),
                 (x1 - tw, y1 + th + gap + 2)]
        rects = []
        for sx, sy in spots:
            tx = int(min(max(sx, 2), max(w - tw - 2, 2)))
            ty = int(min(max(sy, th + 2), h - base - 1))
            rects.append((tx - 2, ty - th - 2, tx + tw + 2, ty + base))
        rect = next((r for r in rects if free(r)), None)
        if rect is None:  # every corner taken: below the lowest label that covers the first
            r = rects[0]
            while not free(r) and r[3] + th + base + 4 < h:
                r = (r[0], r[1] + th + base + 4, r[2], r[3] + th + base + 4)
            rect = r
        placed.append(rect)
        cv2.rectangle(img, rect[:2], rect[2:], (255, 255, 255), -1)
        cv2.putText(img, text, (rect[0] + 2, rect[3] - base), cv2.FONT_HERSHEY_SIMPLEX,
                    font_scale, (0, 0, 0), lw, cv2.LINE_AA)
    return placed


def cover_image(cover: np.ndarray, *, mask: np.ndarray | None = None,
                width: int | None = None) -> np.ndarray:
    """Fig. 7 right: covered pixels white, uncovered black, masked-out pixels dark grey."""
    img = np.where(cover != 0, 255, 0).astype(np.uint8)
    if mask is not None:
        img[mask == 0] = 70
    if width and width < img.shape[1]:
        h = max(1, round(img.shape[0] * width / img.shape[1]))
        img = cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA)
    return img


def chip(frame: np.ndarray, box: tuple[int, int, int, int], *, method: str,
         size: int = CHIP_SIZE) -> np.ndarray:
    """A square crop around ``box`` with some context, scaled to ``size`` px, box outlined."""
    x0, y0, x1, y1 = box
    h, w = frame.shape[:2]
    side = max(x1 - x0, y1 - y0, 24) * 1.8
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    a0 = int(max(0, round(cx - side / 2)))
    b0 = int(max(0, round(cy - side / 2)))
    a1 = int(min(w, round(cx + side / 2)))
    b1 = int(min(h, round(cy + side / 2)))
    crop = frame[b0:b1, a0:a1]
    s = size / max(crop.shape[:2])
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_CUBIC
    out = cv2.resize(crop, (max(1, round(crop.shape[1] * s)), max(1, round(crop.shape[0] * s))),
                     interpolation=interp)
    p0 = (round((x0 - a0) * s), round((y0 - b0) * s))
    p1 = (round((x1 - a0) * s) - 1, round((y1 - b0) * s) - 1)
    cv2.rectangle(out, p0, p1, hex_to_bgr(method_colour(method)), 2, cv2.LINE_AA)
    return out


def _write(path: Path, img: np.ndarray, *, quality: int = 88) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if path.suffix == ".jpg" else \
        [cv2.IMWRITE_PNG_COMPRESSION, 6]
    if not cv2.imwrite(str(path), img, params):
        raise OSError(f"could not write {path}")


# ------------------------------------------------------------------ the gallery
def resolve_source(tables: RunTables) -> Path | None:
    """The run's source on this machine: as recorded, or relative to OUT or its parent. A live
    run of a network stream reads the recording it kept in OUT."""
    kept = tables.source.get("recording")
    if kept and (tables.out_dir / kept).is_file():
        return tables.out_dir / kept
    raw = tables.source.get("path")
    if not raw:
        return None
    p = Path(raw)
    candidates = [p] if p.is_absolute() else [p, tables.out_dir / p, tables.out_dir.parent / p]
    return next((c for c in candidates if c.exists()), None)


def _run_config(tables: RunTables):
    from icemap.config import load_config
    from icemap.errors import ConfigError

    try:
        return load_config(tables.run.get("config") or {})
    except ConfigError as exc:
        log.warning("run.json's configuration is not valid here (%s); keypoints are drawn "
                    "with the default configuration", exc)
        return load_config(None)


def _run_mask(tables: RunTables) -> np.ndarray | None:
    raw = ((tables.run.get("inputs") or {}).get("mask") or {}).get("path")
    if not raw:
        return None
    p = Path(raw)
    size = tables.frame_size
    for c in ([p] if p.is_absolute() else [p, tables.out_dir / p, tables.out_dir.parent / p]):
        if c.exists() and size is not None:
            return load_mask(c, (size[1], size[0]))
    log.warning("mask %s not found; frames of interest are drawn without it", raw)
    return None


def run_max_tiles(tables: RunTables, max_tiles: int | None = None) -> int:
    """``max_tiles`` if given, else the run's ``report.max_tiles``."""
    if max_tiles is not None:
        return int(max_tiles)
    from icemap.config import ReportParams

    return int(((tables.run.get("config") or {}).get("report") or {}).get(
        "max_tiles", ReportParams().max_tiles))


def tile_budget(anomalies: pd.DataFrame, *, max_tiles: int, tiles_for: tuple[str, ...] = ()
                ) -> tuple[set[int], dict[str, tuple[int, int]]]:
    """The anomalies whose thumbnail and chip are drawn: the ``max_tiles`` best by score of
    each method (all of the methods in ``tiles_for``); and per method (drawn, not drawn)."""
    if not len(anomalies) or "anomaly_id" not in anomalies:
        return set(), {}
    an = anomalies.assign(
        _m=anomalies["method"].astype(str) if "method" in anomalies else "",
        _s=pd.to_numeric(anomalies.get("best_score"), errors="coerce").fillna(-np.inf)
        if "best_score" in anomalies else 0.0)
    chosen: set[int] = set()
    counts: dict[str, tuple[int, int]] = {}
    for m, g in an.groupby("_m", sort=False):
        keep = g if m in tiles_for else g.sort_values(["_s", "anomaly_id"],
                                                      ascending=[False, True]).head(max_tiles)
        chosen |= {int(a) for a in keep["anomaly_id"]}
        counts[str(m)] = (len(keep), len(g) - len(keep))
    return chosen, counts


def render_frames(tables: RunTables, assets: Path, *, prefix: str = "assets",
                  max_gallery: int = 24,
                  progress: Callable[[str, int, int], None] | None = None,
                  max_tiles: int | None = None, tiles_for: tuple[str, ...] = ()) -> Gallery:
    """Write the gallery of frames of interest and the anomaly thumbnails/chips into ``assets``.

    Per frame of interest (the first ``max_gallery`` by rank): one full-size annotated JPEG,
    a thumbnail of it and a thumbnail of the point-cover mask.  Per anomaly, for the
    ``max_tiles`` best of each method by score (default: the run's ``report.max_tiles``; every
    one of the methods in ``tiles_for``): a thumbnail of its best frame with its box, and a
    chip (zoomed crop).  The returned paths start with ``prefix`` (where ``assets`` will sit
    relative to the report).
    """
    gallery = Gallery()
    foi_frames = [int(f) for f in tables.foi["frame"].head(max_gallery)]
    max_tiles = run_max_tiles(tables, max_tiles)
    drawn, gallery.tiles = tile_budget(tables.anomalies, max_tiles=max_tiles,
                                       tiles_for=tiles_for)
    best = {}
    if len(tables.anomalies) and "best_frame" in tables.anomalies:
        for row in tables.anomalies.itertuples(index=False):
            if pd.notna(row.best_frame) and int(row.anomaly_id) in drawn:
                best[int(row.anomaly_id)] = int(row.best_frame)
    wanted = sorted(set(foi_frames) | set(best.values()))
    if not wanted:
        return gallery
    src = resolve_source(tables)
    if src is None:
        gallery.problem = (f"the source {tables.source.get('path') or '(not recorded)'} "
                           f"was not found, so the frames of interest could not be drawn; "
                           f"put it back at that path and run `icemap report` again")
        log.warning("frames of interest not drawn: source %s not found",
                    tables.source.get("path"))
        return gallery
    try:
        config = _run_config(tables)
        mask = _run_mask(tables)
    except (IcemapError, OSError) as exc:  # the run's config or mask: the report still builds
        log.warning("frames of interest drawn without keypoints: %s", exc)
        config, mask = None, None
    dets = tables.detections
    by_frame = {int(k): g for k, g in dets.groupby("frame")} if len(dets) else {}
    best_box = {}
    if len(tables.anomalies):
        for row in tables.anomalies.itertuples(index=False):
            box = tuple(getattr(row, c, np.nan) for c in ("best_x0", "best_y0", "best_x1",
                                                          "best_y1"))
            if all(pd.notna(v) for v in box):
                best_box[int(row.anomaly_id)] = tuple(int(v) for v in box)
    want_foi = set(foi_frames)
    methods = tables.methods
    seen = 0
    features_ok = config is not None
    for index, _t, frame in _frames_or_problem(src, wanted, tables, gallery):
        seen += 1
        if progress:
            progress("frames of interest", seen, len(wanted))
        boxes = by_frame.get(int(index), dets.iloc[0:0])
        if int(index) in want_foi:
            feats = None
            if features_ok:
                try:
                    feats = frame_features(frame, mask=mask, config=config)
                except IcemapError as exc:  # pictures without keypoints
                    log.warning("keypoints not drawn: recomputing them on frame %d failed: %s",
                                index, exc)
                    features_ok = False
            gallery.frames[int(index)] = _write_foi(frame, int(index), boxes, feats, mask,
                                                    methods, assets, prefix,
                                                    primary=tables.primary)
        for aid, bf in best.items():
            if bf != int(index):
                continue
            mine = boxes[boxes["anomaly_id"] == aid] if "anomaly_id" in boxes else \
                boxes.iloc[0:0]
            method = str(mine["method"].iloc[0]) if len(mine) else "points"
            thumb = annotate(frame, mine, width=ANOMALY_THUMB_WIDTH, mask=mask,
                             methods=methods)
            name = f"anomalies/anomaly_{aid:04d}.jpg"
            _write(assets / name, thumb)
            gallery.anomaly_thumbs[aid] = f"{prefix}/{name}"
            if aid in best_box:
                cname = f"anomalies/anomaly_{aid:04d}_chip.jpg"
                _write(assets / cname, chip(frame, best_box[aid], method=method))
                gallery.anomaly_chips[aid] = f"{prefix}/{cname}"
    missing = want_foi - set(gallery.frames)
    if missing and gallery.problem is None:
        log.warning("%d frame(s) of interest could not be read from %s", len(missing), src)
    return gallery


def _frames_or_problem(src, wanted, tables: RunTables, gallery: Gallery):
    """The wanted frames of the source; when reading fails (an unreadable or changed source),
    the gallery records the problem and the frames read so far are kept."""
    frames = read_frames(src, wanted, fps=tables.fps, image_topic=tables.source.get("image_topic"))
    while True:
        try:
            item = next(frames)
        except StopIteration:
            return
        except (IcemapError, OSError) as exc:
            gallery.problem = (f"the source {src} could not be read ({exc}); the frames of "
                               f"interest are missing from the report")
            log.warning("frames of interest not drawn: %s", exc)
            return
        yield item


def _write_foi(frame, index, boxes, feats, mask, methods, assets: Path, prefix: str, *,
               primary: str | None = None) -> FrameImages:
    """The pictures of one frame of interest.

    A frame with detections is drawn with its boxes only (keypoints would bury a small
    animal); its keypoints go to a separate full-size picture.  A frame without detections (a
    texture or colour peak) shows its keypoints, which are what made it interesting.  The
    boxes drawn by default are the primary method's where it found something in the frame
    (else every method's); each other method's, and every method's together, are drawn too
    (``views``), so the report shows them a click away.
    """
    stem = f"foi/frame_{index:07d}"
    has_boxes = len(boxes) > 0
    shown = None if has_boxes else feats
    present = [m for m in methods if has_boxes and (boxes["method"] == m).any()]
    present += sorted(set(boxes["method"].astype(str)) - set(present)) if has_boxes else []
    lead = primary if primary in present else None
    default = boxes[boxes["method"] == lead] if lead is not None else boxes
    _write(assets / f"{stem}.jpg",
           annotate(frame, default, features=shown, mask=mask, methods=methods), quality=90)
    _write(assets / f"{stem}_thumb.jpg",
           annotate(frame, default, features=shown, mask=mask, width=THUMB_WIDTH,
                    methods=methods))
    views = [(lead or "all methods", f"{prefix}/{stem}.jpg", f"{prefix}/{stem}_thumb.jpg")]
    others = [m for m in present if m != lead]
    if lead is not None and others:
        others.append(None)  # every method's boxes together
    elif lead is None and len(present) == 1:
        others = []  # one method only: its boxes are the default picture
    for m in others:
        mine = boxes if m is None else boxes[boxes["method"] == m]
        tag = "all" if m is None else re.sub(r"[^A-Za-z0-9_-]+", "_", m)
        _write(assets / f"{stem}_m-{tag}.jpg",
               annotate(frame, mine, mask=mask, methods=methods), quality=90)
        _write(assets / f"{stem}_m-{tag}_thumb.jpg",
               annotate(frame, mine, mask=mask, width=THUMB_WIDTH, methods=methods))
        views.append((m or "all methods", f"{prefix}/{stem}_m-{tag}.jpg",
                      f"{prefix}/{stem}_m-{tag}_thumb.jpg"))
    _write(assets / f"{stem}_clean.jpg", frame, quality=92)
    small, _ = _scaled(frame, THUMB_WIDTH)
    _write(assets / f"{stem}_clean_thumb.jpg", small)
    keypoints = None
    if has_boxes and feats is not None:
        _write(assets / f"{stem}_keypoints.jpg",
               annotate(frame, boxes, features=feats, mask=mask, methods=methods), quality=90)
        keypoints = f"{prefix}/{stem}_keypoints.jpg"
    cover = None
    if feats is not None and feats.cover is not None:
        _write(assets / f"{stem}_cover.png", cover_image(feats.cover, mask=mask,
                                                         width=THUMB_WIDTH))
        cover = f"{prefix}/{stem}_cover.png"
    return FrameImages(frame=index, full=f"{prefix}/{stem}.jpg",
                       thumb=f"{prefix}/{stem}_thumb.jpg", cover=cover,
                       clean=f"{prefix}/{stem}_clean.jpg",
                       clean_thumb=f"{prefix}/{stem}_clean_thumb.jpg", keypoints=keypoints,
                       views=tuple(views))
