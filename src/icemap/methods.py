"""The anomaly detection methods, one entry each: the single list everything else reads.

The configuration's choices (``pipeline.methods``), the per-frame analysis, the output
columns (:mod:`icemap.schema`), the evaluation (what each method is scored on) and the
report's colours and labels all come from :data:`METHODS`. Adding a method is one module with
its function (``fn(ctx: FrameContext) -> tuple[Detection, ...]``, see
:class:`icemap.core.frame.FrameContext`) and one entry below; docs/architecture.md shows how.

A method whose entry declares ``frame_columns`` returns an object with a ``detections``
attribute and one attribute per frame column instead of a bare tuple of detections. A method
that scores frames against a model of the whole run (``run_model``) is handed that model by the
pipeline, which fits it in a first pass (:mod:`icemap.pipeline.background`), ships it to the
workers and reuses it on ``--resume``; the pipeline asks the entry, never the method's name.

This module sits beside :mod:`icemap.config` at the bottom of the layers: it imports no
algorithm (each ``function`` is imported on first use), so the configuration can validate
method names without loading OpenCV or numba.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from icemap.errors import ConfigError
from icemap.schema import Column

__all__ = ["AnomalyMethod", "METHODS", "default_methods", "get_method", "hue_methods",
           "kernel_modules", "list_methods", "methods_markdown", "model_methods", "primary_default"]


@dataclass(frozen=True)
class AnomalyMethod:
    """One anomaly detection method.

    Attributes
    ----------
    name : str
        Its name in ``pipeline.methods``, ``detections.csv`` and the report.
    source : str
        The paper section it implements, or ``"icemap"`` for icemap's own methods.
    label : str
        Legend text of the report and maps.
    colour : str
        ``"#RRGGBB"`` of its boxes, ticks and swatches, the same everywhere.
    scored_on : {"all", "non-blue"}
        Which ground-truth anomalies the evaluation counts for it: colour methods cannot see
        colourless anomalies, so they are scored on the non-blue ones only.
    target : str
        ``"module:function"`` computing its detections from a ``FrameContext``.
    default : bool
        Whether it runs when the configuration does not list ``pipeline.methods``.
    detection_columns, frame_columns : tuple of Column
        The columns it adds to ``detections.csv`` (its ``Detection.extra`` keys) and to
        ``frames.csv``.
    section : str or None
        The :class:`~icemap.config.AnalysisConfig` section holding its parameters.
    family : str
        Methods of one family share their parameters and kernels (``"hue"``: the two hue
        methods; fusion chooses one of them).
    primary : bool
        Whether it is the primary method by default (``pipeline.primary``); one entry at most.
    run_model : bool
        Whether it scores each frame against a model of the run's own background, fitted by the
        pipeline before the chunks (``model=`` of :func:`~icemap.core.frame.analyze_frame`);
        such a method is also a choice of ``pipeline.auto_mask`` (the run's static mask applied
        to it alone).
    colour_series : str or None
        The frame column that is the colour series of its frames of interest when it is the
        primary method (else ``nonice_pct``).
    warm_up : str or None
        ``"module:function"`` compiling (or loading) its numba kernels, called with a small
        sample frame and ``full=`` (False: only what every frame of a chunk runs, cheaply) by
        ``icemap warm-up`` and each worker's start.
    kernels : tuple of str
        The modules (or packages) of its numba kernels: their sources are part of the
        warm-up's stamp.
    """

    name: str
    source: str
    label: str
    colour: str
    scored_on: str
    target: str
    default: bool = False
    detection_columns: tuple[Column, ...] = ()
    frame_columns: tuple[Column, ...] = ()
    section: str | None = None
    family: str = ""
    primary: bool = False
    run_model: bool = False
    colour_series: str | None = None
    warm_up: str | None = None
    kernels: tuple[str, ...] = ()

    def __post_init__(self):
        if self.scored_on not in ("all", "non-blue"):
            raise ValueError(f"method {self.name}: scored_on must be 'all' or 'non-blue', "
                             f"got {self.scored_on!r}")

    @property
    def function(self) -> Callable[[Any], Any]:
        """The function computing the detections (imported on first use)."""
        return _resolve(self.target)

    @property
    def warm_up_function(self) -> Callable[..., None] | None:
        """The function compiling its kernels (``warm_up``, imported on first use), or None."""
        return None if self.warm_up is None else _resolve(self.warm_up)

    @property
    def paper(self) -> bool:
        """Whether it is one of the paper's methods (not one of icemap's own)."""
        return self.source != "icemap"


@functools.lru_cache(maxsize=None)
def _resolve(target: str) -> Callable[[Any], Any]:
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


_MEAN_HUE = Column("mean_hue", "float", "OpenCV hue 0..179",
                   "circular mean hue of the component's own anomalous pixels")
_N_BOX_POINTS = Column("n_box_points", "int", "", "keypoints inside the box")
_CLUSTER_SIZE = Column("cluster_size", "int", "", "keypoints of the k-means cluster")

# Paper Fig. 11 draws point-feature detections in green; the other methods get colours that stay
# visible on blue ice and apart from green for colour-blind readers (Okabe-Ito palette).
_ENTRIES = (
    AnomalyMethod(
        name="points", source="paper III.B", label="point features (III.B)",
        colour="#009E73", scored_on="all", target="icemap.core.points:points_method",
        default=True, detection_columns=(_N_BOX_POINTS, _CLUSTER_SIZE), section="points"),
    AnomalyMethod(
        name="hue-peaks", source="paper III.D", label="hue local maxima (III.D)",
        colour="#E69F00", scored_on="non-blue", target="icemap.core.color:hue_peaks_method",
        default=True, detection_columns=(_MEAN_HUE,), section="hue", family="hue"),
    AnomalyMethod(
        name="hue-threshold", source="paper III.D", label="blue thresholding (III.D)",
        colour="#CC79A7", scored_on="non-blue",
        target="icemap.core.color:hue_threshold_method", default=True,
        detection_columns=(_MEAN_HUE,), section="hue", family="hue"),
    AnomalyMethod(
        name="fusion", source="icemap", label="fusion",
        colour="#0072B2", scored_on="all", target="icemap.core.fusion:fusion_method",
        detection_columns=(_N_BOX_POINTS, _CLUSTER_SIZE, _MEAN_HUE, Column(
            "sources", "text", "", "which methods' boxes it came from: the hue method, "
                                   "`points`, or both joined by `+`")), section="fusion"),
    AnomalyMethod(
        name="adaptive", source="icemap", label="adaptive (icemap)",
        colour="#D55E00", scored_on="all", target="icemap.core.adaptive:adaptive_method",
        default=True,
        detection_columns=(Column(
            "reason", "text", "", "why the region is novel for the run's background: "
                                  "`colour`, `brightness`, `texture`, or several joined by "
                                  "`+`"),),
        frame_columns=(
            Column("colour_novelty_pct", "float", "%",
                   "share of valid pixels whose colour the run's reference (clean-ice) "
                   "background does not explain: yellower than it (graded)"),
            Column("texture_novelty", "float", "%",
                   "share of valid pixels whose texture is novel for the frame's scene kind"),
            Column("scene_kind", "int", "", "the run's scene kind nearest to the frame")),
        section="adaptive", primary=True, run_model=True, colour_series="colour_novelty_pct",
        warm_up="icemap.core.adaptive:warm_up", kernels=("icemap.core.adaptive",)),
)

#: The methods by name, in the order the docs, tables and report list them.
METHODS: dict[str, AnomalyMethod] = {m.name: m for m in _ENTRIES}


def list_methods() -> dict[str, AnomalyMethod]:
    """Every registered method by name (a copy)."""
    return dict(METHODS)


def get_method(name: str) -> AnomalyMethod:
    """The method called ``name``.

    Raises
    ------
    ConfigError
        No method has that name; the message lists the valid ones.

    Examples
    --------
    >>> get_method("hue-peaks").scored_on
    'non-blue'
    """
    try:
        return METHODS[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown anomaly method {name!r}: choose from "
                          f"{', '.join(METHODS)}") from None


def default_methods() -> tuple[str, ...]:
    """The methods that run unless ``pipeline.methods`` says otherwise (each entry's ``default``:
    the paper's three and ``adaptive``)."""
    return tuple(m.name for m in METHODS.values() if m.default)


def primary_default() -> str:
    """The method the outputs lead with unless ``pipeline.primary`` says otherwise: the entry
    marked ``primary``, else the first default method."""
    marked = [m.name for m in METHODS.values() if m.primary]
    return marked[0] if marked else default_methods()[0]


def model_methods(names=None) -> tuple[str, ...]:
    """Those of ``names`` (default: every method) that score frames against a run model."""
    names = METHODS if names is None else names
    return tuple(n for n in names if get_method(n).run_model)


def hue_methods() -> tuple[str, ...]:
    """The methods of the ``hue`` family (those fusion may keep)."""
    return tuple(m.name for m in METHODS.values() if m.family == "hue")


def kernel_modules() -> tuple[str, ...]:
    """The modules of the methods' own numba kernels (the warm-up's stamp covers them)."""
    return tuple(k for m in METHODS.values() for k in m.kernels)


def methods_markdown() -> str:
    """The table of methods in ``docs/outputs.md`` (a test keeps the two equal)."""
    lines = ["| method | source | label | scored on | its `detections.csv` columns |",
             "|---|---|---|---|---|"]
    for m in METHODS.values():
        scored = "all anomalies" if m.scored_on == "all" else "non-blue anomalies"
        columns = ", ".join(f"`{c.name}`" for c in m.detection_columns + m.frame_columns)
        default = " (default)" if m.default else ""
        lines.append(f"| `{m.name}`{default} | {m.source} | {m.label} | {scored} | "
                     f"{columns or '-'} |")
    return "\n".join(lines) + "\n"
