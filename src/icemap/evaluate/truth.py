"""Ground truth for ``icemap evaluate``: a simulator's ``truth.json`` or an analyst's VIAME CSV.

Both become one :class:`Truth`: per-frame facts (ice type, true non-ice fraction: simulator
only), the visible region of every anomaly in every frame (exact pixels from the simulator, the
box from an annotation) and one row per anomaly with its colour class.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from icemap.errors import InputError

COLOR_CLASSES = ("non-blue", "achromatic", "texture-only")
SIM_FORMAT = "icemap-sim-truth"

# Annotation classes that are not coloured, recognised by a word in their name (VIAME truth).
_ACHROMATIC_WORDS = ("white", "black", "dark", "shadow")
_TEXTURE_WORDS = ("crack", "hole", "deformation", "ridge", "texture", "ice-feature", "ice feature")


@dataclass(frozen=True, eq=False)
class Truth:
    """What really is in each frame.

    Attributes
    ----------
    kind : str
        ``"sim"`` (``truth.json``) or ``"viame"`` (annotations).
    frame_size : (W, H) or None
        The frames' size, when the truth knows it.
    frames : DataFrame
        Indexed by ``frame``: ``ice_type``, ``ice_share`` (of the majority type),
        ``second_share``, ``nonice_fraction`` (share of the frame's valid pixels that belong to
        non-blue anomalies). Empty for annotations, which say nothing of frames without boxes.
    visible : DataFrame
        One row per anomaly per frame where any of it shows: ``frame``, ``anomaly_id``,
        ``visible_px``, box ``x0, y0, x1, y1`` (half-open) and ``rle`` (run lengths of the
        visible pixels inside the box, or None when the whole box counts).
    anomalies : DataFrame
        ``anomaly_id``, ``kind``, ``color_class``, ``ice_type`` (may be empty).
    """

    kind: str
    frame_size: tuple[int, int] | None
    frames: pd.DataFrame
    visible: pd.DataFrame
    anomalies: pd.DataFrame
    path: str = ""


def load_truth(path: str | Path, *, nonblue_classes: tuple[str, ...] | None = None) -> Truth:
    """Read a simulator ``truth.json`` or a VIAME CSV (as DIVE exports it).

    Parameters
    ----------
    path : path
    nonblue_classes : tuple of str, optional
        VIAME only: annotation classes that are non-blue (coloured). Without it, a class is
        non-blue unless its name says it is a crack, hole, deformation (texture-only) or
        white/black (achromatic).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"truth file {path} does not exist: pass --truth truth.json (from "
                         "icemap simulate) or an annotation CSV in VIAME format")
    with open(path, "rb") as fh:
        head = fh.read(64).lstrip()
    if head.startswith(b"{"):
        return _load_sim(path)
    return _load_viame(path, nonblue_classes)


def _load_sim(path: Path) -> Truth:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"truth file {path} is not valid JSON: {exc}") from None
    if doc.get("format") != SIM_FORMAT:
        raise InputError(f"truth file {path} is JSON but not an icemap simulate truth.json "
                         f"(format {doc.get('format')!r}, expected {SIM_FORMAT!r})")
    try:
        frame_rows, vis_rows = [], []
        for f in doc["frames"]:
            shares = sorted(f["ice_fractions"].values(), reverse=True) + [0.0, 0.0]
            frame_rows.append(dict(frame=int(f["frame"]), ice_type=f["ice_type"],
                                   ice_share=shares[0], second_share=shares[1],
                                   nonice_fraction=float(f["nonice_fraction"])))
            for a in f["anomalies"]:
                x0, y0, x1, y1 = (int(v) for v in a["box"])
                vis_rows.append(dict(frame=int(f["frame"]), anomaly_id=int(a["id"]),
                                     visible_px=int(a["visible_px"]), x0=x0, y0=y0, x1=x1,
                                     y1=y1, rle=a.get("rle")))
        anomalies = pd.DataFrame(
            [dict(anomaly_id=int(a["id"]), kind=a["kind"], color_class=a["color_class"],
                  ice_type=a.get("ice_type")) for a in doc["anomalies"]],
            columns=["anomaly_id", "kind", "color_class", "ice_type"])
        size = tuple(int(v) for v in doc["frame_size"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"truth file {path} lacks or mangles {exc}: write it again with "
                         "icemap simulate") from None
    frames = pd.DataFrame(frame_rows, columns=["frame", "ice_type", "ice_share", "second_share",
                                               "nonice_fraction"]).set_index("frame")
    return Truth("sim", size, frames, _visible_frame(vis_rows), anomalies, str(path))


def _visible_frame(rows) -> pd.DataFrame:
    cols = ["frame", "anomaly_id", "visible_px", "x0", "y0", "x1", "y1", "rle"]
    df = pd.DataFrame(rows, columns=cols)
    for c in cols[:-1]:
        df[c] = df[c].astype(np.int64)
    return df


def _load_viame(path: Path, nonblue_classes) -> Truth:
    rows, classes = [], {}
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            for lineno, rec in enumerate(csv.reader(fh), 1):
                if not rec or not rec[0].strip() or rec[0].lstrip().startswith("#"):
                    continue
                if len(rec) < 9:
                    raise InputError(f"{path} line {lineno}: a VIAME row has at least 9 "
                                     f"columns (track id, video or image, frame, TL-x, TL-y, "
                                     f"BR-x, BR-y, confidence, length), got {len(rec)}")
                try:
                    track = int(float(rec[0]))
                    frame = int(float(rec[2]))
                    tlx, tly, brx, bry = (float(v) for v in rec[3:7])
                except ValueError:
                    raise InputError(f"{path} line {lineno}: track id, frame and box must be "
                                     f"numbers, got {rec[:7]}") from None
                label = rec[9].strip() if len(rec) > 9 and not rec[9].startswith("(") else ""
                if label:
                    classes.setdefault(track, label)
                x0, y0 = int(math.floor(min(tlx, brx))), int(math.floor(min(tly, bry)))
                x1, y1 = int(math.ceil(max(tlx, brx))), int(math.ceil(max(tly, bry)))
                x1, y1 = max(x1, x0 + 1), max(y1, y0 + 1)
                rows.append(dict(frame=frame, anomaly_id=track, visible_px=(x1 - x0) * (y1 - y0),
                                 x0=x0, y0=y0, x1=x1, y1=y1, rle=None))
    except UnicodeDecodeError:
        raise InputError(f"truth file {path} is neither JSON nor a text VIAME CSV") from None
    if not rows:
        raise InputError(f"truth file {path} has no annotation rows: is it a VIAME CSV "
                         "(track id, video or image name, frame, TL-x, TL-y, BR-x, BR-y, ...)?")
    visible = _visible_frame(rows)
    # a track holds one box per frame; should an export repeat one, keep the union's box
    visible = (visible.groupby(["frame", "anomaly_id"], as_index=False)
               .agg(x0=("x0", "min"), y0=("y0", "min"), x1=("x1", "max"), y1=("y1", "max")))
    visible["visible_px"] = (visible["x1"] - visible["x0"]) * (visible["y1"] - visible["y0"])
    visible["rle"] = None
    visible = visible[["frame", "anomaly_id", "visible_px", "x0", "y0", "x1", "y1", "rle"]]
    anomalies = pd.DataFrame(
        [dict(anomaly_id=t, kind=classes.get(t, ""),
              color_class=annotation_color_class(classes.get(t, ""), nonblue_classes),
              ice_type=None) for t in sorted(visible["anomaly_id"].unique())],
        columns=["anomaly_id", "kind", "color_class", "ice_type"])
    frames = pd.DataFrame(columns=["ice_type", "ice_share", "second_share", "nonice_fraction"],
                          index=pd.Index([], name="frame", dtype=np.int64))
    return Truth("viame", None, frames, visible, anomalies, str(path))


def annotation_color_class(label: str, nonblue_classes=None) -> str:
    """Colour class of an annotation class name (see :func:`load_truth`).

    Examples
    --------
    >>> annotation_color_class("ice crack"), annotation_color_class("white sponge")
    ('texture-only', 'achromatic')
    >>> annotation_color_class("anemone")
    'non-blue'
    """
    name = label.lower()
    if nonblue_classes is not None:
        if label in nonblue_classes:
            return "non-blue"
    if any(w in name for w in _TEXTURE_WORDS):
        return "texture-only"
    if any(w in name for w in _ACHROMATIC_WORDS):
        return "achromatic"
    return "texture-only" if nonblue_classes is not None else "non-blue"
