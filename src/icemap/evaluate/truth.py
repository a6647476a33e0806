"""Ground truth for ``icemap evaluate``: a simulator's ``truth.json`` or an analyst's VIAME CSV.

This module owns the truth format: ``icemap simulate`` writes ``truth.json`` through
:func:`sim_truth_document` and :func:`write_sim_truth`, with the masks encoded by
:func:`rle_encode`, and :func:`load_truth` reads it back (docs/simulator.md gives the schema).

Both kinds of truth become one :class:`Truth`: per-frame facts (ice type, true non-ice fraction,
algae coverage of the background: simulator only), the visible region of every anomaly in every
frame (exact pixels from the simulator, the box from an annotation), the regions a detector
must not flag (burned-in overlays, vehicle parts, the lamps' hot spot, particles in the water,
algal background) and one row per anomaly with its colour class.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from icemap.errors import InputError
from icemap.io.atomic import write_text

COLOR_CLASSES = ("non-blue", "achromatic", "texture-only")
SIM_FORMAT = "icemap-sim-truth"
SIM_VERSION = 2
"""Version 2 added ``do_not_flag``, ``do_not_flag_static`` and ``algae_coverage``."""

ICE_TYPES = ("first-year", "multi-year", "platelet", "frazil", "sediment")
"""Ice types, the paper's four in increasing order of texture (Table I) and then sediment-laden
basal ice (icemap's simulator); the index is the label value of the simulator's ice layer."""
PAPER_ICE_TYPES = ICE_TYPES[:4]

DO_NOT_FLAG_CAUSES = ("overlay", "vehicle", "lit", "particles", "algae-background")
"""What a detector must not flag as an anomaly: burned-in text, a vehicle part in view, the
lamps' hot spot, particles in the water (marine snow, bubbles) and algae covering the background
(a change of scene, not an anomaly)."""


def rle_encode(mask: np.ndarray) -> list[int]:
    """Run lengths of a 2-D boolean mask read row by row, starting with a run of False.

    Examples
    --------
    >>> rle_encode(np.array([[0, 1, 1], [1, 0, 0]], bool))
    [1, 3, 2]
    """
    flat = np.asarray(mask, bool).ravel()
    if flat.size == 0:
        return []
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    runs = np.diff(np.concatenate(([0], change, [flat.size])))
    if flat[0]:
        runs = np.concatenate(([0], runs))
    return [int(r) for r in runs]


def rle_decode(runs, shape: tuple[int, int]) -> np.ndarray:
    """Inverse of :func:`rle_encode`: the (h, w) boolean mask.

    Examples
    --------
    >>> rle_decode([1, 3, 2], (2, 3)).astype(int).tolist()
    [[0, 1, 1], [1, 0, 0]]
    """
    runs = np.asarray(runs, np.int64)
    total = int(shape[0]) * int(shape[1])
    if runs.sum() != total:
        raise ValueError(f"run lengths add up to {int(runs.sum())}, not to the box's {total} px")
    values = np.arange(len(runs)) % 2 == 1
    return np.repeat(values, runs).reshape(shape)


def mask_region(mask: np.ndarray) -> dict | None:
    """``{"box": [x0, y0, x1, y1], "rle": [...], "px": n}`` of a frame mask (None if empty)."""
    rows = np.flatnonzero(mask.any(1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(mask.any(0))
    x0, y0, x1, y1 = int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1
    return dict(box=[x0, y0, x1, y1], rle=rle_encode(mask[y0:y1, x0:x1]),
                px=int(np.count_nonzero(mask)))


def do_not_flag_regions(masks: dict[str, np.ndarray] | None) -> list[dict]:
    """``[{"cause", "box", "rle"}, ...]`` of the non-empty masks of ``{cause: (H, W) bool}``."""
    out = []
    for cause, mask in (masks or {}).items():
        region = mask_region(mask)
        if region is not None:
            out.append(dict(cause=cause, box=region["box"], rle=region["rle"]))
    return out


def sim_truth_document(*, mission: dict, frame_size, camera: dict, coordinates: dict,
                       ice_types, anomalies: list[dict], frames: list[dict],
                       do_not_flag_static: list[dict], icemap_version: str) -> dict:
    """The content of a simulator's ``truth.json`` (schema: docs/simulator.md).

    ``frames`` are the per-frame records (``frame``, ``time_s``, ``ice_type``, ``ice_fractions``,
    ``valid_px``, ``nonice_fraction``, ``nonice_px``, ``algae_coverage``, ``anomalies``,
    ``do_not_flag``, ``pose``); ``do_not_flag_static`` the regions that hold in every frame.
    """
    seen: dict[int, list[int]] = {}
    best: dict[int, tuple[int, int]] = {}
    for f in frames:
        for a in f["anomalies"]:
            seen.setdefault(a["id"], []).append(f["frame"])
            if a["visible_px"] > best.get(a["id"], (0, -1))[0]:
                best[a["id"]] = (a["visible_px"], f["frame"])
    records = []
    for a in anomalies:
        rec = dict(a)
        frames_seen = seen.get(a["id"], [])
        rec["frames_seen"] = _ranges(frames_seen)
        rec["n_frames_seen"] = len(frames_seen)
        rec["best_frame"] = best[a["id"]][1] if a["id"] in best else None
        records.append(rec)
    return dict(
        format=SIM_FORMAT, version=SIM_VERSION, icemap_version=icemap_version,
        mission=mission, frame_size=[int(v) for v in frame_size], camera=camera,
        coordinates=coordinates, ice_types=list(ice_types), color_classes=list(COLOR_CLASSES),
        do_not_flag_causes=list(DO_NOT_FLAG_CAUSES), do_not_flag_static=do_not_flag_static,
        anomalies=records, frames=frames,
    )


def write_sim_truth(path: str | Path, doc: dict) -> None:
    """Write ``doc`` as compact JSON, atomically."""
    write_text(path, json.dumps(doc, separators=(",", ":")))


def _ranges(frames: list[int]) -> list[list[int]]:
    """[[first, last], ...] runs of consecutive frame numbers."""
    out: list[list[int]] = []
    for f in frames:
        if out and f == out[-1][1] + 1:
            out[-1][1] = f
        else:
            out.append([f, f])
    return out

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
    do_not_flag : DataFrame
        Regions a detector must not flag: ``frame`` (-1 = every frame), ``cause`` (one of
        :data:`DO_NOT_FLAG_CAUSES`), box ``x0, y0, x1, y1`` and ``rle`` of its pixels. Empty
        for annotations and for truths written before version 2.
    """

    kind: str
    frame_size: tuple[int, int] | None
    frames: pd.DataFrame
    visible: pd.DataFrame
    anomalies: pd.DataFrame
    path: str = ""
    do_not_flag: pd.DataFrame = field(default_factory=lambda: _region_frame([]))

    def do_not_flag_masks(self, frame: int, size: tuple[int, int]) -> dict[str, np.ndarray]:
        """``{cause: (H, W) bool}`` of the regions not to flag in ``frame`` (static ones too)."""
        dnf = self.do_not_flag
        rows = dnf[(dnf["frame"] == frame) | (dnf["frame"] == -1)]
        out: dict[str, np.ndarray] = {}
        for r in rows.itertuples(index=False):
            m = out.setdefault(r.cause, np.zeros((size[1], size[0]), bool))
            m[r.y0:r.y1, r.x0:r.x1] |= rle_decode(r.rle, (r.y1 - r.y0, r.x1 - r.x0))
        return out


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
        frame_rows, vis_rows, dnf_rows = [], [], []
        for r in doc.get("do_not_flag_static", []):
            dnf_rows.append(_region_row(-1, r))
        for f in doc["frames"]:
            shares = sorted(f["ice_fractions"].values(), reverse=True) + [0.0, 0.0]
            frame_rows.append(dict(frame=int(f["frame"]), ice_type=f["ice_type"],
                                   ice_share=shares[0], second_share=shares[1],
                                   nonice_fraction=float(f["nonice_fraction"]),
                                   algae_coverage=float(f.get("algae_coverage", 0.0))))
            for r in f.get("do_not_flag", []):
                dnf_rows.append(_region_row(int(f["frame"]), r))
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
                                               "nonice_fraction", "algae_coverage"]
                          ).set_index("frame")
    return Truth("sim", size, frames, _visible_frame(vis_rows), anomalies, str(path),
                 _region_frame(dnf_rows))


def _region_row(frame: int, r: dict) -> dict:
    if r["cause"] not in DO_NOT_FLAG_CAUSES:
        raise ValueError(f"do-not-flag cause {r['cause']!r}")
    x0, y0, x1, y1 = (int(v) for v in r["box"])
    return dict(frame=frame, cause=r["cause"], x0=x0, y0=y0, x1=x1, y1=y1, rle=r["rle"])


def _region_frame(rows) -> pd.DataFrame:
    cols = ["frame", "cause", "x0", "y0", "x1", "y1", "rle"]
    df = pd.DataFrame(rows, columns=cols)
    for c in ("frame", "x0", "y0", "x1", "y1"):
        df[c] = df[c].astype(np.int64)
    return df


def _visible_frame(rows) -> pd.DataFrame:
    cols = ["frame", "anomaly_id", "visible_px", "x0", "y0", "x1", "y1", "rle"]
    df = pd.DataFrame(rows, columns=cols)
    for c in cols[:-1]:
        df[c] = df[c].astype(np.int64)
    return df


def _load_viame(path: Path, nonblue_classes) -> Truth:
    from icemap.evaluate.viame import viame_rows

    try:
        found = viame_rows(path, min_columns=9, need_frame=True)
    except UnicodeDecodeError:
        raise InputError(f"truth file {path} is neither JSON nor a text VIAME CSV") from None
    rows, classes = [], {}
    for r in found:
        if r.label:
            classes.setdefault(r.track, r.label)
        x0, y0 = int(math.floor(r.x0)), int(math.floor(r.y0))
        x1, y1 = int(math.ceil(r.x1)), int(math.ceil(r.y1))
        x1, y1 = max(x1, x0 + 1), max(y1, y0 + 1)
        rows.append(dict(frame=int(r.frame), anomaly_id=r.track, visible_px=(x1 - x0) * (y1 - y0),
                         x0=x0, y0=y0, x1=x1, y1=y1, rle=None))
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
    frames = pd.DataFrame(columns=["ice_type", "ice_share", "second_share", "nonice_fraction",
                                   "algae_coverage"],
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
