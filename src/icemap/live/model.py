"""``adaptive``'s background model during a live run: fitted in a thread on frames spread over
the stream's first ``fit_s`` (the paper's methods score alone until then), refitted every
``refit_s`` on frames spread over the latest ``refit_s``, or given (``--model``) and used
throughout. Each fitted model is kept in ``OUT/.icemap`` under its id; each row records which
model scored it."""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

import numpy as np

from icemap.errors import InputError

__all__ = ["LiveModel"]

logger = logging.getLogger(__name__)


class LiveModel:
    """The model in use (``model``, its ``model_id`` and the run's ``run_model`` record), and
    the sampling and fitting that replace it. ``status`` is the run's counters (its ``model``
    field is kept up to date); ``publish`` hears of each new model."""

    def __init__(self, config, opts, out: Path, status, publish):
        self.config, self.opts, self.out = config, opts, Path(out)
        self.status, self.publish = status, publish
        self.model = None          # the BackgroundModel in use, and its id and file
        self.model_id: str | None = None
        self.run_model = None
        self.count = 0             # models fitted (or 1, given)
        self.user_mask = None      # --mask, as read for the first frame
        self._sample: list[np.ndarray] = []
        self._next_sample_s = 0.0
        self._running = False
        self._thread: threading.Thread | None = None

    def join(self) -> None:
        """Wait for a fit under way (its model is the run's, in run.json)."""
        if self._thread is not None:
            self._thread.join()

    def sample(self, item, time_s: float) -> None:
        """Offer the frame ``item`` (a :class:`~icemap.live.sources.LiveFrame`) at ``time_s``
        to the next fit's sample: frames spread over ``fit_s``, then over each ``refit_s``."""
        if self.model is None and not self._running:
            if time_s >= self._next_sample_s:
                self._sample.append(item.pixels())
                n = self.config.adaptive.sample_frames
                self._next_sample_s = time_s + self.opts.fit_s / n
        elif self.model is not None:
            # the refit's sample: frames spread over the last refit_s
            n = self.config.adaptive.sample_frames
            if time_s >= self._next_sample_s:
                self._sample.append(item.pixels())
                self._sample = self._sample[-n:]
                self._next_sample_s = time_s + self.opts.refit_s / n

    def use_given(self, path: Path) -> None:
        """Score with the model file ``path`` throughout (never refitted)."""
        from icemap.pipeline.background import RunModel, load_model

        if not path.is_file():
            raise InputError(f"--model {path} does not exist: give the adaptive_model.npz in "
                             f"an earlier run's OUT/.icemap")
        try:
            model = load_model(str(path), self.config.pipeline.auto_mask)
        except (OSError, ValueError, KeyError) as exc:
            raise InputError(f"--model {path} is not an icemap background model ({exc})"
                             ) from None
        self.model, self.model_id, self.count = model, "given", 1
        self.run_model = RunModel(
            path=str(path), summary=model.describe() | {"id": "given"}, sample=(), fit_s=0.0,
            reused=True, static_mask=None, masked_px=0 if model.static_mask is None
            else int(np.count_nonzero(~model.static_mask)))
        with self.status.lock:
            self.status.model = "given"

    def maybe_fit(self, first_arrived: float | None) -> None:
        """Start a fit in the background when one is due (the stream's first frame arrived at
        ``first_arrived``, ``time.monotonic()``)."""
        if self._running or first_arrived is None:
            return
        age = time.monotonic() - first_arrived
        n = self.config.adaptive.sample_frames
        if self.model is None:
            due = len(self._sample) >= n or (age >= self.opts.fit_s
                                                 and len(self._sample) >= 2)
        else:
            due = age >= self.count * self.opts.refit_s and len(self._sample) >= 2
        if not due:
            return
        sample, self._sample = list(self._sample), []
        self._running = True
        with self.status.lock:
            if self.model is None:
                self.status.model = "fitting"
        self._thread = threading.Thread(target=self._fit, args=(sample,),
                                            name="icemap-live-fit", daemon=True)
        self._thread.start()

    def _fit(self, sample: list[np.ndarray]) -> None:
        from icemap.core.adaptive import fit_background
        from icemap.pipeline.background import MODEL_FILE, RunModel, write_mask_png

        t0 = time.perf_counter()
        try:
            mask = None if self.user_mask is None else self.user_mask != 0
            if mask is None and self.opts.mask is not None:
                from icemap.io.masks import load_mask

                mask = load_mask(self.opts.mask, sample[0].shape[:2]) != 0
            model = fit_background(sample, mask=mask, params=self.config.adaptive)
            number = self.count + 1
            model_id = f"m{number}"
            path = self.out / ".icemap" / MODEL_FILE
            from icemap.io.atomic import atomic_path

            with atomic_path(path) as tmp, open(tmp, "wb") as f:
                np.savez(f, **model.to_arrays())
            keep = self.out / ".icemap" / f"adaptive_model_{model_id}.npz"
            keep.write_bytes(path.read_bytes())
            png = self.out / "static_mask.png"
            if model.static_mask is not None:
                write_mask_png(model.static_mask, png)
            fit_s = time.perf_counter() - t0
            self.run_model = RunModel(
                path=str(path), summary=model.describe() | {"id": model_id}, sample=(),
                fit_s=fit_s, reused=False,
                static_mask=None if model.static_mask is None else str(png),
                masked_px=0 if model.static_mask is None
                else int(np.count_nonzero(~model.static_mask)))
            self.model, self.model_id, self.count = model, model_id, number
            with self.status.lock:
                self.status.model = model_id
            logger.info("adaptive model %s fitted on %d frames in %.1f s", model_id,
                        len(sample), fit_s)
            self.publish("model", {"model": model_id, "fit_s": round(fit_s, 3)})
        except Exception:
            logger.exception("fitting the adaptive model failed; the paper's methods go on")
            with self.status.lock:
                if self.model is None:
                    self.status.model = "none"
        finally:
            self._running = False
