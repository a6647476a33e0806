"""Every column of the four tables ``icemap analyze`` writes, declared once.

The pipeline orders and selects its output columns with :func:`output_columns`, the readers
take the text columns from here, and ``docs/outputs.md`` shows :func:`table_markdown` of each
table (a test keeps the page equal to this module; regenerate with
``icemap config --outputs-markdown``). The columns an anomaly method adds are declared with the
method, in :mod:`icemap.methods`; the per-method count ``n_<method>_anomalies`` is named by
:func:`count_column`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

__all__ = ["Column", "TABLES", "chunk_columns", "count_column", "output_columns", "table_columns",
           "table_markdown", "text_columns"]

#: The tables, in the order the docs list them.
TABLES = ("frames", "detections", "anomalies", "frames_of_interest")

ALWAYS = "always"
WITH_NAV = "with navigation"
GEOGRAPHIC = "when the navigation is geographic or in a declared CRS"


@dataclass(frozen=True)
class Column:
    """One column of an output table.

    ``type`` is ``int``, ``float``, ``text`` or ``bool``; ``unit`` is empty for counts, ids and
    text; ``present`` says when the column is written (``"always"`` or a condition); ``stage``
    is ``"frame"`` for what the analysis of a frame alone gives (the chunk workers write
    these) and ``"run"`` for what the merged run adds (positions, anomaly ids, times).
    """

    name: str
    type: str
    unit: str
    description: str
    present: str = ALWAYS
    stage: str = "frame"

    def __post_init__(self):
        if self.type not in ("int", "float", "text", "bool"):
            raise ValueError(f"column {self.name}: type must be int, float, text or bool, "
                             f"got {self.type!r}")
        if self.stage not in ("frame", "run"):
            raise ValueError(f"column {self.name}: stage must be 'frame' or 'run', "
                             f"got {self.stage!r}")


def count_column(method: str) -> str:
    """The ``frames.csv`` column counting ``method``'s detections in a frame.

    >>> count_column("hue-peaks")
    'n_hue_peaks_anomalies'
    """
    return f"n_{method.replace('-', '_')}_anomalies"


# --------------------------------------------------------------------------- the tables
# Each table is a list of sections; the marker entries "<method frame columns>", "<counts>"
# and "<method detection columns>" stand for the columns the methods bring (see
# :func:`table_columns`).
_FRAMES = (
    Column("frame", "int", "", "index of the frame in the source, from 0 in presentation order"),
    Column("time_s", "float", "s", "time since the start of the video (or from `--times` / "
                                   "`--fps` for image folders)"),
    Column("file", "text", "", "the image's file name (frames follow the natural order of "
                               "the names)", "image folders", "run"),
    Column("skipped", "bool", "", "`True` for a frame `icemap live` received but did not "
                                  "analyse, having fallen behind (its scores are empty); "
                                  "`False` for an analysed one", "runs of `icemap live`", "run"),
    Column("model_id", "text", "", "the `adaptive` background model that scored the frame "
                                   "(`icemap live` fits it on the stream's first seconds and "
                                   "refits it as the dive goes); empty before the first fit",
           "runs of `icemap live` with `adaptive`", "run"),
    Column("texture_px", "int", "px", "point-cover pixels (paper III.A)"),
    Column("texture_pct", "float", "%", "point cover, share of the valid image area"),
    Column("texture_spread", "float", "px/point",
           "`texture_px / n_surf` (empty when no SURF point)"),
    Column("n_gftt", "int", "", "GFTT corners found (after dropping those touching masked "
                                "pixels)"),
    Column("n_surf", "int", "", "SURF keypoints found (after dropping those touching masked "
                                "pixels)"),
    Column("nonice_pct", "float", "%", "non-ice (non-blue, chromatic) pixels, share of the valid "
                                       "area (paper III.C)"),
    "<method frame columns>",
    "<counts>",
    Column("x", "float", "m", "vehicle easting in the run's local metric frame", WITH_NAV, "run"),
    Column("y", "float", "m", "vehicle northing in the run's local metric frame", WITH_NAV, "run"),
    Column("range_m", "float", "m", "range from the camera to the ice",
           "with navigation that has a range (or `camera.default_range_m`)", "run"),
    Column("heading_deg", "float", "deg", "heading, clockwise from north",
           "with navigation that has a heading", "run"),
    Column("footprint_w_m", "float", "m", "width of the camera footprint on the ice",
           "upward camera with a range", "run"),
    Column("footprint_h_m", "float", "m", "height of the camera footprint on the ice",
           "upward camera with a range", "run"),
    Column("lat", "float", "deg", "WGS84 latitude of the vehicle", GEOGRAPHIC, "run"),
    Column("lon", "float", "deg", "WGS84 longitude of the vehicle", GEOGRAPHIC, "run"),
    Column("utc", "text", "", "ISO 8601 time of the frame", "when absolute time is known", "run"),
)

_DETECTIONS = (
    Column("frame", "int", "", "frame of the detection"),
    Column("time_s", "float", "s", "time of the frame"),
    Column("method", "text", "", "method that found it (see the methods below)"),
    Column("x0", "int", "px", "left edge of the box (the box is half-open "
                              "`[x0, x1) x [y0, y1)`)"),
    Column("y0", "int", "px", "top edge of the box"),
    Column("x1", "int", "px", "right edge of the box (exclusive)"),
    Column("y1", "int", "px", "bottom edge of the box (exclusive)"),
    Column("cx", "float", "px", "centre (points: cluster mean; hue: component centroid), x"),
    Column("cy", "float", "px", "centre, y"),
    Column("area_px", "int", "px", "box area (points) or component area (hue)"),
    Column("score", "float", "", "strength in 0..1 (points: share of the cluster's points "
                                 "inside its box; hue: share of the component's pixels that "
                                 "are themselves of anomalous hue before morphology)"),
    Column("anomaly_id", "int", "", "the unique anomaly this detection belongs to "
                                    "(`anomalies.csv`)", ALWAYS, "run"),
    Column("world_x", "float", "m", "detection centre on the ice, local metric frame; the "
                                    "vehicle's position where it cannot be placed (no heading "
                                    "or no range)", WITH_NAV, "run"),
    Column("world_y", "float", "m", "detection centre on the ice, local metric frame (as "
                                    "`world_x`)", WITH_NAV, "run"),
    Column("lat", "float", "deg", "WGS84 latitude of the detection centre", GEOGRAPHIC, "run"),
    Column("lon", "float", "deg", "WGS84 longitude of the detection centre", GEOGRAPHIC, "run"),
    "<method detection columns>",
    Column("mean_l", "float", "", "mean colour of the box as decoded, CIELAB lightness 0..100 "
                                  "(what a revisit compares)"),
    Column("mean_a", "float", "", "mean colour of the box, CIELAB a"),
    Column("mean_b", "float", "", "mean colour of the box, CIELAB b"),
)

_ANOMALIES = tuple(replace(c, stage="run") for c in (
    Column("anomaly_id", "int", "", "1, 2, ...: the primary method's anomalies first, then each "
                                    "other method's (in `pipeline.methods` order), each in "
                                    "order of first appearance"),
    Column("method", "text", "", "the method whose detections these are"),
    Column("n_detections", "int", "", "detections linked into it"),
    Column("n_frames", "int", "", "distinct frames it was detected in"),
    Column("first_frame", "int", "", "first frame it was detected in"),
    Column("last_frame", "int", "", "last frame it was detected in"),
    Column("best_frame", "int", "", "frame of its highest-scoring (then largest) detection"),
    Column("first_time_s", "float", "s", "time of `first_frame`"),
    Column("last_time_s", "float", "s", "time of `last_frame`"),
    Column("best_time_s", "float", "s", "time of `best_frame`"),
    Column("best_x0", "int", "px", "the best detection's box, left"),
    Column("best_y0", "int", "px", "the best detection's box, top"),
    Column("best_x1", "int", "px", "the best detection's box, right (exclusive)"),
    Column("best_y1", "int", "px", "the best detection's box, bottom (exclusive)"),
    Column("best_score", "float", "", "the best detection's score"),
    Column("static", "bool", "", "`True` when it sits at the same pixels through most of the "
                                 "run and is in view and fixed (burned-in text, vehicle part): "
                                 "the vehicle moved while it held its place, or it touches the "
                                 "frame's edge, or it is a line of text"),
    Column("world_x", "float", "m", "mean world position of its detections",
           "with navigation that has a heading"),
    Column("world_y", "float", "m", "mean world position of its detections",
           "with navigation that has a heading"),
    Column("size_m", "float", "m", "largest extent of its detections on the ice",
           "with navigation that has a heading"),
    Column("lat", "float", "deg", "WGS84 latitude of `world_x`, `world_y`", GEOGRAPHIC),
    Column("lon", "float", "deg", "WGS84 longitude of `world_x`, `world_y`", GEOGRAPHIC),
))

_FRAMES_OF_INTEREST = tuple(replace(c, stage="run") for c in (
    Column("rank", "int", "", "1 = most worth a look"),
    Column("frame", "int", "", "the frame"),
    Column("time_s", "float", "s", "its time"),
    Column("score", "float", "", "the strongest reason's strength plus 0.1 per further reason"),
    Column("reason", "text", "", "`;`-separated: `texture-peak`, `colour-peak`, `transition`, "
                                 "`detection:<primary method>`"),
    Column("n_detections", "int", "", "the primary method's detections in the frame"),
    Column("anomaly_ids", "text", "", "the anomalies it is the chosen frame of, `;`-separated"),
    Column("texture_pct", "float", "%", "the frame's `texture_pct`"),
    Column("nonice_pct", "float", "%", "the frame's `nonice_pct`"),
    Column("colour_novelty_pct", "float", "%", "the frame's `colour_novelty_pct`",
           "when the frames have it"),
    Column("scene_kind", "int", "", "the frame's `scene_kind`", "when the frames have it"),
    Column("x", "float", "m", "vehicle position", WITH_NAV),
    Column("y", "float", "m", "vehicle position", WITH_NAV),
    Column("lat", "float", "deg", "WGS84 latitude", GEOGRAPHIC),
    Column("lon", "float", "deg", "WGS84 longitude", GEOGRAPHIC),
))

_LAYOUT = {"frames": _FRAMES, "detections": _DETECTIONS, "anomalies": _ANOMALIES,
           "frames_of_interest": _FRAMES_OF_INTEREST}


def table_columns(table: str, methods: Sequence[str] | None = None) -> list[Column]:
    """The columns of ``table`` in the order they are written.

    ``methods``: the methods that ran (default: every registered one). A frame gets each
    method's frame columns and its count ``n_<method>_anomalies`` in this order;
    ``detections.csv`` carries the detection columns of every registered method (empty for
    the methods that did not run), so the tables of one icemap version always share a layout.
    """
    from icemap.methods import METHODS, get_method  # methods.py imports Column from here

    if table not in _LAYOUT:
        raise ValueError(f"table must be one of {', '.join(TABLES)}, got {table!r}")
    ran = [get_method(m) for m in methods] if methods is not None else list(METHODS.values())
    columns: list[Column] = []
    for entry in _LAYOUT[table]:
        if entry == "<method frame columns>":
            columns += [c for m in ran for c in m.frame_columns]
        elif entry == "<counts>":
            columns += [Column(count_column(m.name), "int", "", f"detections of `{m.name}`",
                               f"when `{m.name}` runs") for m in ran]
        elif entry == "<method detection columns>":
            columns += _unique(c for m in METHODS.values() for c in m.detection_columns)
        else:
            columns.append(entry)
    return columns


def _unique(columns: Iterable[Column]) -> list[Column]:
    seen: dict[str, Column] = {}
    for c in columns:
        seen.setdefault(c.name, c)
    return list(seen.values())


def output_columns(table: str, present: Iterable[str], methods: Sequence[str] | None = None
                   ) -> list[str]:
    """The names of ``table``'s columns among ``present``, in the written order."""
    have = set(present)
    return [c.name for c in table_columns(table, methods) if c.name in have]


def chunk_columns(table: str, methods: Sequence[str]) -> list[str]:
    """The columns a chunk worker writes for ``table`` (``frames`` or ``detections``) even when
    its chunk has no row: those of stage ``frame`` that are always present."""
    return [c.name for c in table_columns(table, methods)
            if c.stage == "frame" and c.present == ALWAYS]


def text_columns() -> dict[str, type]:
    """``{column: str}`` for every text column of any table (for ``pandas.read_csv``)."""
    return {c.name: str for t in TABLES for c in table_columns(t) if c.type == "text"}


def table_markdown(table: str) -> str:
    """The column table of ``table`` in ``docs/outputs.md`` (a test keeps the two equal)."""
    from icemap.methods import METHODS

    lines = ["| column | type | unit | meaning | present |", "|---|---|---|---|---|"]
    columns = table_columns(table)
    owner = {c.name: [m.name for m in METHODS.values()
                      if c in m.detection_columns or c in m.frame_columns] for c in columns}
    for c in columns:
        present = c.present
        if owner[c.name]:
            present = "methods " if len(owner[c.name]) > 1 else "method "
            present += ", ".join(f"`{m}`" for m in owner[c.name])
            present += " (empty for the others)" if table == "detections" else " ran"
        lines.append(f"| `{c.name}` | {c.type} | {c.unit} | {c.description} | {present} |")
    return "\n".join(lines) + "\n"
