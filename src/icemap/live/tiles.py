"""The dashboard's anomaly tiles during a live run: crops of the shown method's detections as
they are scored (the frames themselves are not kept), and each new anomaly of a checkpoint's
linking published once with its tile."""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["Tiles"]


class Tiles:
    """Recent crops, and the anomalies already published."""

    def __init__(self, keep: int = 4000):
        self._crops: deque = deque(maxlen=keep)
        self._shown: set[tuple] = set()

    def keep(self, frame: int, image: np.ndarray, dets: list, shown: str) -> None:
        """Crops of the detections of the ``shown`` method in ``frame`` (JPEG, 160 px)."""
        import cv2

        for d in dets:
            if d["method"] != shown:
                continue
            x0, y0 = max(int(d["x0"]), 0), max(int(d["y0"]), 0)
            x1, y1 = int(d["x1"]), int(d["y1"])
            pad = max(8, (x1 - x0) // 4, (y1 - y0) // 4)
            crop = image[max(y0 - pad, 0):y1 + pad, max(x0 - pad, 0):x1 + pad]
            if not crop.size:
                continue
            scale = 160 / max(crop.shape[:2])
            if scale < 1:
                crop = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            ok, jpg = cv2.imencode(".jpg", crop, [cv2.IMWRITE_JPEG_QUALITY, 80])
            if ok:
                self._crops.append(((frame, x0, y0, x1, y1), jpg.tobytes()))

    def publish(self, anomalies, shown: str, status, publish) -> None:
        """Each anomaly of the ``shown`` method not shown yet, with its tile, to ``publish``;
        their count into ``status``."""
        mine = anomalies[(anomalies["method"] == shown) & ~anomalies["static"].astype(bool)] \
            if len(anomalies) else anomalies
        with status.lock:
            status.anomalies = len(mine)
        crops = dict(self._crops)
        # an anomaly's id and best box may change as it grows; its method, first frame and
        # rank among those starting there do not
        rank = mine.groupby("first_frame")["anomaly_id"].rank(method="first") if len(mine) \
            else []
        for r, k in zip(mine.itertuples(), rank):
            key = (r.method, int(r.first_frame), int(k))
            if key in self._shown:
                continue
            tile = crops.get((int(r.best_frame), max(int(r.best_x0), 0), max(int(r.best_y0), 0),
                              int(r.best_x1), int(r.best_y1)))
            self._shown.add(key)
            pos = {c: _num(getattr(r, c, None)) for c in ("world_x", "world_y", "lat", "lon")}
            publish("anomaly", dict(anomaly_id=int(r.anomaly_id), method=r.method,
                                    first_time_s=float(r.first_time_s),
                                    last_time_s=float(r.last_time_s),
                                    best_time_s=float(r.best_time_s),
                                    best_frame=int(r.best_frame),
                                    best_score=float(r.best_score), tile=tile, **pos))


def _num(v) -> float | None:
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None
