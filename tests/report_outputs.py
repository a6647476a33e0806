"""A small synthetic output folder, following docs/outputs.md, for the report and CLI tests
(imported by name: ``from report_outputs import make_out``; the report folder's conftest gives
its fixtures to the tests there).

A vehicle drives a rectangle (paper Sec. V) over ice whose texture changes by region, past three
objects: green ice (seen by all methods), a crack (points only) and a yellow sponge (hue methods).
The frames are written as PNGs so the gallery has real pixels to draw.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

W, H = 192, 108
HFOV, VFOV, RANGE = 80.0, 50.0, 2.0
FOOT_W = 2 * RANGE * math.tan(math.radians(HFOV / 2))
FOOT_H = 2 * RANGE * math.tan(math.radians(VFOV / 2))
ORIGIN = (-77.85, 166.67)  # lat, lon: McMurdo Sound
AEQD = f"+proj=aeqd +lat_0={ORIGIN[0]} +lon_0={ORIGIN[1]} +datum=WGS84 +units=m +no_defs"
OBJECTS = [  # world x, y (m), methods, BGR colour, half size px
    (4.0, 0.3, ("points", "hue-peaks", "hue-threshold"), (60, 200, 40), 10),
    (12.0, 5.7, ("points",), None, 8),
    (6.0, 6.3, ("hue-peaks", "hue-threshold"), (40, 220, 240), 7),
]
HOSTILE = "<script>alert(1)</script>.mp4"


def _path(n: int, fps: float):
    """Rectangle 16 m x 6 m at 1 m/s: positions, headings (deg clockwise from north)."""
    legs = [((0, 0), (16, 0), 90.0), ((16, 0), (16, 6), 0.0), ((16, 6), (0, 6), 270.0),
            ((0, 6), (0, 0), 180.0)]
    total = 44.0
    s = np.linspace(0, total, n, endpoint=False)
    xs, ys, hs = [], [], []
    for d in s:
        for (x0, y0), (x1, y1), h in legs:
            seg = math.hypot(x1 - x0, y1 - y0)
            if d <= seg:
                xs.append(x0 + (x1 - x0) * d / seg)
                ys.append(y0 + (y1 - y0) * d / seg)
                hs.append(h)
                break
            d -= seg
    return np.array(xs), np.array(ys), np.array(hs)


def _to_pixel(obj_xy, pos, heading):
    """World point -> pixel, for the default mounting (top = forward, right = port)."""
    a = math.radians(heading)
    fwd = np.array([math.sin(a), math.cos(a)])
    port = np.array([-math.cos(a), math.sin(a)])
    d = np.asarray(obj_xy) - np.asarray(pos)
    f, r = d @ fwd, d @ port
    return W / 2 + r * W / FOOT_W, H / 2 - f * H / FOOT_H


def _render(idx, visible, texture):
    rng = np.random.default_rng(idx)
    img = np.empty((H, W, 3), np.uint8)
    img[:] = (200, 120, 40)  # blue ice
    noise = rng.normal(0, 8 + 40 * texture, (H, W, 1))
    img = np.clip(img + noise, 0, 255).astype(np.uint8)
    for (u, v, colour, half) in visible:
        if colour is None:
            cv2.line(img, (int(u - 2 * half), int(v - half)), (int(u + 2 * half), int(v + half)),
                     (250, 250, 250), 2)
        else:
            cv2.ellipse(img, (int(u), int(v)), (half, int(half * 0.7)), 20, 0, 360, colour, -1)
    return img


def make_out(out: Path, *, nav: str | None = "geographic", n: int = 48, fps: float = 1.0,
             source_name: str | None = None, write_source: bool = True) -> Path:
    """Write a complete OUT (tables, run.json) and its source images; return OUT.

    ``nav``: "geographic" (local aeqd frame + lat/lon), "local" (x/y only), "epsg3031"
    (x/y in Antarctic polar stereographic) or None (no navigation).
    """
    out.mkdir(parents=True, exist_ok=True)
    src_dir = out.parent / "frames_src"
    xs, ys, hs = _path(n, fps)
    t = np.arange(n) / fps
    rows, dets = [], []
    for i in range(n):
        texture = 0.8 if xs[i] < 5 else (0.5 if ys[i] > 4 else 0.1)
        visible = []
        for k, (ox, oy, methods, colour, half) in enumerate(OBJECTS):
            u, v = _to_pixel((ox, oy), (xs[i], ys[i]), hs[i])
            if half <= u < W - half and half <= v < H - half:
                visible.append((u, v, colour, half))
                for m in methods:
                    boxes = [(u, v)]
                    if m == "hue-threshold" and k == 0:
                        boxes.append((u + 3, v + 3))  # a fragmented second component
                    for j, (bu, bv) in enumerate(boxes):
                        dets.append(dict(
                            frame=i, time_s=t[i], method=m, x0=int(bu - half),
                            y0=int(bv - half), x1=int(bu + half), y1=int(bv + half), cx=bu,
                            cy=bv, area_px=4 * half * half, score=0.9 - 0.1 * j,
                            n_box_points=12 if m == "points" else None,
                            cluster_size=14 if m == "points" else None,
                            mean_hue=None if m == "points" else 40.0,
                            anomaly_id=k + 1,
                            world_x=ox + 0.01 * j, world_y=oy, _obj=k))
        nonice = sum(4.0 for (_, _, c, _) in visible if c is not None)
        rows.append(dict(frame=i, time_s=t[i], texture_px=int(texture * W * H),
                         texture_pct=100 * texture + 3 * math.sin(i), texture_spread=300.0,
                         n_gftt=int(300 * texture), n_surf=int(100 * texture),
                         nonice_pct=nonice, x=xs[i], y=ys[i], range_m=RANGE,
                         heading_deg=hs[i], footprint_w_m=FOOT_W, footprint_h_m=FOOT_H))
        if write_source:
            src_dir.mkdir(exist_ok=True)
            cv2.imwrite(str(src_dir / f"frame_{i:04d}.png"), _render(i, visible, texture))
    frames = pd.DataFrame(rows)
    det = pd.DataFrame(dets)
    for m in ("points", "hue-peaks", "hue-threshold"):
        counts = det[det["method"] == m].groupby("frame").size() if len(det) else pd.Series()
        frames[f"n_{m.replace('-', '_')}_anomalies"] = frames["frame"].map(counts).fillna(0) \
            .astype(int)
    an_rows = []
    for k, g in det.groupby("anomaly_id"):
        best = g.sort_values(["score", "area_px"], ascending=False).iloc[0]
        an_rows.append(dict(
            anomaly_id=int(k), methods=";".join(dict.fromkeys(g["method"])),
            n_detections=len(g), n_frames=g["frame"].nunique(), first_frame=g["frame"].min(),
            last_frame=g["frame"].max(), best_frame=int(best["frame"]),
            first_time_s=g["time_s"].min(), last_time_s=g["time_s"].max(),
            best_time_s=best["time_s"], best_x0=best["x0"], best_y0=best["y0"],
            best_x1=best["x1"], best_y1=best["y1"], world_x=g["world_x"].mean(),
            world_y=g["world_y"].mean(), size_m=0.5, static=False))
    anomalies = pd.DataFrame(an_rows)
    det = det.drop(columns="_obj")
    hit = det.groupby("frame").agg(n=("method", "size"),
                                   ids=("anomaly_id", lambda s: ";".join(
                                       map(str, sorted(set(s))))),
                                   methods=("method", lambda s: ";".join(
                                       "detection:" + m for m in dict.fromkeys(s))))
    foi = frames.set_index("frame").join(hit, how="inner").reset_index()
    foi = foi.sort_values(["n", "frame"], ascending=[False, True]).reset_index(drop=True)
    foi = pd.DataFrame(dict(rank=np.arange(1, len(foi) + 1), frame=foi["frame"],
                            time_s=foi["time_s"], score=foi["n"] / foi["n"].max(),
                            reason=foi["methods"], n_detections=foi["n"],
                            anomaly_ids=foi["ids"], texture_pct=foi["texture_pct"],
                            nonice_pct=foi["nonice_pct"], x=foi["x"], y=foi["y"]))
    coordinates = None
    if nav == "geographic":
        from pyproj import Transformer

        tr = Transformer.from_crs(AEQD, "EPSG:4326", always_xy=True)
        for df, xc, yc in ((frames, "x", "y"), (det, "world_x", "world_y"),
                           (anomalies, "world_x", "world_y"), (foi, "x", "y")):
            lon, lat = tr.transform(df[xc].to_numpy(), df[yc].to_numpy())
            df["lat"], df["lon"] = lat, lon
        coordinates = {"frame": "local", "crs": AEQD, "geographic": True,
                       "origin": {"lat": ORIGIN[0], "lon": ORIGIN[1]}}
    elif nav == "epsg3031":
        x0, y0 = 300_000.0, -1_300_000.0  # near McMurdo in polar stereographic
        for df, xc, yc in ((frames, "x", "y"), (det, "world_x", "world_y"),
                           (anomalies, "world_x", "world_y"), (foi, "x", "y")):
            df[xc] += x0
            df[yc] += y0
        coordinates = {"frame": "projected", "crs": "EPSG:3031", "geographic": True,
                       "origin": None}
    elif nav == "local":
        coordinates = {"frame": "local", "crs": None, "geographic": False, "origin": None}
    else:
        nav_cols = ["x", "y", "range_m", "heading_deg", "footprint_w_m", "footprint_h_m"]
        frames = frames.drop(columns=nav_cols)
        det = det.drop(columns=["world_x", "world_y"])
        anomalies = anomalies.drop(columns=["world_x", "world_y", "size_m"])
        foi = foi.drop(columns=["x", "y"])
    frames.to_csv(out / "frames.csv", index=False)
    det.to_csv(out / "detections.csv", index=False)
    anomalies.to_csv(out / "anomalies.csv", index=False)
    foi.to_csv(out / "frames_of_interest.csv", index=False)
    from icemap.config import AnalysisConfig

    config = AnalysisConfig().with_values(gftt__min_distance=8.0).as_dict()
    config["camera"].update(hfov_deg=HFOV, vfov_deg=VFOV)
    source = source_name if source_name is not None else str(src_dir)
    run = {
        "icemap_version": "0.1.0",
        "command": f"icemap analyze {source} -o {out}",
        "config": config,
        "inputs": {"source": {"path": source, "kind": "images", "size_bytes": 123456,
                              "sha256": "ab" * 32, "width": W, "height": H, "fps": fps,
                              "frame_count": n}},
        "frames": {"in_source": n, "selected": n, "analysed": n, "skipped": 0,
                   "skipped_frames": [], "without_position": 0 if nav else None},
        "coordinates": coordinates,
        "time": {"video_start_utc": None, "nav_offset_s": 0.0},
        "timings": {"wall_s": 3.2, "frames_per_s": 15.0, "workers": 2, "engine": "local"},
    }
    if nav:
        run["inputs"]["nav"] = {"path": "nav.csv", "size_bytes": 999, "sha256": "cd" * 32,
                                "rows": n, "dropped_rows": 0}
    (out / "run.json").write_text(json.dumps(run, indent=1), encoding="utf-8")
    return out


def fake_features(frame, *, mask, config):
    """Keypoints on a grid and a cover of disks around them: cheap stand-ins for the core."""
    from icemap.report.frames import FrameFeatures

    h, w = frame.shape[:2]
    gy, gx = np.mgrid[8:h:16, 8:w:16]
    gftt = np.c_[gx.ravel(), gy.ravel()].astype(np.float32)
    surf = gftt[::3] + 4
    cover = np.zeros((h, w), np.uint8)
    for x, y in gftt[::2]:
        cv2.circle(cover, (int(x), int(y)), 6, 1, -1)
    return FrameFeatures(gftt=gftt, surf=surf, cover=cover)


@pytest.fixture
def fast_features(monkeypatch):
    monkeypatch.setattr("icemap.report.frames.frame_features", fake_features)


@pytest.fixture
def geo_out(tmp_path, fast_features):
    return make_out(tmp_path / "out", nav="geographic")


@pytest.fixture
def local_out(tmp_path, fast_features):
    return make_out(tmp_path / "out", nav="local")
