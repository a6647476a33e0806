"""Scores of an analysis against ground truth, with the matching rules of docs/evaluation.md.

Pure functions on pandas tables (``frames.csv``, ``detections.csv`` and a
:class:`~icemap.evaluate.truth.Truth`); docs/evaluation.md states every rule.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from icemap.config import MatchRules
from icemap.evaluate.truth import COLOR_CLASSES, ICE_TYPES, Truth, rle_decode
from icemap.methods import METHODS


def scored_classes(method: str) -> tuple[str, ...]:
    """Colour classes a method is scored on (its registry entry's ``scored_on``): colour
    methods non-blue anomalies only, the others all; a method the registry does not know, all.
    """
    spec = METHODS.get(method)
    return ("non-blue",) if spec is not None and spec.scored_on == "non-blue" else COLOR_CLASSES


# --------------------------------------------------------------------------- matching
def match_detections(detections: pd.DataFrame, truth: Truth, *, method: str,
                     frame_area: int, rules: MatchRules = MatchRules()
                     ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Classify one method's detections as true, false or don't care.

    A detection is *true* when its box meets the grown visible pixels of a visible anomaly of a
    class the method is scored on; *don't care* when it meets only slivers or anomalies the
    method is not scored on; *false* otherwise.

    Returns
    -------
    detections : DataFrame
        The method's rows with ``outcome`` (``true`` | ``false`` | ``dont-care``) and
        ``truth_id`` (the matched anomaly with the most visible pixels, or -1).
    hits : DataFrame
        Every (detection row, frame, anomaly) pair that meets, with ``counted`` (visible and of
        a scored class).
    """
    det = detections[detections["method"] == method].copy()
    det["_row"] = np.arange(len(det))
    vis = _visible_with_flags(truth, method, frame_area, rules)
    pairs = det[["_row", "frame", "x0", "y0", "x1", "y1"]].merge(
        vis.rename(columns={"x0": "ax0", "y0": "ay0", "x1": "ax1", "y1": "ay1"}),
        on="frame", how="inner")
    g = rules.grow_px
    near = ((pairs["ax0"] < pairs["x1"] + g) & (pairs["x0"] - g < pairs["ax1"])
            & (pairs["ay0"] < pairs["y1"] + g) & (pairs["y0"] - g < pairs["ay1"]))
    pairs = pairs[near]
    if len(pairs):
        meets = [_meets(r, g) for r in pairs.itertuples(index=False)]
        pairs = pairs[np.asarray(meets, bool)]
    hits = pairs[["_row", "frame", "anomaly_id", "visible_px", "counted"]].reset_index(drop=True)
    outcome = np.full(len(det), "false", dtype=object)
    truth_id = np.full(len(det), -1, np.int64)
    if len(hits):
        outcome[hits["_row"].unique()] = "dont-care"
        good = hits[hits["counted"]].sort_values("visible_px", ascending=False)
        first = good.drop_duplicates("_row")
        outcome[first["_row"].to_numpy()] = "true"
        truth_id[first["_row"].to_numpy()] = first["anomaly_id"].to_numpy()
    if "on_overlay" in det:  # burned-in text and vehicle parts hide no anomaly: never true
        over = det["on_overlay"].to_numpy(bool)
        outcome[over] = "false"
        truth_id[over] = -1
    det["outcome"] = outcome
    det["truth_id"] = truth_id
    if "dnf_cause" in det:
        det["false_cause"] = np.where(outcome == "false", det["dnf_cause"], "")
    return det.drop(columns="_row"), hits


_CAUSE_ORDER = ("overlay", "vehicle", "particles", "algae-background", "lit")


def annotate_do_not_flag(detections: pd.DataFrame, truth: Truth, size: tuple[int, int]
                         ) -> pd.DataFrame:
    """Say for every detection what it lies on of the truth's do-not-flag regions.

    Adds ``on_overlay`` (the box centre is on burned-in text or a vehicle part: the detection
    is false whatever it meets) and ``dnf_cause``, which :func:`match_detections` reports as
    the cause of false detections: the first of ``overlay``, ``vehicle``, ``particles``,
    ``algae-background``, ``lit`` whose pixels cover at least a quarter of the box (the lamps'
    lit region is large, so it comes last), else the one covering most of it, else ``other``.
    """
    det = detections.copy()
    det["on_overlay"] = False
    det["dnf_cause"] = "other"
    if truth.do_not_flag.empty or det.empty:
        return det
    width, height = size
    on_overlay = det["on_overlay"].to_numpy().copy()
    cause = det["dnf_cause"].to_numpy().copy()
    for frame, idx in det.groupby("frame").indices.items():
        masks = truth.do_not_flag_masks(int(frame), size)
        if not masks:
            continue
        sub = det.iloc[idx]
        x0 = np.clip(sub["x0"].to_numpy(), 0, width)
        x1 = np.clip(sub["x1"].to_numpy(), 0, width)
        y0 = np.clip(sub["y0"].to_numpy(), 0, height)
        y1 = np.clip(sub["y1"].to_numpy(), 0, height)
        cx = np.clip((x0 + x1) // 2, 0, width - 1)
        cy = np.clip((y0 + y1) // 2, 0, height - 1)
        best = np.zeros(len(idx))
        chosen = np.zeros(len(idx), bool)
        area = np.maximum((x1 - x0) * (y1 - y0), 1)
        for name in _CAUSE_ORDER:
            m = masks.get(name)
            if m is None:
                continue
            if name in ("overlay", "vehicle"):
                on_overlay[idx] |= m[cy, cx]
            share = _box_sums(m, x0, y0, x1, y1) / area
            take = ~chosen & ((share >= 0.25) | (share > best))
            cause[idx[take]] = name
            best = np.where(take, share, best)
            chosen |= share >= 0.25
    det["on_overlay"] = on_overlay
    det["dnf_cause"] = cause
    return det


def _box_sums(mask: np.ndarray, x0, y0, x1, y1) -> np.ndarray:
    """Pixels of ``mask`` inside each box ``[y0:y1, x0:x1]``: counted box by box (counting is
    much cheaper per pixel than an integral image), unless the boxes together cover the frame
    many times over; then read off the mask's integral image."""
    if int(((x1 - x0) * (y1 - y0)).sum()) < 16 * mask.size:
        return np.array([np.count_nonzero(mask[b:d, a:c]) for a, b, c, d in zip(x0, y0, x1, y1)],
                        np.int64)
    ii = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), np.int64)
    ii[1:, 1:] = mask.cumsum(0, dtype=np.int32).cumsum(1)
    return ii[y1, x1] - ii[y0, x1] - ii[y1, x0] + ii[y0, x0]


def _visible_with_flags(truth: Truth, method: str, frame_area: int, rules: MatchRules):
    """Truth's visible regions with ``visible`` (not a sliver) and ``counted`` for a method."""
    vis = truth.visible.merge(truth.anomalies[["anomaly_id", "color_class"]], on="anomaly_id",
                              how="left")
    vis["color_class"] = vis["color_class"].fillna("non-blue")
    vis["visible"] = vis["visible_px"] >= rules.min_visible_fraction * frame_area
    vis["counted"] = vis["visible"] & vis["color_class"].isin(scored_classes(method))
    return vis


def _meets(r, g: int) -> bool:
    """Does the detection box, grown by g px, contain a visible pixel of the anomaly?"""
    if r.rle is None or (isinstance(r.rle, float) and np.isnan(r.rle)):
        return True  # the whole box is visible and the boxes already meet
    mask = rle_decode(r.rle, (r.ay1 - r.ay0, r.ax1 - r.ax0))
    c0, c1 = max(r.x0 - g, r.ax0) - r.ax0, min(r.x1 + g, r.ax1) - r.ax0
    r0, r1 = max(r.y0 - g, r.ay0) - r.ay0, min(r.y1 + g, r.ay1) - r.ay0
    return bool(mask[r0:r1, c0:c1].any())


# --------------------------------------------------------------------------- method scores
def score_method(detections: pd.DataFrame, truth: Truth, frames: pd.Series, *, method: str,
                 frame_area: int, rules: MatchRules = MatchRules(),
                 ice_type: pd.Series | None = None, straddle: pd.Series | None = None) -> dict:
    """Frame accuracy, anomaly recall, false detections and precision of one method.

    Parameters
    ----------
    detections : DataFrame
        ``detections.csv`` (all methods).
    truth : Truth
    frames : Series of int
        The frames that were analysed (and that the truth covers).
    method : str
    frame_area : int
        Pixels of a frame, for the visible threshold.
    ice_type, straddle : Series indexed by frame, optional
        Majority ice type and whether the frame straddles two types, for per-type accuracy.
    """
    frames = pd.Index(np.asarray(frames, np.int64), name="frame")
    det = detections[detections["frame"].isin(frames)]
    scored, hits = match_detections(det, truth, method=method, frame_area=frame_area,
                                    rules=rules)
    vis = _visible_with_flags(truth, method, frame_area, rules)
    vis = vis[vis["frame"].isin(frames)]
    counted = vis[vis["counted"]]

    truth_pos, detected, false_frames, correct = _frame_flags(frames, counted, scored)
    true_frames = _frames_with(frames, scored.loc[scored["outcome"] == "true", "frame"])

    hit_pairs = hits[hits["counted"]][["frame", "anomaly_id"]].drop_duplicates()
    found_ids = sorted(int(a) for a in hit_pairs["anomaly_id"].unique())
    all_ids = sorted(int(a) for a in counted["anomaly_id"].unique())
    n_pairs = len(counted[["frame", "anomaly_id"]].drop_duplicates())

    # Unique anomalies the method's own linking made (anomalies.csv rows of this method seen
    # in the evaluated frames), against the anomalies of the truth it is scored on.
    mine = det[det["method"] == method]
    linked = (pd.to_numeric(mine["anomaly_id"], errors="coerce").dropna().nunique()
              if "anomaly_id" in mine else None)

    n_true = int((scored["outcome"] == "true").sum())
    n_false = int((scored["outcome"] == "false").sum())
    by_cause = {}
    if "false_cause" in scored:
        false_rows = scored[scored["outcome"] == "false"]
        for c, grp in false_rows.groupby("false_cause"):
            by_cause[str(c)] = dict(detections=len(grp), frames=int(grp["frame"].nunique()))
    out = dict(
        scored_on=list(scored_classes(method)),
        frames=dict(
            total=len(frames), correct=int(correct.sum()),
            with_truth=int(truth_pos.sum()), with_detection=int(detected.sum()),
            missed=int((truth_pos & ~true_frames).sum()),
            with_false_detection=int(false_frames.sum()),
        ),
        frame_accuracy_pct=_pct(correct.sum(), len(frames)),
        frame_accuracy_by_ice_pct={},
        anomalies=dict(total=len(all_ids), detected=len(found_ids),
                       recall_pct=_pct(len(found_ids), len(all_ids)),
                       detected_ids=found_ids,
                       missed_ids=sorted(set(all_ids) - set(found_ids))),
        unique_anomalies=dict(found=linked, truth=len(all_ids),
                              excess=None if linked is None else int(linked) - len(all_ids)),
        anomaly_frames=dict(total=n_pairs, detected=len(hit_pairs),
                            recall_pct=_pct(len(hit_pairs), n_pairs)),
        detections=dict(total=len(scored), true=n_true, false=n_false,
                        dont_care=int((scored["outcome"] == "dont-care").sum()),
                        precision_pct=_pct(n_true, n_true + n_false)),
        false_by_cause=by_cause,
        false_frames=[int(f) for f in false_frames[false_frames].index],
        missed_frames=[int(f) for f in (truth_pos & ~true_frames)[truth_pos & ~true_frames].index],
    )
    if ice_type is not None:
        types = ice_type.reindex(frames)
        by = {}
        for t in [t for t in ICE_TYPES if (types == t).any()] + sorted(
                set(types.dropna()) - set(ICE_TYPES)):
            sel = (types == t).to_numpy()
            by[t] = dict(frames=int(sel.sum()), correct=int(correct[sel].sum()),
                         pct=_pct(correct[sel].sum(), sel.sum()))
        if straddle is not None:
            st = straddle.reindex(frames).fillna(False).astype(bool).to_numpy()
            by["straddling"] = dict(frames=int(st.sum()), correct=int(correct[st].sum()),
                                    pct=_pct(correct[st].sum(), st.sum()))
            clean = ~st
            by["not straddling"] = dict(frames=int(clean.sum()),
                                        correct=int(correct[clean].sum()),
                                        pct=_pct(correct[clean].sum(), clean.sum()))
        out["frame_accuracy_by_ice_pct"] = by
    return out


# --------------------------------------------------------------------------- per-frame figures
def texture_consistency(texture: pd.Series, ice_type: pd.Series,
                        straddle: pd.Series | None = None) -> dict:
    """Share of frames whose texture is nearest the median of their own ice type (Table I).

    Parameters
    ----------
    texture : Series indexed by frame
        ``texture_pct`` of each frame.
    ice_type : Series indexed by frame
        The truth's majority ice type.
    straddle : Series of bool, optional
        Frames that straddle two types; reported apart.
    """
    df = pd.DataFrame({"texture": texture, "ice": ice_type}).dropna()
    if df.empty:
        return dict(frames=0, consistency_pct=None, ranking=[], per_type={})
    medians = df.groupby("ice")["texture"].median()
    types = medians.index.to_numpy()
    dist = np.abs(df["texture"].to_numpy()[:, None] - medians.to_numpy()[None, :])
    nearest = types[np.argmin(dist, axis=1)]
    ok = nearest == df["ice"].to_numpy()
    ranking = [str(t) for t in medians.sort_values(kind="stable").index]
    expected = [t for t in ICE_TYPES if t in medians.index]
    out = dict(frames=len(df), consistent=int(ok.sum()), consistency_pct=_pct(ok.sum(), len(df)),
               ranking=ranking, ranking_as_paper=ranking == expected,
               per_type={str(t): dict(frames=int((df["ice"] == t).sum()),
                                      median_texture_pct=float(m))
                         for t, m in medians.reindex(expected + sorted(
                             set(medians.index) - set(expected))).items()})
    if straddle is not None:
        st = straddle.reindex(df.index).fillna(False).astype(bool).to_numpy()
        out["consistency_pct_not_straddling"] = _pct(ok[~st].sum(), (~st).sum())
        out["consistency_pct_straddling"] = _pct(ok[st].sum(), st.sum())
    return out


def colour_accuracy(nonice_pct: pd.Series, nonice_fraction: pd.Series, *,
                    tolerance_pp: float = 1.0) -> dict:
    """Share of frames whose ``nonice_pct`` is within ``tolerance_pp`` of the truth's."""
    df = pd.DataFrame({"est": nonice_pct, "true": 100.0 * nonice_fraction}).dropna()
    if df.empty:
        return dict(frames=0, within_pct=None)
    err = (df["est"] - df["true"]).abs()
    within = err <= tolerance_pp + 1e-9
    return dict(frames=len(df), within=int(within.sum()), within_pct=_pct(within.sum(), len(df)),
                tolerance_pp=tolerance_pp, mean_abs_error_pp=round(float(err.mean()), 4),
                max_abs_error_pp=round(float(err.max()), 4),
                bad_frames=[int(f) for f in df.index[~within]])


def straddling(truth_frames: pd.DataFrame, rules: MatchRules = MatchRules()) -> pd.Series:
    """Frames whose second ice type covers at least ``straddle_min_share`` of the view."""
    return truth_frames["second_share"] >= rules.straddle_min_share


def _frames_with(frames, hit: pd.Series) -> pd.Series:
    """True for each of ``frames`` that is among the frame numbers ``hit``."""
    flags = pd.Series(False, index=frames)
    flags[hit.unique()] = True
    return flags


def _frame_flags(frames, counted: pd.DataFrame, scored: pd.DataFrame
                 ) -> tuple[pd.Series, pd.Series, pd.Series, pd.Series]:
    """Per frame: it holds a counted truth; a detection decided true or false; a false one;
    and the frame is right (detected exactly when it holds a truth: the paper's accuracy)."""
    truth_pos = _frames_with(frames, counted["frame"])
    detected = _frames_with(frames, scored.loc[scored["outcome"] != "dont-care", "frame"])
    false_frames = _frames_with(frames, scored.loc[scored["outcome"] == "false", "frame"])
    return truth_pos, detected, false_frames, truth_pos == detected


def _pct(num, den) -> float | None:
    return None if not den else round(100.0 * float(num) / float(den), 2)


# --------------------------------------------------------------------------- box annotations
def score_boxes(detections: pd.DataFrame, truth, *, method: str, min_iou: float,
                color_class: dict[str, str]) -> tuple[dict, pd.DataFrame]:
    """Precision and recall of one method against box annotations (``truth``: an
    :class:`~icemap.evaluate.annotations.OnRun`), on the annotated frames only.

    A detection is true when it is the first (by score) to overlap a truth box of a class the
    method is scored on with IoU >= ``min_iou``; false otherwise, unless its best box is of a
    class the method is not scored on (don't care). ``color_class`` maps each label to its
    colour class.

    Returns
    -------
    scores : dict
        As :func:`score_method` gives them, plus ``boxes`` and ``per_class``.
    scored : DataFrame
        The method's detections on annotated frames with ``outcome`` and ``truth_id``.
    """
    from icemap.evaluate.annotations import match_boxes

    frames = truth.frames
    classes = scored_classes(method)
    tb = truth.boxes.assign(cls=truth.boxes["label"].map(color_class).fillna("non-blue"))
    tb["counted"] = tb["cls"].isin(classes)
    det = detections[(detections["method"] == method)
                     & detections["frame"].isin(frames)].reset_index(drop=True)
    outcome = np.full(len(det), "false", dtype=object)
    truth_id = np.full(len(det), -1, np.int64)
    found_rows: list[int] = []
    by_frame = tb.groupby("frame").indices
    for f, idx in det.groupby("frame").indices.items():
        rows = by_frame.get(f)
        if rows is None:
            continue
        sub = tb.iloc[rows]
        o, j = match_boxes(det.iloc[idx], sub, min_iou=min_iou,
                           counted=sub["counted"].to_numpy())
        outcome[idx] = o
        hit = j >= 0
        truth_id[idx[hit]] = sub["truth_id"].to_numpy()[j[hit]]
        found_rows += list(rows[j[hit]])
    det = det.assign(outcome=outcome, truth_id=truth_id)
    counted = tb[tb["counted"]]
    found = tb.loc[found_rows]
    n_true = int((outcome == "true").sum())
    n_false = int((outcome == "false").sum())
    truth_pos, detected, false_frames, correct = _frame_flags(frames, counted, det)
    missed = truth_pos & ~_frames_with(frames, found["frame"])
    all_ids = sorted(int(a) for a in counted["truth_id"].unique())
    found_ids = sorted(int(a) for a in found["truth_id"].unique())
    per_class = {}
    for label, grp in counted.groupby("label", sort=True):
        hit = int(grp.index.isin(found.index).sum())
        per_class[str(label) or "(no class)"] = dict(boxes=len(grp), found=hit,
                                                     recall_pct=_pct(hit, len(grp)))
    linked = (pd.to_numeric(det["anomaly_id"], errors="coerce").dropna().nunique()
              if "anomaly_id" in det else None)
    scores = dict(
        scored_on=list(classes),
        frames=dict(total=len(frames), correct=int(correct.sum()),
                    with_truth=int(truth_pos.sum()), with_detection=int(detected.sum()),
                    missed=int(missed.sum()), with_false_detection=int(false_frames.sum())),
        frame_accuracy_pct=_pct(correct.sum(), len(frames)),
        frame_accuracy_by_ice_pct={},
        anomalies=dict(total=len(all_ids), detected=len(found_ids),
                       recall_pct=_pct(len(found_ids), len(all_ids)), detected_ids=found_ids,
                       missed_ids=sorted(set(all_ids) - set(found_ids))),
        unique_anomalies=dict(found=linked, truth=len(all_ids),
                              excess=None if linked is None else int(linked) - len(all_ids)),
        anomaly_frames=dict(total=len(counted), detected=len(found),
                            recall_pct=_pct(len(found), len(counted))),
        boxes=dict(truth=len(counted), found=len(found), missed=len(counted) - len(found),
                   recall_pct=_pct(len(found), len(counted))),
        detections=dict(total=len(det), true=n_true, false=n_false,
                        dont_care=int((outcome == "dont-care").sum()),
                        precision_pct=_pct(n_true, n_true + n_false)),
        per_class=per_class,
        false_by_cause={},
        false_frames=[int(f) for f in false_frames[false_frames].index],
        missed_frames=[int(f) for f in missed[missed].index],
    )
    return scores, det
