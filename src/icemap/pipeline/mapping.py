"""Putting a run's frames and detections on the map: time of day, vehicle pose, footprint,
each detection's place on the ice, and WGS84 coordinates where the navigation allows."""

from __future__ import annotations

import logging
from datetime import datetime, timedelta, timezone

import numpy as np
import pandas as pd

from icemap.config import CameraParams
from icemap.core.geometry import footprint, pixel_to_world

__all__ = ["add_latlon", "add_navigation", "add_utc"]

logger = logging.getLogger(__name__)


def add_utc(frames: pd.DataFrame, video_start: datetime | None) -> pd.DataFrame:
    """``utc`` of every frame from the video's start (naive times are UTC); unchanged without."""
    if video_start is None:
        return frames
    start = video_start if video_start.tzinfo else video_start.replace(tzinfo=timezone.utc)
    frames["utc"] = [(start + timedelta(seconds=float(t))).isoformat(timespec="milliseconds")
                     for t in frames["time_s"]]
    return frames


def add_navigation(frames: pd.DataFrame, det: pd.DataFrame, nav, camera: CameraParams,
                   width: int, height: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Positions per frame, footprints, and each detection's place on the ice.

    Degrades rather than drops: without a range, ``camera.default_range_m`` (said); where a
    detection cannot be put on the ice (no heading, or no range), it is placed at the vehicle's
    position, and without a heading its offset from the vehicle as if the heading were 0 is
    kept (``off_x``, ``off_y``) for linking.
    """
    # utc comes from the video's start for every frame, with or without navigation.
    pose = nav.at(frames["time_s"].to_numpy()).drop(columns="utc", errors="ignore")
    cam = camera
    for column in pose:
        frames[column] = pose[column].to_numpy()
    if frames["range_m"].isna().all():
        if cam.default_range_m is not None:
            logger.warning("nav %s has no range to the ice: footprints use camera."
                           "default_range_m = %g m", nav.path.name, cam.default_range_m)
            frames["range_m"] = cam.default_range_m
        elif cam.model in ("up", "down"):
            logger.warning("nav %s has no range to the ice and camera.default_range_m is not "
                           "set: detections are placed at the vehicle's position and footprints "
                           "are unknown (set camera.default_range_m)", nav.path.name)
    if cam.model in ("up", "down"):
        w, h = footprint(frames["range_m"].to_numpy(float), hfov_deg=cam.hfov_deg,
                         vfov_deg=cam.vfov_deg)
        frames["footprint_w_m"], frames["footprint_h_m"] = w, h
    if det.empty:
        return frames, det.assign(world_x=pd.Series(dtype=float),
                                  world_y=pd.Series(dtype=float),
                                  m_per_px=pd.Series(dtype=float))
    at = frames.set_index("frame").reindex(det["frame"])
    x, y = at["x"].to_numpy(float), at["y"].to_numpy(float)
    heading, rng = at["heading_deg"].to_numpy(float), at["range_m"].to_numpy(float)
    u, v = det["cx"].to_numpy(float), det["cy"].to_numpy(float)
    wx, wy = pixel_to_world(u, v, width=width, height=height, x=x, y=y, heading_deg=heading,
                            range_m=rng, camera=cam)
    unplaced = ~np.isfinite(wx) & np.isfinite(x)
    det = det.assign(world_x=np.where(unplaced, x, wx), world_y=np.where(unplaced, y, wy))
    if not np.isfinite(heading).all():
        ox, oy = pixel_to_world(u, v, width=width, height=height, x=0.0, y=0.0, heading_deg=0.0,
                                range_m=rng, camera=cam)
        unoriented = ~np.isfinite(heading)
        det["off_x"], det["off_y"] = np.where(unoriented, ox, np.nan), np.where(unoriented, oy,
                                                                                np.nan)
    if cam.model in ("up", "down"):
        det["m_per_px"] = at["footprint_w_m"].to_numpy(float) / width
    else:
        det["m_per_px"] = np.nan
    return frames, det


def add_latlon(table: pd.DataFrame, nav, xcol: str = "world_x", ycol: str = "world_y"
               ) -> pd.DataFrame:
    """``lat``, ``lon`` of the table's ``xcol``, ``ycol`` (local metric) positions."""
    if table.empty or xcol not in table:
        return table
    lat, lon = nav.to_latlon(table[xcol].to_numpy(float), table[ycol].to_numpy(float))
    return table.assign(lat=lat, lon=lon)
