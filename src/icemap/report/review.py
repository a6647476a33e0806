"""The analyst's review: what the report's review controls decide, read back into icemap.

The report lets the analyst accept or reject each anomaly and frame of interest and give it a
class and a note; the page keeps the decisions in the browser and exports them as
``decisions.json`` (format below) and the accepted anomalies as a VIAME CSV.  This module reads
``decisions.json`` back (``icemap report OUT --review decisions.json``), carries the decisions
over to the candidates of this run, and scores each method against them.

``decisions.json``::

    {"format": "icemap-review", "version": 1,
     "run": {"key": ..., "source": ..., "sha256": ...},
     "classes": ["animal", ...],
     "decisions": [{"kind": "anomaly" | "foi", "key": "a:3" | "f:120", "status":
                    "accepted" | "rejected" | null, "class": str | null, "note": str,
                    "time_s": best time, "t0": first time, "t1": last time,
                    "x": m | null, "y": m | null, "frame": best frame, "methods": [...]}]}

Carrying over: a decision applies to the candidate with its key when that candidate is where
the decision was taken (times overlapping within :data:`TIME_SLACK_S`, positions within
:data:`DISTANCE_M` or the anomaly's size); otherwise, as after a re-analysis that renumbered
the anomalies, to the nearest candidate of the same kind that is.  The page's script applies the
same rule to decisions kept in the browser for an earlier run of the same source.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from icemap.errors import InputError
from icemap.io.tables import RunTables, read_json

REVIEW_FORMAT = "icemap-review"
REVIEW_VERSION = 1
STATUSES = ("accepted", "rejected")
TIME_SLACK_S = 1.0  # a re-analysed anomaly's time span may move by this much, s
DISTANCE_M = 1.0    # ... and its position by this much (or its size, if larger), m


def _f(v) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _i(v) -> int | None:
    f = _f(v)
    return None if f is None else int(f)


def run_key(tables: RunTables) -> str:
    """The key a run's decisions are kept under: run.json's ``run_id``, else a hash of its
    source and command."""
    rid = tables.run.get("run_id")
    if rid:
        return str(rid)
    src = tables.source
    text = json.dumps([src.get("sha256"), src.get("path"), tables.run.get("command")])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def candidates(tables: RunTables) -> list[dict[str, Any]]:
    """Every reviewable candidate: the unique anomalies, then the frames of interest."""
    return anomaly_candidates(tables) + foi_candidates(tables)


def anomaly_candidates(tables: RunTables) -> list[dict[str, Any]]:
    """The unique anomalies as review candidates, in the order of ``anomalies.csv``."""
    items: list[dict[str, Any]] = []
    a = tables.anomalies
    for r in a.to_dict("records"):
        aid = int(r["anomaly_id"])
        items.append(dict(
            kind="anomaly", key=f"a:{aid}", id=aid,
            methods=[m for m in str(r.get("methods") or "").split(";") if m and m != "nan"],
            frame=_i(r.get("best_frame")), time_s=_f(r.get("best_time_s")),
            t0=_f(r.get("first_time_s")), t1=_f(r.get("last_time_s")),
            x=_f(r.get("world_x")), y=_f(r.get("world_y")), size_m=_f(r.get("size_m"))))
    return items


def foi_candidates(tables: RunTables) -> list[dict[str, Any]]:
    """The frames of interest as review candidates, in rank order."""
    items: list[dict[str, Any]] = []
    for r in tables.foi.to_dict("records"):
        frame = int(r["frame"])
        reasons = [s for s in str(r.get("reason") or "").split(";") if s and s != "nan"]
        t = _f(r.get("time_s"))
        items.append(dict(
            kind="foi", key=f"f:{frame}", id=frame, rank=_i(r.get("rank")), reasons=reasons,
            methods=[s.split(":", 1)[1] for s in reasons if s.startswith("detection:")],
            frame=frame, time_s=t, t0=t, t1=t, x=_f(r.get("x")), y=_f(r.get("y")),
            size_m=None))
    return items


def load_decisions(path: str | Path) -> dict[str, Any]:
    """Read and check a ``decisions.json`` the report exported."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"review file {path} does not exist: export it from the report's "
                         f"review bar ('decisions (JSON)')")
    doc = read_json(path, name=f"review file {path}", remedy="export it again from the report")
    if not isinstance(doc, Mapping) or doc.get("format") != REVIEW_FORMAT:
        raise InputError(f"review file {path} is not an icemap review export (format "
                         f"{doc.get('format') if isinstance(doc, Mapping) else None!r}, "
                         f"expected {REVIEW_FORMAT!r}): give the decisions JSON, not the CSV")
    rows = doc.get("decisions")
    if not isinstance(rows, list) or not all(isinstance(d, Mapping) for d in rows):
        raise InputError(f"review file {path}: 'decisions' must be a list of objects")
    for i, d in enumerate(rows):
        if d.get("kind") not in ("anomaly", "foi") or not isinstance(d.get("key"), str):
            raise InputError(f"review file {path}: decision {i + 1} needs kind 'anomaly' or "
                             f"'foi' and a key, got {dict(d)!r}")
        if d.get("status") not in (*STATUSES, None):
            raise InputError(f"review file {path}: decision {i + 1} ({d['key']}) has status "
                             f"{d.get('status')!r}: use 'accepted', 'rejected' or null")
    return dict(doc)


def _fits(d: Mapping[str, Any], item: Mapping[str, Any]) -> float | None:
    """How far ``item`` is from where decision ``d`` was taken (None: too far to be it)."""
    dt0, dt1 = _f(d.get("t0", d.get("time_s"))), _f(d.get("t1", d.get("time_s")))
    it0, it1 = item.get("t0"), item.get("t1")
    if None in (dt0, dt1, it0, it1):
        return None
    if it0 > dt1 + TIME_SLACK_S or dt0 > it1 + TIME_SLACK_S:
        return None
    cost = abs((_f(d.get("time_s")) or dt0) - (item.get("time_s") or it0))
    dx, dy, ix, iy = _f(d.get("x")), _f(d.get("y")), item.get("x"), item.get("y")
    if None not in (dx, dy, ix, iy):
        dist = math.hypot(dx - ix, dy - iy)
        if dist > max(DISTANCE_M, item.get("size_m") or 0.0):
            return None
        cost += dist
    return cost


def match_decisions(doc: Mapping[str, Any], items: list[dict[str, Any]]
                    ) -> dict[str, dict[str, Any]]:
    """Decisions by the key of the candidate of this run they apply to (see module doc)."""
    by_key = {it["key"]: it for it in items}
    out: dict[str, dict[str, Any]] = {}
    later = []
    for d in doc.get("decisions", []):
        if d.get("status") is None and not d.get("class") and not d.get("note"):
            continue
        it = by_key.get(d["key"])
        if it is not None and it["kind"] == d["kind"] and _fits(d, it) is not None:
            out.setdefault(it["key"], dict(d))
        else:
            later.append(d)
    pairs = []
    for n, d in enumerate(later):
        for it in items:
            if it["kind"] == d["kind"] and it["key"] not in out:
                c = _fits(d, it)
                if c is not None:
                    pairs.append((c, n, it["key"]))
    used: set[int] = set()
    for _c, n, key in sorted(pairs):
        if n not in used and key not in out:
            out[key] = dict(later[n])
            used.add(n)
    return out


def method_precision(tables: RunTables, matched: Mapping[str, Mapping[str, Any]],
                     methods: list[str]) -> list[dict[str, Any]]:
    """Per method: its anomalies, how many the analyst decided, accepted, rejected, and the
    precision accepted / (accepted + rejected) in %."""
    rows = []
    items = anomaly_candidates(tables)
    for m in methods:
        mine = [it for it in items if m in it["methods"]]
        status = [matched.get(it["key"], {}).get("status") for it in mine]
        acc, rej = status.count("accepted"), status.count("rejected")
        rows.append(dict(method=m, anomalies=len(mine), reviewed=acc + rej, accepted=acc,
                         rejected=rej,
                         precision_pct=round(100 * acc / (acc + rej), 2) if acc + rej else None))
    return rows


def class_counts(matched: Mapping[str, Mapping[str, Any]]) -> list[tuple[str, int]]:
    """Accepted anomalies per class, most frequent first."""
    c = pd.Series([d.get("class") or "(no class)" for k, d in matched.items()
                   if k.startswith("a:") and d.get("status") == "accepted"], dtype=object)
    if not len(c):
        return []
    counts = c.value_counts(sort=False)
    return sorted(((str(k), int(v)) for k, v in counts.items()), key=lambda kv: (-kv[1], kv[0]))


def review_summary(tables: RunTables, doc: Mapping[str, Any], methods: list[str]
                   ) -> dict[str, Any]:
    """What the report shows of a review read back with ``--review``."""
    items = candidates(tables)
    matched = match_decisions(doc, items)
    foi = [matched[it["key"]] for it in items if it["kind"] == "foi" and it["key"] in matched]
    return dict(
        precision=method_precision(tables, matched, methods),
        classes=class_counts(matched),
        decisions=len(doc.get("decisions", [])), applied=len(matched),
        foi_accepted=sum(d.get("status") == "accepted" for d in foi),
        foi_rejected=sum(d.get("status") == "rejected" for d in foi),
        matched=matched,
        same_run=(doc.get("run") or {}).get("key") == run_key(tables),
    )


def anomaly_boxes(tables: RunTables) -> dict[str, list[int]]:
    """Per anomaly of ``anomalies.csv`` (in its order), one box per frame (the union of its
    detections there), for the page's VIAME export of accepted anomalies, as two flat lists:
    ``v`` = ``[frame, x0, y0, x1, y1, frame, ...]`` and ``start``, so that anomaly row ``i``'s
    boxes are ``v[5 * start[i]:5 * start[i + 1]]`` in frame order (compact for 10^5 anomalies).
    """
    ids = pd.to_numeric(tables.anomalies.get("anomaly_id"), errors="coerce")
    n = len(tables.anomalies)
    d = tables.detections
    if not n or not len(d) or "anomaly_id" not in d:
        return dict(start=[0] * (n + 1), v=[])
    aid = pd.to_numeric(d["anomaly_id"], errors="coerce")
    d = d[aid.notna()].assign(_aid=aid[aid.notna()].astype(np.int64))
    g = d.groupby(["_aid", "frame"], sort=True).agg(x0=("x0", "min"), y0=("y0", "min"),
                                                    x1=("x1", "max"), y1=("y1", "max"))
    g = g.reset_index()
    row = pd.Series(np.arange(n), index=ids.to_numpy())
    row = row[~row.index.duplicated()]
    where = row.reindex(g["_aid"].to_numpy()).to_numpy()
    keep = ~np.isnan(where)
    g, where = g[keep], where[keep].astype(np.int64)
    order = np.lexsort((g["frame"].to_numpy(), where))
    v = g[["frame", "x0", "y0", "x1", "y1"]].to_numpy(np.int64)[order]
    start = np.r_[0, np.cumsum(np.bincount(where, minlength=n))]
    return dict(start=start.tolist(), v=v.ravel().tolist())
