"""icemap's ``adaptive`` method: flag what is unusual for this run's own background.

Beyond the paper (whose hue band and point rule assume evenly lit blue ice). A background model
is fitted once per run on a sample of its frames (:func:`fit_background`): a static mask (burned-in
text, vehicle parts: pixels that do not change with the scene), a flat field (vignetting, the
lamp's hot spot), and scene kinds (frames of similar colour and texture), each with a few
background modes of colour (CIELAB) and texture (log gradient energy). Each frame is then scored
alone against that model (:func:`adaptive_anomalies`): regions that no background mode explains,
in colour, brightness or texture, are detections. docs/algorithms.md describes it.

The names below are the package's interface; its modules are private to it: ``_fit`` (the
model's fit), ``_model`` (the model and the per-cell features the fit and the scoring share),
``_score`` (one frame against the model), ``_regions`` (the novelty grid's regions that are
detections), ``_kernels`` (their numba kernels), ``_warm`` (compiling them ahead of a run).
"""

from icemap.core.adaptive._fit import FEW_FRAMES, fit_background
from icemap.core.adaptive._kernels import warm_up_kernels
from icemap.core.adaptive._model import METHOD, BackgroundModel
from icemap.core.adaptive._score import (AdaptiveResult, adaptive_anomalies, adaptive_method,
                                         colour_novelty_pct, scene_kind, texture_novelty)
from icemap.core.adaptive._warm import warm_up

__all__ = ["FEW_FRAMES", "METHOD", "AdaptiveResult", "BackgroundModel", "adaptive_anomalies",
           "adaptive_method", "colour_novelty_pct", "fit_background", "scene_kind",
           "texture_novelty", "warm_up", "warm_up_kernels"]
