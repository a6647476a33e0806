"""Writes a simulated mission to a folder: video, navigation, camera config, truth and truth map.

Only this module and :mod:`icemap.sim.truthmap` write files, each whole or not at all
(:mod:`icemap.io.atomic`); the world and the frames come from the pure functions of
:mod:`icemap.sim.world` and :mod:`icemap.sim.render`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np

from icemap import __version__
from icemap.errors import OutputError
from icemap.evaluate.truth import do_not_flag_regions, sim_truth_document, write_sim_truth
from icemap.io.atomic import atomic_path, write_text
from icemap.sim.config import SimConfig
from icemap.sim.mission import MissionParams, Trajectory, trajectory
from icemap.sim.render import Camera, Optics, View
from icemap.sim.truth import frame_truth
from icemap.sim.world import World, build_world

log = logging.getLogger(__name__)

OUTPUTS = ("mission.mp4", "nav.csv", "camera.toml", "truth.json", "truth_map.png",
           "vehicle_mask.png")


@dataclass(frozen=True)
class SimulationSummary:
    """What :func:`simulate` wrote, and how long it took."""

    out_dir: Path
    files: tuple[str, ...]
    frames: int
    size: tuple[int, int]
    n_anomalies: int
    n_nonblue: int
    world_s: float
    render_s: float
    total_s: float


def aeqd_crs(lat: float, lon: float) -> str:
    """The azimuthal equidistant projection centred on the origin (icemap's local frame)."""
    return f"+proj=aeqd +lat_0={lat} +lon_0={lon} +datum=WGS84 +units=m +no_defs"


def xy_to_latlon(x, y, lat0: float, lon0: float):
    """Local x (east) / y (north) metres around the origin to WGS84 latitude, longitude."""
    from pyproj import Transformer

    tr = Transformer.from_crs(aeqd_crs(lat0, lon0), "EPSG:4326", always_xy=True)
    lon, lat = tr.transform(np.asarray(x, float), np.asarray(y, float))
    return np.asarray(lat), np.asarray(lon)


def camera_toml(params: MissionParams) -> str:
    """The ``[camera]`` table that ``icemap analyze --config`` reads (docs/configuration.md)."""
    return (
        "# Camera of a mission simulated by icemap simulate: pass it to icemap analyze with\n"
        "#   icemap analyze mission.mp4 --nav nav.csv --config camera.toml -o RUN\n"
        "[camera]\n"
        'model = "up"\n'
        f"hfov_deg = {float(params.hfov_deg)!r}\n"
        f"vfov_deg = {float(params.vfov_deg)!r}\n"
        'image_top = "forward"\n'
        'image_right = "port"\n'
    )


def _prepare_out(out_dir: Path, overwrite: bool) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"{out_dir} exists and is not a folder: choose another OUT")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        if not overwrite:
            raise OutputError(f"{out_dir} is not empty: choose a new folder or pass --overwrite")
        for name in OUTPUTS:
            (out_dir / name).unlink(missing_ok=True)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create {out_dir}: {exc.strerror}") from None


def make_camera(world: World, sim: SimConfig, optics: Optics = Optics()) -> Camera:
    """The camera of a simulation: the paper's, or the one with the effects switched on."""
    m = sim.mission
    if not sim.effects_on:
        return Camera(world, m.size, optics=optics, seed=m.seed, vehicle=m.vehicle_mask)
    from icemap.sim.effects import EffectsCamera

    return EffectsCamera(world, m.size, sim, optics=optics, seed=m.seed, fps=m.fps,
                         frames=m.frames)


def frame_views(traj: Trajectory, fps: float) -> list[View]:
    """The camera pose of every frame, with its time and the vehicle's velocity."""
    va = np.gradient(traj.a) * fps if len(traj) > 1 else np.zeros(1)
    vb = np.gradient(traj.b) * fps if len(traj) > 1 else np.zeros(1)
    return [View(float(traj.a[i]), float(traj.b[i]), float(traj.range_m[i]),
                 float(traj.footprint_w_m[i]), float(traj.footprint_h_m[i]),
                 float(traj.time_s[i]), float(va[i]), float(vb[i])) for i in range(len(traj))]


def simulate(out_dir: str | Path, params: MissionParams = MissionParams(), *,
             sim: SimConfig | None = None, overwrite: bool = False, optics: Optics = Optics(),
             progress: Callable[[int, int], None] | None = None) -> SimulationSummary:
    """Simulate a mission and write its files into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Folder to create (or an empty one; with ``overwrite`` a used one).
    params : MissionParams
        The path and the video (ignored when ``sim`` is given: then ``sim.mission``).
    sim : SimConfig, optional
        The effects (a preset: :func:`icemap.sim.config.preset_config`); default none, the
        paper's mission.
    overwrite : bool
        Replace the mission files of a non-empty folder.
    optics : Optics
        Water and camera effects.
    progress : callable, optional
        Called as ``progress(done, total)`` after each frame.

    Returns
    -------
    SimulationSummary
    """
    t0 = time.perf_counter()
    sim = SimConfig(mission=params) if sim is None else sim
    params = sim.mission
    out_dir = Path(out_dir)
    _prepare_out(out_dir, overwrite)
    world = build_world(params, sim=sim)
    t_world = time.perf_counter() - t0
    traj = trajectory(params)
    camera = make_camera(world, sim, optics)
    effects = hasattr(camera, "do_not_flag")
    static = camera.static_do_not_flag() if effects else {}
    by_id = {a["id"]: a for a in world.anomalies}
    lat, lon = xy_to_latlon(traj.x, traj.y, params.origin_lat, params.origin_lon)

    t1 = time.perf_counter()
    frames = []
    with atomic_path(out_dir / "mission.mp4") as tmp_video, \
            av.open(str(tmp_video), "w", format="mp4") as container:
        stream = _video_stream(container, params)
        for i, view in enumerate(frame_views(traj, params.fps)):
            image = camera.render(view, i)
            frame = av.VideoFrame.from_ndarray(image, format="bgr24")
            frame.pts = i
            for packet in stream.encode(frame):
                container.mux(packet)
            ice, ids = camera.labels(view)
            px_area = (view.footprint_w / params.width_px) * (view.footprint_h / params.height_px)
            truth = frame_truth(ice, ids, anomalies=by_id, px_area_m2=px_area,
                                world_cell_m2=world.res ** 2, valid=camera.valid,
                                ice_types=world.ice_types,
                                algae=camera.algae(view) if effects else None,
                                do_not_flag=camera.do_not_flag(view, i) if effects else None)
            frames.append(_frame_record(i, traj, lat, lon, truth))
            if progress is not None:
                progress(i + 1, len(traj))
        for packet in stream.encode():
            container.mux(packet)
    t_render = time.perf_counter() - t1

    _write_nav(out_dir / "nav.csv", traj, lat, lon)
    write_text(out_dir / "camera.toml", camera_toml(params))
    written = ["mission.mp4", "nav.csv", "camera.toml"]
    if camera.vehicle_mask is not None:
        with atomic_path(out_dir / "vehicle_mask.png") as tmp:
            cv2.imwrite(str(tmp), np.where(camera.vehicle_mask, 0, 255).astype(np.uint8))
        written.append("vehicle_mask.png")
    doc = truth_document(params, world, traj, frames, static=static, sim=sim)
    write_sim_truth(out_dir / "truth.json", doc)
    written.append("truth.json")
    from icemap.sim.truthmap import draw_truth_map

    draw_truth_map(out_dir / "truth_map.png", world, traj, params)
    written.append("truth_map.png")
    total = time.perf_counter() - t0
    log.info("simulated %d frames in %.1f s (world %.1f s, frames %.1f s)", len(traj), total,
             t_world, t_render)
    return SimulationSummary(
        out_dir=out_dir, files=tuple(written), frames=len(traj), size=params.size,
        n_anomalies=len(world.anomalies),
        n_nonblue=sum(a["color_class"] == "non-blue" for a in world.anomalies),
        world_s=t_world, render_s=t_render, total_s=total)


def _video_stream(container, params: MissionParams):
    rate = Fraction(params.fps).limit_denominator(1001)
    stream = container.add_stream("libx264", rate=rate)
    stream.width, stream.height = params.size
    stream.pix_fmt = "yuv420p"
    stream.time_base = 1 / rate
    # A camera-like stream: constant quality, a keyframe every two seconds. One thread and no
    # macroblock tree (which camera encoders lack anyway): with it, libx264 output for frame
    # heights that are not a multiple of 16 changed from run to run; without, the same seed
    # gives the same file byte for byte.
    stream.options = {"crf": str(params.crf), "preset": "veryfast",
                      "g": str(params.keyint or max(1, round(2 * params.fps))), "threads": "1",
                      "x264-params": "mbtree=0"}
    stream.codec_context.thread_count = 1
    return stream


def _frame_record(i: int, traj: Trajectory, lat, lon, truth: dict) -> dict:
    pose = dict(x=round(float(traj.x[i]), 5), y=round(float(traj.y[i]), 5),
                lat=round(float(lat[i]), 9), lon=round(float(lon[i]), 9),
                range_m=round(float(traj.range_m[i]), 5),
                heading_deg=round(float(traj.heading_deg[i]), 5),
                footprint_w_m=round(float(traj.footprint_w_m[i]), 5),
                footprint_h_m=round(float(traj.footprint_h_m[i]), 5))
    return dict(frame=i, time_s=round(float(traj.time_s[i]), 6), **truth, pose=pose)


def truth_document(params: MissionParams, world: World, traj: Trajectory, frames: list[dict],
                   *, static: dict | None = None, sim: SimConfig | None = None) -> dict:
    """The content of ``truth.json`` (schema: docs/simulator.md), through
    :func:`icemap.evaluate.truth.sim_truth_document`."""
    anomalies = []
    for a in world.anomalies:
        rec = {k: v for k, v in a.items() if k not in ("a", "b")}
        rec["mission_ab"] = [a["a"], a["b"]]
        anomalies.append(rec)
    mission = asdict(params)
    mission.update(world_res_m=world.res, duration_s=params.duration_s)
    if sim is not None and sim.effects_on:
        mission["effects"] = {k: v for k, v in sim.as_dict().items() if k != "mission"}
    return sim_truth_document(
        mission=mission, frame_size=params.size,
        camera=dict(model="up", hfov_deg=params.hfov_deg, vfov_deg=params.vfov_deg,
                    image_top="forward", image_right="port"),
        coordinates=dict(frame="local", crs=aeqd_crs(params.origin_lat, params.origin_lon),
                         origin=dict(lat=params.origin_lat, lon=params.origin_lon)),
        ice_types=world.ice_types, anomalies=anomalies, frames=frames,
        do_not_flag_static=do_not_flag_regions(static), icemap_version=__version__)


def _write_nav(path: Path, traj: Trajectory, lat, lon) -> None:
    lines = ["time,x,y,lat,lon,range_m,heading_deg"]
    for i in range(len(traj)):
        lines.append(f"{traj.time_s[i]:.6f},{traj.x[i]:.5f},{traj.y[i]:.5f},{lat[i]:.9f},"
                     f"{lon[i]:.9f},{traj.range_m[i]:.5f},{traj.heading_deg[i]:.5f}")
    write_text(path, "\n".join(lines) + "\n")
