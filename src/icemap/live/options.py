"""What ``icemap live`` is asked to do beyond the algorithm parameters (:class:`LiveOptions`), and
the counters the dashboard and the terminal read while it runs (:class:`Status`)."""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["LiveOptions", "Status"]


@dataclass
class LiveOptions:
    """What ``icemap live`` was asked to do, beyond the algorithm parameters."""

    replay: bool = False              # a video file played at its own rate, as if live
    nav: str | None = None            # a growing navigation CSV, or udp://[HOST]:PORT (NMEA)
    nav_offset_s: float = 0.0
    mask: Path | None = None
    duration_s: float | None = None   # end after this long (from the start)
    idle_timeout_s: float | None = None  # end after this long without a frame (None: wait)
    workers: int = field(default_factory=lambda: os.cpu_count() or 1)
    # A frame that waited this long for a free analysis thread is skipped (icemap's choice:
    # with about 0.2 s to score a 1080p frame on a busy core, rows stay within 0.5 s).
    max_wait_s: float = 0.25
    fit_s: float = 10.0               # adaptive: fitted on at most this many s of the stream
    model: Path | None = None         # ... or this model file (OUT/.icemap/adaptive_model.npz
                                      # of an earlier run), used throughout, never refitted
    refit_s: float = 120.0            # ... and refitted this often on the latest frames
    checkpoint_s: float = 5.0         # the live anomaly list and run.json, at least this often
    sync_s: float = 1.0               # the growing tables reach the disk this often
    stall_s: float = 2.0              # a stream silent this long is reconnected
    record: bool = True               # a network stream's packets kept in OUT/recording.ts
    overwrite: bool = False
    command: str = ""


class Status:
    """Counters the dashboard and the terminal read (one lock; cheap to copy)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.received = self.analysed = self.skipped = 0
        self.latencies: deque[float] = deque(maxlen=200_000)
        self.anomalies = 0
        self.model = "none"
        self.source_state = "waiting"
        self.source_text = ""
        self.started = time.monotonic()

    def snapshot(self) -> dict[str, Any]:
        with self.lock:
            lat = np.array(self.latencies, float)
            return dict(frames_received=self.received, frames_analysed=self.analysed,
                        frames_skipped=self.skipped,
                        latency_p50_s=round(float(np.percentile(lat, 50)), 4) if len(lat)
                        else None,
                        latency_p95_s=round(float(np.percentile(lat, 95)), 4) if len(lat)
                        else None,
                        anomalies=self.anomalies, model=self.model,
                        source_state=self.source_state, source=self.source_text,
                        uptime_s=round(time.monotonic() - self.started, 3))
