"""Compiling the adaptive method's numba kernels ahead of a run (``icemap warm-up``)."""

from __future__ import annotations

import numpy as np

from icemap.core.adaptive._fit import fit_background
from icemap.core.adaptive._kernels import warm_up_kernels
from icemap.core.adaptive._score import adaptive_anomalies


def warm_up(frame: np.ndarray, /, *, full: bool = True) -> None:
    """Compile (or load from numba's cache) every kernel of the method on a small BGR frame.

    ``full`` fits a model on the whole frame, so that the fit's kernels are compiled too; a
    worker's start uses ``full=False``: a chunk is handed the run's model and only scores, and
    fitting one on the whole frame (its flat field's least squares) would cost 0.35 s at every
    start, so it fits a model of a corner (the same kernels, typed by dtype and layout, not by
    size).
    """
    if not full:
        frame = np.ascontiguousarray(frame[:48, :64])
    model = fit_background([frame])
    for mask in (None, np.ones(frame.shape[:2], np.uint8)):
        adaptive_anomalies(frame, model=model, mask=mask)
    warm_up_kernels()
