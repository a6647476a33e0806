"""Box annotations as truth: VIAME CSV, COCO JSON and Pascal VOC XML, put on a run's frames.

Each format becomes one :class:`Annotations` (boxes keyed by frame number or image name, and the
frames that were annotated, with or without boxes); :func:`on_run` resolves the keys to the
run's frames, rescales boxes drawn at another image size and says what does not match.
docs/evaluation.md states the rules.
"""

from __future__ import annotations

import json
import logging
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from icemap.errors import InputError

log = logging.getLogger(__name__)

BOX_COLUMNS = ["frame", "image", "truth_id", "label", "x0", "y0", "x1", "y1", "width",
               "height"]
_KEY_COLUMNS = ["frame", "image", "width", "height"]


@dataclass(frozen=True, eq=False)
class Annotations:
    """Boxes as an annotation tool wrote them.

    Attributes
    ----------
    kind : str
        ``"viame"``, ``"coco"`` or ``"voc"``.
    path : str
    boxes : DataFrame
        :data:`BOX_COLUMNS`: ``frame`` (number as written, or NaN), ``image`` (name, or None),
        ``truth_id`` (the object: a track id, else one per box), ``label`` (class name, may be
        ""), the box's corners, and the image size the box was drawn at (NaN when unrecorded).
    annotated : DataFrame
        Every frame or image the annotation covers, boxes or not (``frame``, ``image``,
        ``width``, ``height``).
    exhaustive : bool
        Frames the annotation does not list were looked at and hold nothing.
    """

    kind: str
    path: str
    boxes: pd.DataFrame
    annotated: pd.DataFrame
    exhaustive: bool = False


def sniff(path: Path) -> str | None:
    """``"sim"``, ``"coco"``, ``"voc"`` or ``"viame"`` for the truth at ``path`` (None: unknown)."""
    if path.is_dir():
        return "voc" if any(path.glob("*.xml")) else None
    if path.suffix.lower() == ".xml":
        return "voc"
    with open(path, "rb") as fh:
        head = fh.read(4096).lstrip()
    if head.startswith(b"{"):
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"truth file {path} is not valid JSON: {exc}") from None
        if isinstance(doc, dict) and doc.get("format") == "icemap-sim-truth":
            return "sim"
        if isinstance(doc, dict) and "images" in doc and "annotations" in doc:
            return "coco"
        return "sim"  # let the simulator's reader say what is wrong with it
    if head.startswith(b"<"):
        return "voc"
    return "viame"


def load_annotations(path: str | Path, *, exhaustive: bool = False) -> Annotations:
    """Read a VIAME CSV, a COCO JSON, or a Pascal VOC XML file or folder of them."""
    path = Path(path)
    kind = sniff(path) if path.exists() else None
    if kind == "coco":
        return _load_coco(path)
    if kind == "voc":
        return _load_voc(path)
    if kind == "viame":
        return _load_viame(path, exhaustive)
    raise InputError(f"truth {path} is not an annotation icemap reads: give a VIAME CSV, a COCO "
                     f"JSON, a Pascal VOC XML file or a folder of them")


def _frame_of(name: str) -> float:
    """The last number in a file name's stem (``f000012.xml`` -> 12), NaN without one."""
    digits = re.findall(r"\d+", Path(name).stem)
    return float(digits[-1]) if digits else math.nan


def _boxes(rows: list[dict]) -> pd.DataFrame:
    df = pd.DataFrame(rows, columns=BOX_COLUMNS)
    for c in ("frame", "x0", "y0", "x1", "y1", "width", "height"):
        df[c] = pd.to_numeric(df[c], errors="coerce").astype(float)
    df["label"] = df["label"].fillna("").astype(str)
    return df


def _keys(rows: list[dict]) -> pd.DataFrame:
    df = pd.DataFrame(rows, columns=_KEY_COLUMNS)
    for c in ("frame", "width", "height"):
        df[c] = pd.to_numeric(df[c], errors="coerce").astype(float)
    return df


def _load_viame(path: Path, exhaustive: bool) -> Annotations:
    from icemap.evaluate.viame import viame_rows

    try:
        rows = [dict(frame=r.frame, image=r.image, truth_id=r.track, label=r.label, x0=r.x0,
                     y0=r.y0, x1=r.x1, y1=r.y1) for r in viame_rows(path, min_columns=7)]
    except UnicodeDecodeError:
        raise InputError(f"truth file {path} is neither JSON, XML nor a text VIAME CSV") from None
    boxes = _boxes(rows)
    # a track's label is its first row's that has one (DIVE writes it on every row)
    labels = boxes[boxes["label"] != ""].groupby("truth_id")["label"].first()
    boxes["label"] = boxes["truth_id"].map(labels).fillna("")
    annotated = _keys(boxes[["frame", "image"]].drop_duplicates().to_dict("records"))
    return Annotations("viame", str(path), boxes, annotated, exhaustive)


def _load_coco(path: Path) -> Annotations:
    doc = json.loads(path.read_text(encoding="utf-8"))
    try:
        cats = {int(c["id"]): str(c.get("name", c["id"])) for c in doc.get("categories") or []}
        images = {}
        keys = []
        for img in doc["images"]:
            name = img.get("file_name") or img.get("name")
            frame = img.get("frame_index")
            if frame is None and name:
                frame = _frame_of(str(name))
            rec = dict(frame=frame, image=Path(str(name)).name if name else None,
                       width=img.get("width"), height=img.get("height"))
            images[int(img["id"])] = rec
            keys.append(rec)
        rows = []
        for n, a in enumerate(doc["annotations"]):
            img = images.get(int(a["image_id"]))
            if img is None:
                raise ValueError(f"annotation {a.get('id')} names image {a['image_id']}, "
                                 f"which is not in images")
            x, y, w, h = (float(v) for v in a["bbox"])
            tid = a.get("track_id")
            rows.append(dict(frame=img["frame"], image=img["image"],
                             truth_id=int(tid) if tid is not None else -1 - n,
                             label=cats.get(int(a.get("category_id", -1)), ""), x0=x, y0=y,
                             x1=x + w, y1=y + h, width=img["width"], height=img["height"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"truth file {path} is COCO JSON but lacks or mangles {exc}: images "
                         f"need id and file_name (or frame_index), annotations image_id and "
                         f"bbox [x, y, w, h]") from None
    boxes = _boxes(rows)
    # objects without a track: one each, numbered after the tracks
    free = boxes["truth_id"] < 0
    start = int(boxes.loc[~free, "truth_id"].max()) + 1 if (~free).any() else 1
    boxes.loc[free, "truth_id"] = np.arange(start, start + int(free.sum()))
    return Annotations("coco", str(path), boxes, _keys(keys))


def _load_voc(path: Path) -> Annotations:
    files = sorted(path.glob("*.xml")) if path.is_dir() else [path]
    if not files:
        raise InputError(f"truth folder {path} holds no .xml file: give a folder of Pascal VOC "
                         f"XML files (one per frame)")
    rows, keys = [], []
    for f in files:
        try:
            root = ET.parse(f).getroot()
        except ET.ParseError as exc:
            raise InputError(f"{f} is not readable XML ({exc}): give Pascal VOC files") from None
        if root.tag != "annotation":
            raise InputError(f"{f} is XML but not a Pascal VOC annotation (root <{root.tag}>, "
                             f"expected <annotation>)")
        size = root.find("size")
        width = size.findtext("width") if size is not None else None
        height = size.findtext("height") if size is not None else None
        key = dict(frame=_frame_of(f.name), image=f.stem, width=width, height=height)
        keys.append(key)
        for obj in root.findall("object"):
            bb = obj.find("bndbox")
            try:
                x0, y0, x1, y1 = (float(bb.findtext(k)) for k in ("xmin", "ymin", "xmax",
                                                                   "ymax"))
            except (AttributeError, TypeError, ValueError):
                raise InputError(f"{f}: an <object> without a numeric <bndbox> "
                                 f"(xmin, ymin, xmax, ymax)") from None
            # read as [xmin, xmax): tools differ on 0- or 1-based corners, and a pixel is
            # nothing beside the IoU threshold
            rows.append(dict(key, truth_id=len(rows) + 1,
                             label=(obj.findtext("name") or "").strip(),
                             x0=x0, y0=y0, x1=x1, y1=y1))
    return Annotations("voc", str(path), _boxes(rows), _keys(keys))


@dataclass(frozen=True, eq=False)
class OnRun:
    """Annotations resolved to a run's frames."""

    boxes: pd.DataFrame       # frame (run's), truth_id, label, x0, y0, x1, y1 (run pixels)
    frames: pd.Index          # the run's frames that are annotated (scored)
    unmatched: int            # annotated frames/images that are no analysed frame
    annotated: int            # annotated frames/images in the file
    rescaled_from: list[str]  # image sizes the boxes were drawn at, when not the run's


def on_run(ann: Annotations, run_frames: pd.DataFrame, size: tuple[int, int], *,
           frame_offset: int = 0) -> OnRun:
    """Put ``ann`` on the run's frames: by image name where the run's frames have files and a
    name matches, else by frame number (+ ``frame_offset``).

    Raises
    ------
    InputError
        No annotated frame is an analysed frame.
    """
    analysed = pd.Index(run_frames["frame"].astype(np.int64).unique(), name="frame")
    by_name: dict[str, int] = {}
    if "file" in run_frames:
        for f, name in zip(run_frames["frame"], run_frames["file"]):
            if pd.notna(name):
                by_name[Path(str(name)).name] = int(f)
                by_name.setdefault(Path(str(name)).stem, int(f))

    def resolve(df: pd.DataFrame) -> np.ndarray:
        out = np.full(len(df), -1, np.int64)
        for i, (frame, image) in enumerate(zip(df["frame"], df["image"])):
            if isinstance(image, str) and by_name:
                hit = by_name.get(Path(image).name, by_name.get(Path(image).stem))
                if hit is not None:
                    out[i] = hit
                    continue
            if pd.notna(frame):
                out[i] = int(frame) + frame_offset
        return out

    keys = ann.annotated.assign(run_frame=resolve(ann.annotated))
    keys = keys.drop_duplicates(["frame", "image"])
    matched = keys["run_frame"].isin(analysed)
    if ann.exhaustive:
        frames = analysed
    else:
        frames = pd.Index(sorted(set(keys.loc[matched, "run_frame"])), name="frame",
                          dtype=np.int64)
    if not matched.any():
        numbers = keys["frame"].dropna()
        said = (f"frame numbers {int(numbers.min())}..{int(numbers.max())}" if len(numbers)
                else f"images such as {keys['image'].dropna().iloc[0]!r}" if
                keys["image"].notna().any() else "no frame numbers")
        raise InputError(
            f"no annotated frame of {Path(ann.path).name} is a frame of the run: the truth "
            f"has {said}, the run analysed frames {int(analysed.min())}..{int(analysed.max())}"
            f"{' of images ' + repr(next(iter(by_name))) + ', ...' if by_name else ''}; check "
            f"that the truth is for this video, or shift it with --truth-frame-offset")
    unmatched = int((~matched).sum())
    if unmatched:
        log.warning("%d of %d annotated frames of %s are not frames of the run (not analysed, "
                    "or out of its range): they are not scored", unmatched, len(keys),
                    Path(ann.path).name)
    boxes = ann.boxes.assign(run_frame=resolve(ann.boxes))
    boxes = boxes[boxes["run_frame"].isin(frames)].copy()
    rescaled = []
    w, h = size
    drawn = boxes[["width", "height"]]
    other = drawn.notna().all(axis=1) & ((drawn["width"] != w) | (drawn["height"] != h))
    if other.any():
        sx = np.where(other, w / boxes["width"].where(other, w), 1.0)
        sy = np.where(other, h / boxes["height"].where(other, h), 1.0)
        boxes["x0"] *= sx
        boxes["x1"] *= sx
        boxes["y0"] *= sy
        boxes["y1"] *= sy
        rescaled = sorted({f"{int(a)}x{int(b)}" for a, b in drawn[other].to_numpy()})
        log.warning("%d boxes of %s were drawn on %s images: rescaled to the run's %dx%d",
                    int(other.sum()), Path(ann.path).name, ", ".join(rescaled), w, h)
    boxes = boxes.assign(frame=boxes["run_frame"].astype(np.int64))
    boxes = boxes[["frame", "truth_id", "label", "x0", "y0", "x1", "y1"]].reset_index(drop=True)
    return OnRun(boxes=boxes, frames=frames, unmatched=unmatched, annotated=len(keys),
                 rescaled_from=rescaled)


def iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over union of each box of ``a`` (N, 4) with each of ``b`` (M, 4), as
    half-open ``x0, y0, x1, y1``: an (N, M) array.

    Examples
    --------
    >>> iou(np.array([[0, 0, 10, 10]]), np.array([[5, 0, 15, 10], [0, 0, 10, 10]])).round(3)
    array([[0.333, 1.   ]])
    """
    a = np.asarray(a, float).reshape(-1, 4)
    b = np.asarray(b, float).reshape(-1, 4)
    iw = np.clip(np.minimum(a[:, None, 2], b[None, :, 2])
                 - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    ih = np.clip(np.minimum(a[:, None, 3], b[None, :, 3])
                 - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    inter = iw * ih
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def match_boxes(det: pd.DataFrame, truth: pd.DataFrame, *, min_iou: float,
                counted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One frame's detections against its truth boxes, one to one (Pascal VOC's rule).

    Detections in order of score (best first) each take the truth box they overlap most; it is
    a hit when that IoU is >= ``min_iou`` and the box is not taken yet; a second detection of a
    taken box is false. A detection whose best box is not ``counted`` (a class the method is
    not scored on) is neither.

    Returns
    -------
    outcome : (N,) object array of ``"true"``, ``"false"``, ``"dont-care"``
    truth_index : (N,) int array, the matched truth row or -1
    """
    n = len(det)
    outcome = np.full(n, "false", dtype=object)
    matched = np.full(n, -1, np.int64)
    if n == 0 or len(truth) == 0:
        return outcome, matched
    overlap = iou(det[["x0", "y0", "x1", "y1"]].to_numpy(float),
                  truth[["x0", "y0", "x1", "y1"]].to_numpy(float))
    score = pd.to_numeric(det["score"], errors="coerce").fillna(0).to_numpy() if "score" in det \
        else np.zeros(n)
    taken = np.zeros(len(truth), bool)
    for i in np.argsort(-score, kind="stable"):
        j = int(np.argmax(overlap[i]))
        if overlap[i, j] < min_iou:
            continue
        if not counted[j]:
            outcome[i] = "dont-care"
        elif not taken[j]:
            taken[j] = True
            outcome[i] = "true"
            matched[i] = j
    return outcome, matched
