"""What a run was asked to do beyond the algorithm parameters (a light module: the command line
reads its defaults)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

__all__ = ["AnalyzeOptions"]


@dataclass
class AnalyzeOptions:
    """What ``icemap analyze`` was asked to do, beyond the algorithm parameters."""

    nav: Path | None = None
    nav_offset_s: float = 0.0
    video_start: datetime | None = None
    mask: Path | None = None
    stride: int = 1
    start_s: float | None = None
    end_s: float | None = None
    fps: float | None = None
    times: Path | None = None
    image_topic: str | None = None   # ROS bags: the image topic, and the navigation topic
    nav_topic: str | None = None
    exif_utc_offset: str | None = None  # image folders timed by EXIF: the camera's UTC offset
    dive: str | None = None          # the inputs are this dive's segment files, in order
    workers: int = field(default_factory=lambda: os.cpu_count() or 1)
    engine: str = "local"
    scheduler: str | None = None
    resume: bool = False
    overwrite: bool = False
    keep_chunks: bool = False        # keep OUT/.icemap/chunks once the outputs are written
    command: str = ""
    compile_s: float | None = None   # kernels compiled before this run (its first after install)
