"""``report.html``: one offline page over the run (inline CSS and script, no external URL).

Everything a user typed or named (file names, column names, the command line) reaches the page
only through Jinja2 with autoescape on, so ``<script>alert(1)</script>.mp4`` shows as text; the
review script's data is JSON inside ``<script type="application/json">`` with ``<``, ``>`` and
``&`` escaped (Jinja2's ``tojson``), so no string can end that element.  ``evaluation.md`` is
rendered by markdown-it with raw HTML off, so its text is escaped too.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

import jinja2
import numpy as np
import pandas as pd
from markupsafe import Markup

from icemap import __version__
from icemap.report.exports import export_text
from icemap.report.frames import Gallery
from icemap.report.style import (
    GFTT_COLOUR,
    NONICE_LABEL,
    SURF_COLOUR,
    TEXTURE_LABEL,
    method_colour,
    method_label,
)
from icemap.io.tables import RunTables, lonlat


@dataclass
class Figure:
    """One picture in the report: path relative to the report, caption, optional alt text."""

    src: str
    caption: str
    alt: str = ""


@dataclass
class Artifacts:
    """What the build produced for the page to show."""

    maps: list[Figure] = field(default_factory=list)
    overview: Figure | None = None
    truth_map: Figure | None = None
    series: Figure | None = None
    gallery: Gallery = field(default_factory=Gallery)
    exports: dict[str, Path | None] = field(default_factory=dict)
    evaluation: dict[str, Any] | None = None
    evaluation_md: str | None = None
    notes: list[str] = field(default_factory=list)
    review: dict[str, Any] | None = None   # review_summary() of a --review file
    review_doc: dict[str, Any] | None = None  # the file itself, as the page's first state
    rasters: dict[str, Path] = field(default_factory=dict)
    svg_map: dict[str, Any] | None = None
    static_mask: str | None = None
    optics_mask: str | None = None


# ------------------------------------------------------------------ formatting
def _num(value: Any, digits: int = 3) -> str:
    """Compact number: integers as such, floats to ``digits`` significant decimals; '' for NaN."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return f"{int(value):,}".replace(",", "\u2009")
    if isinstance(value, (float, np.floating)):
        f = float(value)
        if not math.isfinite(f):
            return ""
        if f.is_integer() and abs(f) < 1e15:
            return f"{int(f):,}".replace(",", "\u2009")
        if abs(f) >= 100:
            return f"{f:.1f}"
        return f"{f:.{digits}g}" if abs(f) < 1e-3 else f"{f:.{digits}f}".rstrip("0").rstrip(".")
    return str(value)


def _fixed(value: Any, digits: int = 2) -> str:
    """Fixed decimals (coordinates, times): columns line up and no precision is dropped."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        return "" if value is None else str(value)
    return f"{f:.{digits}f}" if math.isfinite(f) else ""


def _duration(seconds: Any) -> str:
    if seconds is None or not np.isfinite(float(seconds)):
        return ""
    s = float(seconds)
    if s < 60:
        return f"{s:.1f} s"
    m, sec = divmod(s, 60)
    h, m = divmod(int(m), 60)
    return f"{h}:{m:02d}:{sec:04.1f}" if h else f"{m}:{sec:04.1f} min"


def _size(n: Any) -> str:
    if not n:
        return ""
    n = float(n)
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return ""


def _href(path: str) -> str:
    return quote(str(path).replace("\\", "/"), safe="/._-~")


def _env() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("icemap.report", "templates"),
        autoescape=True,  # every user string is escaped; nothing here is marked safe
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["num"] = _num
    env.filters["fixed"] = _fixed
    env.filters["duration"] = _duration
    env.filters["href"] = _href
    env.filters["mcolour"] = method_colour
    env.filters["mlabel"] = method_label
    return env


# ------------------------------------------------------------------ page content
def _config_differences(run: Mapping[str, Any]) -> list[dict[str, Any]]:
    from icemap.config import AnalysisConfig

    default = AnalysisConfig().as_dict()
    mine = run.get("config") or {}
    rows = []
    for section, values in mine.items():
        if not isinstance(values, Mapping):
            continue
        for key, value in values.items():
            d = default.get(section, {}).get(key, "(not a setting of this version)")
            if _plain(d) != _plain(value):
                rows.append(dict(key=f"{section}.{key}", default=_show(d), value=_show(value)))
    return rows


def _plain(v):
    return list(v) if isinstance(v, tuple) else v


def _show(v) -> str:
    if v is None:
        return "unset"
    if isinstance(v, (list, tuple)):
        return ", ".join(map(str, v))
    return str(v)


def _summary(tables: RunTables) -> dict[str, list[tuple[str, str]]]:
    run = tables.run
    inputs = run.get("inputs") or {}
    src = inputs.get("source") or {}
    nav = inputs.get("nav") or {}
    mask = inputs.get("mask") or {}
    fr = run.get("frames") or {}
    timing = run.get("timings") or {}
    coords = tables.coordinates
    f = tables.frames
    source_rows = [("video / images", str(src.get("path", ""))),
                   ("kind", str(src.get("kind", "")))]
    if src.get("width"):
        source_rows.append(("frame size", f"{src.get('width')} × {src.get('height')} px"))
    if src.get("fps"):
        source_rows.append(("frame rate", f"{_num(src.get('fps'))} frames/s"))
    if src.get("frame_count"):
        dur = ""
        if src.get("fps"):
            dur = f" ({_duration(src['frame_count'] / src['fps'])})"
        source_rows.append(("frames in source", f"{_num(src.get('frame_count'))}{dur}"))
    if src.get("size_bytes"):
        source_rows.append(("file size", _size(src.get("size_bytes"))))
    if src.get("sha256"):
        source_rows.append(("sha256", str(src["sha256"])[:16] + "…"))
    nav_rows = []
    if nav:
        used, dropped = _num(nav.get("rows")), _num(nav.get("dropped_rows", 0))
        nav_rows = [("navigation", str(nav.get("path", ""))),
                    ("nav rows", f"{used} used, {dropped} dropped")]
    if mask:
        nav_rows.append(("mask", f"{mask.get('path', '')} ({_num(mask.get('valid_px'))} valid px)"))
    if coords:
        desc = str(coords.get("frame", ""))
        if coords.get("crs"):
            desc += f", CRS {coords['crs']}"
        o = coords.get("origin") or {}
        if o.get("lat") is not None:
            desc += f", origin {_fixed(o.get('lat'), 6)}°, {_fixed(o.get('lon'), 6)}°"
        nav_rows.append(("coordinates", desc))
    t = f["time_s"].to_numpy(float) if len(f) else np.array([])
    frame_rows = [
        ("analysed", _num(fr.get("analysed", n_analysed(f)))),
        ("skipped (unreadable)", _num(fr.get("skipped", 0))),
    ]
    if fr.get("in_source") is not None:
        frame_rows.insert(0, ("in source", _num(fr.get("in_source"))))
    if fr.get("selected") is not None:
        frame_rows.insert(1, ("selected (--stride/--start/--end)", _num(fr.get("selected"))))
    skipped = fr.get("skipped_frames") or []
    if skipped:
        nums = [str(s.get("frame", s)) if isinstance(s, Mapping) else str(s) for s in skipped]
        shown = ", ".join(nums[:20]) + (" …" if len(nums) > 20 else "")
        frame_rows.append(("skipped frames", shown))
    if nav and fr.get("without_position") is not None:
        frame_rows.append(("without position", _num(fr.get("without_position"))))
    if len(t):
        t0, t1 = np.nanmin(t), np.nanmax(t)
        frame_rows.append(("time analysed", f"{_num(t0)} – {_num(t1)} s ({_duration(t1 - t0)})"))
    run_rows = [("icemap", str(run.get("icemap_version", ""))),
                ("command", str(run.get("command", "")))]
    if timing.get("wall_s") is not None:
        run_rows.append(("wall time", _duration(timing.get("wall_s"))))
    if timing.get("frames_per_s"):
        run_rows.append(("speed", f"{_num(timing.get('frames_per_s'))} frames/s"))
    if timing.get("compile_s"):
        # the first run after installing; not part of the speed above
        run_rows.append(("compiling the kernels (first run)",
                         _duration(timing.get("compile_s"))))
    if timing.get("workers"):
        run_rows.append(("workers", f"{timing.get('workers')} ({timing.get('engine', 'local')})"))
    time_info = run.get("time") or {}
    if time_info.get("video_start_utc"):
        run_rows.append(("video start (UTC)", str(time_info["video_start_utc"])))
    if time_info.get("nav_offset_s"):
        run_rows.append(("nav offset", f"{_num(time_info['nav_offset_s'])} s"))
    return {"Source": source_rows, "Navigation": nav_rows, "Frames": frame_rows,
            "Run": run_rows}


def _counts(tables: RunTables, methods: list[str]) -> list[dict[str, Any]]:
    d, a = tables.detections, tables.anomalies
    rows = []
    for m in methods:
        dm = d[d["method"] == m]
        n_an = int(a["methods"].fillna("").map(lambda s, m=m: m in s.split(";")).sum()) \
            if "methods" in a and len(a) else 0
        rows.append(dict(method=m, detections=len(dm), frames=int(dm["frame"].nunique()),
                         anomalies=n_an))
    return rows


def _rounded(values: np.ndarray, digits: int) -> list:
    """A float column for the page's JSON: rounded, ``None`` for NaN/inf (JSON has neither)."""
    v = np.round(np.asarray(values, float), digits)
    return [None if not math.isfinite(x) else (int(x) if x.is_integer() else x)
            for x in v.tolist()]


def anomaly_columns(tables: RunTables, gallery: Gallery, methods: list[str]
                    ) -> dict[str, Any]:
    """Every unique anomaly as compact columns for the page's script, which draws the tiles
    and the table a page at a time (a long dive has 10^5 anomalies: as HTML elements they would
    make the page too slow to open).

    ``m`` is a bit mask over ``methods`` (bit i: ``methods[i]`` found it); times, positions and
    sizes are rounded to what the table shows (10 ms, 1 cm; lat/lon 1e-6 degrees, 11 cm), finer
    than the review's carry-over needs (1 s, 1 m); ``pics`` holds the thumbnail and chip of each
    anomaly that has them, by id.
    """
    a = tables.anomalies
    n = len(a)

    def col(name):
        return pd.to_numeric(a[name], errors="coerce").to_numpy(float) if name in a \
            else np.full(n, np.nan)

    bit = {m: 1 << i for i, m in enumerate(methods)}
    found = a["methods"].fillna("").astype(str) if "methods" in a else pd.Series([""] * n)
    masks = [sum(bit.get(m, 0) for m in set(s.split(";"))) for s in found]
    ll = lonlat(tables, a) if n else None
    static = a["static"].fillna(False).astype(bool).to_numpy() if "static" in a \
        else np.zeros(n, bool)
    ids = a["anomaly_id"].astype(np.int64).tolist() if n else []
    out = dict(
        id=ids, m=masks,
        frame=_rounded(col("best_frame"), 0), time_s=_rounded(col("best_time_s"), 2),
        t0=_rounded(col("first_time_s"), 2), t1=_rounded(col("last_time_s"), 2),
        first=_rounded(col("first_frame"), 0), last=_rounded(col("last_frame"), 0),
        n=_rounded(col("n_detections"), 0),
        x=_rounded(col("world_x"), 2), y=_rounded(col("world_y"), 2),
        size_m=_rounded(col("size_m"), 2), static=[int(v) for v in static],
        pics={str(i): [gallery.anomaly_thumbs.get(i), gallery.anomaly_chips.get(i)]
              for i in ids if i in gallery.anomaly_chips or i in gallery.anomaly_thumbs})
    if ll is not None:
        out.update(lon=_rounded(ll[0], 6), lat=_rounded(ll[1], 6))
    return out


def _gallery_rows(tables: RunTables, gallery: Gallery) -> list[dict[str, Any]]:
    foi = tables.foi
    d = tables.detections
    f = tables.frames.set_index("frame")
    f = f[~f.index.duplicated()]
    rows = []
    for r in foi.to_dict("records"):
        frame = int(r["frame"])
        imgs = gallery.frames.get(frame)
        if imgs is None:
            continue
        dets = d[d["frame"] == frame]
        by_method = []
        for m in tables.methods:
            dm = dets[dets["method"] == m]
            if len(dm):
                ids = sorted({int(v) for v in pd.to_numeric(dm.get("anomaly_id"),
                                                              errors="coerce").dropna()}) \
                    if "anomaly_id" in dm else []
                by_method.append(dict(method=m, n=len(dm), ids=ids))
        fr = f.loc[frame] if frame in f.index else pd.Series(dtype=float)

        def get(col, r=r, fr=fr):
            v = r.get(col)
            if v is None or (isinstance(v, float) and not math.isfinite(v)):
                v = fr.get(col)
            return v

        rows.append(dict(
            rank=int(r["rank"]), frame=frame, time_s=r.get("time_s"), score=r.get("score"),
            reasons=[s for s in str(r.get("reason") or "").split(";") if s and s != "nan"],
            texture_pct=get("texture_pct"), nonice_pct=get("nonice_pct"),
            x=get("x"), y=get("y"), lat=get("lat"), lon=get("lon"), utc=fr.get("utc"),
            detections=by_method, images=imgs))
    return rows


def evaluation_html(md_text: str, *, drop: tuple[str, ...] = ()) -> Markup:
    """``evaluation.md`` as HTML: its tables (the paper's figures beside icemap's) and notes.

    The page's own heading is dropped, and any ``## `` section whose heading is in ``drop``
    (the report draws those itself).  Raw HTML in the Markdown is escaped, never passed on.
    """
    from markdown_it import MarkdownIt

    keep, skipping = [], False
    for line in md_text.splitlines():
        if line.startswith("# "):
            continue
        if line.startswith("## "):
            skipping = line.strip() in drop
        if not skipping:
            keep.append(line)
    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    html = md.render("\n".join(keep))
    html = html.replace("<h2>", "<h3>").replace("</h2>", "</h3>")
    html = html.replace("<table>", '<div class="scroll"><table class="data eval">')
    html = html.replace("</table>", "</table></div>")
    return Markup(html)  # noqa: S704 - markdown-it escaped every character of the source


def _match_rows(evaluation: Mapping[str, Any] | None, gallery: Gallery, methods: list[str],
                anomaly_ids: set[int]) -> dict[str, Any]:
    """evaluation.json's matches as one row per truth anomaly, one cell per method."""
    rows: dict[int, dict[str, Any]] = {}
    found = list(methods)
    for r in (evaluation or {}).get("matches") or []:
        row = rows.setdefault(int(r["truth_id"]), dict(
            truth_id=int(r["truth_id"]), kind=r.get("kind"), color_class=r.get("color_class"),
            cells={}, chip=None))
        m = r.get("method")
        if m is None:
            continue
        if m not in found:
            found.append(m)
        aid = r.get("anomaly_id")
        row["cells"].setdefault(m, []).append(dict(
            id=aid, linked=aid in anomaly_ids, first_frame=r.get("first_frame"),
            first_time_s=r.get("first_time_s"), frames=r.get("frames")))
    for row in rows.values():
        for m in found:  # the chip of the first method (primary first) that found it
            for c in row["cells"].get(m, []):
                if row["chip"] is None and c["id"] is not None:
                    row["chip"] = gallery.anomaly_chips.get(c["id"])
    used = [m for m in found if any(m in r["cells"] for r in rows.values())]
    return dict(methods=used, rows=[rows[k] for k in sorted(rows)])


def _anomaly_ids(tables: RunTables) -> set[int]:
    ids = pd.to_numeric(tables.anomalies.get("anomaly_id", pd.Series(dtype=float)),
                        errors="coerce")
    return set(ids.dropna().astype(int).tolist())


def _primary_count(tables: RunTables, primary: str | None) -> int | None:
    """Unique anomalies of the primary method (anomalies are linked per method), or None when
    the table does not say whose they are."""
    an = tables.anomalies
    if primary is None or "method" not in an:
        return None
    return int((an["method"] == primary).sum())


def _mask_share(tables: RunTables, key: str) -> float | None:
    """Share of the frame a mask of the run's model left out, %, as run.json records it
    (``static_mask_pct``, ``optics_mask_pct``)."""
    model = (tables.run.get("adaptive_model") or {}).get("model") or {}
    share = model.get(key)
    return None if share is None else float(share)


def n_analysed(frames: pd.DataFrame) -> int:
    """Rows of frames.csv that were analysed: a live run also writes a row (``skipped`` True)
    for each frame it received but had no time to analyse."""
    if "skipped" not in frames or not len(frames):
        return len(frames)
    skipped = frames["skipped"].map(lambda v: str(v).strip().lower() in ("true", "1"))
    return int((~skipped).sum())


def primary_first(methods: Sequence[str], primary: str | None) -> list[str]:
    """``methods`` with the run's primary method (``pipeline.primary``) first."""
    methods = list(methods)
    if primary in methods:
        methods.remove(primary)
        methods.insert(0, primary)
    return methods


def review_data(tables: RunTables, gallery: Gallery, *, methods: list[str],
                doc: Mapping[str, Any] | None = None,
                matched: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """What the page's script needs: the run's key, classes, the anomalies as columns
    (:func:`anomaly_columns`), the frames of interest as candidates.  The anomalies' boxes,
    which only the export of accepted anomalies needs, are in :data:`BOXES_SCRIPT`
    (:func:`boxes_script`), which the page loads when that export is asked for: a long dive's
    boxes are 10^6 numbers that every opening of the page would otherwise parse."""
    from icemap.report.exports import _frame_names
    from icemap.report.review import foi_candidates, run_key

    src = tables.source
    classes = list(((tables.run.get("config") or {}).get("report") or {}).get("review_classes")
                   or _default_classes())
    size = tables.frame_size
    found = {m for s in tables.anomalies.get("methods", pd.Series(dtype=object)).dropna()
             for m in str(s).split(";") if m and m != "nan"}
    methods = list(methods) + sorted(found - set(methods))  # every bit of the mask named
    imported = None
    if doc is not None and matched is not None:
        imported = {k: {f: d.get(f) for f in ("status", "class", "note")}
                    for k, d in matched.items()}
    return dict(
        format="icemap-review", version=1,
        run=dict(key=run_key(tables), source=str(src.get("path") or ""),
                 sha256=str(src.get("sha256") or ""), out=tables.out_dir.name),
        classes=classes, methods=methods,
        colours={m: method_colour(m) for m in methods},
        video=Path(str(src.get("path") or "")).name,
        frame_names={str(k): v for k, v in _frame_names(tables).items()},
        fps=tables.fps, width=size[0] if size else None, height=size[1] if size else None,
        has_positions=tables.has_positions, geographic=tables.geographic,
        gallery=sorted(gallery.frames),
        anomalies=anomaly_columns(tables, gallery, methods), boxes_src=BOXES_SCRIPT,
        foi=foi_candidates(tables), imported=imported,
    )


#: The anomalies' boxes for the page's VIAME export, relative to report.html.
BOXES_SCRIPT = "assets/review_boxes.js"


def boxes_script(tables: RunTables) -> str:
    """The text of :data:`BOXES_SCRIPT`: :func:`icemap.report.review.anomaly_boxes` as a
    script that sets ``window.icemapReviewBoxes`` (a script, not JSON: a page opened from disk
    may load a script beside it, but not read a file)."""
    from icemap.report.review import anomaly_boxes

    return ("window.icemapReviewBoxes = " + json.dumps(anomaly_boxes(tables),
                                                       separators=(",", ":")) + ";\n")


def _default_classes() -> tuple[str, ...]:
    from icemap.config import ReportParams

    return ReportParams().review_classes


def render_report(tables: RunTables, art: Artifacts) -> str:
    """The text of report.html."""
    src_name = Path(str(tables.source.get("path") or tables.out_dir.name)).name
    gallery = art.gallery
    primary = tables.primary or ((tables.run.get("config") or {}).get("pipeline")
                                 or {}).get("primary")
    methods = primary_first(tables.methods, primary)
    evaluation_body = None
    if art.evaluation_md:
        from icemap.evaluate.report import MATCHES_HEADING

        text = (tables.out_dir / art.evaluation_md).read_text(encoding="utf-8")
        drop = (MATCHES_HEADING,) if (art.evaluation or {}).get("matches") else ()
        evaluation_body = evaluation_html(text, drop=drop)
    review = art.review
    context = dict(
        title=src_name,
        out_name=tables.out_dir.name,
        version=__version__,
        built=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        summary=_summary(tables),
        differences=_config_differences(tables.run),
        counts=_counts(tables, methods),
        n_frames=n_analysed(tables.frames),
        n_frames_skipped=len(tables.frames) - n_analysed(tables.frames),
        n_anomalies=len(tables.anomalies),
        n_primary_anomalies=_primary_count(tables, primary),
        static_masked=_mask_share(tables, "static_mask_pct"),
        optics_masked=_mask_share(tables, "optics_mask_pct"),
        n_foi=len(tables.foi),
        methods=methods, primary=primary if primary in methods else None,
        has_positions=tables.has_positions,
        geographic=tables.geographic,
        overview=art.overview, maps=art.maps, truth_map=art.truth_map, series=art.series,
        gallery=_gallery_rows(tables, gallery), gallery_problem=gallery.problem,
        anomalies=len(tables.anomalies) > 0,
        exports=[dict(name=k, exists=v is not None, text=export_text(k))
                 for k, v in art.exports.items()],
        evaluation=art.evaluation is not None or evaluation_body is not None,
        evaluation_body=evaluation_body,
        evaluation_md=art.evaluation_md,
        matches=_match_rows(art.evaluation, gallery, methods, _anomaly_ids(tables)),
        review=review,
        review_json=review_data(tables, gallery, methods=methods, doc=art.review_doc,
                                matched=(review or {}).get("matched")),
        rasters=[dict(name=k, path=f"maps/{v.name}") for k, v in art.rasters.items()],
        svg=art.svg_map, static_mask=art.static_mask, optics_mask=art.optics_mask,
        notes=art.notes,
        cover_radius=((tables.run.get("config") or {}).get("texture") or {}).get("radius_px", 20),
        texture_label=TEXTURE_LABEL, nonice_label=NONICE_LABEL,
        gftt_colour=GFTT_COLOUR, surf_colour=SURF_COLOUR,
        tables_present=[n for n in ("frames.csv", "frames.parquet", "detections.csv",
                                    "detections.parquet", "anomalies.csv", "anomalies.parquet",
                                    "frames_of_interest.csv", "frames_of_interest.parquet",
                                    "run.json", "evaluation.json", "evaluation.md")
                        if (tables.out_dir / n).exists()],
    )
    return _env().get_template("report.html").render(**context)


def load_evaluation(out_dir: Path) -> tuple[dict[str, Any] | None, str | None]:
    """``evaluation.json`` (parsed) and ``evaluation.md`` (name) when ``icemap evaluate`` ran."""
    data = None
    p = out_dir / "evaluation.json"
    if p.is_file():
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError):
            data = {"note": f"{p.name} could not be read as JSON"}
    md = "evaluation.md" if (out_dir / "evaluation.md").is_file() else None
    return data, md


def figure_list(items: Sequence[tuple[str, str]]) -> list[Figure]:
    return [Figure(src=s, caption=c) for s, c in items]
