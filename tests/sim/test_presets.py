"""The presets' effects do what they say, measured on rendered frames; ``paper`` has not moved."""

import dataclasses
import hashlib
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from icemap.cli.main import cli
from icemap.errors import ConfigError
from icemap.evaluate.truth import load_truth, rle_decode
from icemap.sim.anomalies import AnomalySpec
from icemap.sim.config import (
    PRESET_NAMES,
    LampParams,
    SimConfig,
    preset_config,
    presets_markdown,
    sim_defaults_markdown,
)
from icemap.sim.mission import MissionParams, trajectory
from icemap.sim.render import Camera, Optics, View
from icemap.sim.world import build_world
from icemap.sim.writer import frame_views, make_camera

SIZE = (480, 270)
# a third of the paper's rectangle: the world is 1/9 as large, the effects are the same
SMALL = dict(width_px=SIZE[0], height_px=SIZE[1], frames=600, rect_w_m=16.0, rect_h_m=8.0)


def camera_for(name, optics=Optics(), **mission):
    cfg = preset_config(name, mission={**SMALL, **mission})
    world = build_world(cfg.mission, sim=cfg)
    return cfg, world, make_camera(world, cfg, optics), frame_views(trajectory(cfg.mission),
                                                                     cfg.mission.fps)


# --------------------------------------------------------------------------- paper
# Digest of frames and label layers rendered by the simulator before the presets existed
# (commit 837f71a) for MissionParams(frames=24, 320x180, seed=1, vehicle_mask=True): the
# paper preset must reproduce them byte for byte, or the reproduction's figures move.
PAPER_DIGEST = "1090e072ba53206eb09af378ff70912ddeee3fa3d5a8bd7389b4a0f2dc539c7c"


def test_paper_preset_renders_todays_frames_byte_for_byte():
    cfg = preset_config("paper", mission=dict(frames=24, width_px=320, height_px=180, seed=1,
                                              vehicle_mask=True))
    assert not cfg.effects_on
    world = build_world(cfg.mission, sim=cfg)
    camera = make_camera(world, cfg)
    assert type(camera) is Camera
    tr = trajectory(cfg.mission)
    digest = hashlib.sha256()
    for i in range(0, 24, 3):
        view = View(float(tr.a[i]), float(tr.b[i]), float(tr.range_m[i]),
                    float(tr.footprint_w_m[i]), float(tr.footprint_h_m[i]))
        digest.update(camera.render(view, i).tobytes())
        ice, ids = camera.labels(view)
        digest.update(ice.tobytes())
        digest.update(ids.tobytes())
    assert digest.hexdigest() == PAPER_DIGEST


# --------------------------------------------------------------------------- config
def test_every_preset_is_valid_and_all_but_paper_add_anomalies():
    for name in PRESET_NAMES:
        cfg = preset_config(name)
        assert cfg.anomalies.extra == (name != "paper")
    hard = preset_config("hard")
    assert hard.mission.keyint == 250 and hard.lamps.enabled and hard.sediment.enabled
    assert hard.overlay.title and hard.water.turbidity_per_m > 0 and hard.artefacts.demosaic


def test_bad_values_are_config_errors_naming_the_key():
    with pytest.raises(ConfigError, match=r"lamps\.centre_corner_ratio"):
        LampParams(centre_corner_ratio=0.5)
    with pytest.raises(ConfigError, match=r"unknown simulation key lamps\.brightness"):
        SimConfig.from_dict({"lamps": {"brightness": 2}})
    with pytest.raises(ConfigError, match=r"unknown preset 'dark'"):
        preset_config("dark")
    with pytest.raises(ConfigError, match=r"mission\.width_px must be an even"):
        MissionParams(width_px=321)


def test_docs_simulator_table_is_current():
    doc = (Path(__file__).parents[2] / "docs" / "simulator.md").read_text()
    assert sim_defaults_markdown() in doc, "regenerate with sim_defaults_markdown()"


def test_cli_defaults_are_the_dataclass_defaults():
    from icemap.cli.simulate import simulate

    defaults = {p.name: p.default for p in simulate.params}
    m = MissionParams()
    assert (defaults["frames"], defaults["fps"], defaults["crf"], defaults["keyint"]) == (
        m.frames, m.fps, m.crf, m.keyint)
    assert defaults["size"] == f"{m.width_px}x{m.height_px}"


def test_cli_prints_the_preset_and_command_line_overrides_it(tmp_path):
    result = CliRunner().invoke(cli, ["simulate", str(tmp_path / "x"), "--preset", "hard",
                                      "--print-config"])
    assert result.exit_code == 0, result.output
    assert "keyint = 250" in result.output and "crf = 33" in result.output
    result = CliRunner().invoke(cli, ["simulate", str(tmp_path / "x"), "--preset", "hard",
                                      "--keyint", "30", "--print-config"])
    assert "keyint = 30" in result.output and "crf = 33" in result.output
    bad = tmp_path / "bad.toml"
    bad.write_text("[lamps]\nwarmth = 3\n")
    result = CliRunner().invoke(cli, ["simulate", str(tmp_path / "y"), "--config", str(bad)])
    assert result.exit_code == 2 and "lamps.warmth" in result.output
    assert "Traceback" not in result.output


# --------------------------------------------------------------------------- lamps
def test_lit_centre_is_brighter_than_the_corners_by_the_set_ratio():
    """On plain first-year ice, without the paper's vignetting or veil, noise or auto-exposure:
    the rendered hot spot over the four corners is the set ratio."""
    flat = Optics(vignetting=0.0, hotspot=0.0, veil_per_m=0.0, read_noise=0.0, shot_noise=0.0,
                  lateral_colour=0.0, gain=0.9)
    for ratio in (2.0, 5.0):
        cfg = preset_config("lit", overrides={"lamps": dict(centre_corner_ratio=ratio,
                                                            auto_exposure=0.0)},
                            mission={**SMALL, "rect_w_m": 12.0, "rect_h_m": 6.0,
                                     "range_swing_m": 0.0})  # at the lamps' reference range
        world = build_world(cfg.mission, [], sim=cfg)
        world.bgr[:] = 110  # even grey ice: only the light varies
        cam = make_camera(world, cfg, flat)
        img = cam.render(frame_views(trajectory(cfg.mission), 10.0)[5], 5).astype(float)
        grey = img.mean(2)
        lp = cfg.lamps
        cx, cy = int(lp.hotspot_x * SIZE[0]), int(lp.hotspot_y * SIZE[1])
        centre = grey[cy, cx]
        corners = np.mean([grey[0, 0], grey[0, -1], grey[-1, 0], grey[-1, -1]])
        assert centre / corners == pytest.approx(ratio, rel=0.06)


def test_lit_region_of_the_truth_is_where_the_lamps_light_most():
    cfg, world, cam, views = camera_for("lit")
    lit = cam.static_do_not_flag()["lit"]
    share = cam.lamp_total / cam.lamp_total.max()
    assert np.array_equal(lit, share >= cfg.lamps.lit_share)
    cy, cx = int(cfg.lamps.hotspot_y * SIZE[1]), int(cfg.lamps.hotspot_x * SIZE[0])
    assert lit[cy, cx] and not lit[0, 0]


# --------------------------------------------------------------------------- overlay
@pytest.fixture(scope="module")
def overlay_cam():
    return camera_for("overlay")


def test_overlay_pixels_are_identical_across_frames_and_in_the_truth(overlay_cam):
    cfg, world, cam, views = overlay_cam
    title = cam.static_do_not_flag()["overlay"]
    assert title.sum() > 500
    frames = [cam.render(views[i], i) for i in (10, 200, 300, 590)]
    for f in frames[1:]:
        assert np.array_equal(f[title], frames[0][title])
    # the caption appears part-way, then stays identical; it is in that frame's truth
    start = int(cfg.overlay.caption_start * 600)
    before = cam.do_not_flag(views[start - 5], start - 5)["overlay"]
    after = cam.do_not_flag(views[590], 590)["overlay"]
    caption = after & ~before
    caption &= ~cam._timestamp(590).full_mask()
    assert caption.sum() > 200
    assert np.array_equal(frames[2][caption], frames[3][caption])
    # the vehicle part is fixed, hides the ice and is listed as vehicle
    assert cam.static_do_not_flag()["vehicle"].sum() > 300
    ice, ids = cam.labels(views[300])
    assert not ids[cam.vehicle_mask].any()


@pytest.mark.slow
def test_overlay_truth_is_written_and_read_back(tmp_path):
    out = tmp_path / "m"
    result = CliRunner().invoke(cli, ["simulate", str(out), "--preset", "overlay", "--frames",
                                      "8", "--size", "320x180", "-q"])
    assert result.exit_code == 0, result.output
    truth = load_truth(out / "truth.json")
    masks = truth.do_not_flag_masks(3, (320, 180))
    assert set(masks) >= {"overlay", "vehicle"}
    import av

    with av.open(str(out / "mission.mp4")) as c:
        frame = next(iter(c.decode(video=0))).to_ndarray(format="bgr24")
    # burned-in text is white and black: near-achromatic after compression
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    text = masks["overlay"][:40]
    assert np.median(hsv[:40][..., 1][text]) < 60
    static = truth.do_not_flag[truth.do_not_flag["frame"] == -1]
    assert set(static["cause"]) == {"overlay", "vehicle"}
    r = static[static["cause"] == "vehicle"].iloc[0]
    vehicle = cv2.imread(str(out / "vehicle_mask.png"), cv2.IMREAD_GRAYSCALE) == 0
    box = rle_decode(r.rle, (r.y1 - r.y0, r.x1 - r.x0))
    assert np.array_equal(vehicle[r.y0:r.y1, r.x0:r.x1], box) and vehicle.sum() == box.sum()


# --------------------------------------------------------------------------- algae
def test_algae_green_share_matches_the_truth_coverage():
    cfg, world, cam, views = camera_for("algae")
    checked = 0
    for i in range(330, 470, 20):
        img = cam.render(views[i], i)
        ice, ids = cam.labels(views[i])
        algae = cam.algae(views[i])
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
        nonblue = ((h < 82) | (h > 151)) & (s >= 40) & (v >= 40)
        clean = ids == 0  # the anomalies' own colours are not the background's
        green = 100 * np.count_nonzero(nonblue & clean) / clean.sum()
        truth = 100 * np.count_nonzero(algae) / clean.sum()
        if truth > 2:
            checked += 1
        assert abs(green - truth) <= 1.0, (i, green, truth)
    assert checked >= 3


def test_algal_background_filters_the_ice_to_teal_green():
    """As on the WARM buoys: blue ice turns teal-green (hue ~72, not yellow-green), with the
    saturation of the ice around it."""
    cfg, world, cam, views = camera_for("algae")
    i = 396  # the bloom's peak
    hsv = cv2.cvtColor(cam.render(views[i], i), cv2.COLOR_BGR2HSV)
    ice, ids = cam.labels(views[i])
    algae = cam.algae(views[i])
    inner = cv2.erode(algae.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    clean_ice = (ids == 0) & ~cv2.dilate(algae.astype(np.uint8), np.ones((5, 5), np.uint8),
                                         ).astype(bool)
    assert inner.mean() > 0.2 and clean_ice.mean() > 0.2
    hue, sat = np.median(hsv[..., 0][inner]), np.median(hsv[..., 1][inner])
    assert 69 <= hue <= 80, hue  # the WARM buoys: 68-86; yellow-green algae read 64-67
    assert abs(sat - np.median(hsv[..., 1][clean_ice])) < 30


def test_algae_coverage_grows_and_fades_along_the_track(tmp_path):
    from icemap.sim.world import algae_coverage_along

    p = preset_config("algae").algae
    share = np.linspace(0, 1, 201)
    c = algae_coverage_along(share, p)
    assert c.max() == pytest.approx(p.peak_coverage, rel=1e-3)
    assert c[share <= p.bloom_start].max() == 0 and c[share >= p.bloom_end].max() == 0
    peak = share[np.argmax(c)]
    assert peak == pytest.approx((p.bloom_start + p.bloom_end) / 2, abs=0.01)


# --------------------------------------------------------------------------- murky
def test_murky_contrast_falls_with_range_as_set():
    """With turbidity c, the scene's contrast (standard deviation) is multiplied by
    exp(-c k r) per channel (k: water.turbidity_blue, 1, water.turbidity_red), the rest
    turning into haze."""
    clear = Optics(read_noise=0.0, shot_noise=0.0, lateral_colour=0.0, blur_px_at_1280=0.0,
                   vignetting=0.0, hotspot=0.0, gain=0.8)
    c = 0.15
    base = preset_config("paper", mission=SMALL)
    murky = preset_config("murky", overrides={"water": dict(turbidity_swing=0.0,
                                                           snow_per_frame=0, bubbles=0)},
                          mission=SMALL)
    murky = dataclasses.replace(murky, water=dataclasses.replace(murky.water,
                                                                 turbidity_per_m=c))
    world = build_world(base.mission)
    plain = EffectsCameraFor(world, base, clear)
    turbid = EffectsCameraFor(world, murky, clear)
    view = frame_views(trajectory(base.mission), 10.0)[10]  # textured platelet ice
    ratios = []
    for r in (3.0, 4.0, 5.0):
        v = dataclasses.replace(view, range_m=r)
        a = plain.render(v, 10).astype(float)
        b = turbid.render(v, 10).astype(float)
        got = b.reshape(-1, 3).std(0) / a.reshape(-1, 3).std(0)
        k = np.array([murky.water.turbidity_blue, 1.0, murky.water.turbidity_red])
        want = np.exp(-c * k * r)
        np.testing.assert_allclose(got, want, rtol=0.03, atol=0.015)  # +- 0.5 DN rounding
        ratios.append(got[1])
    assert ratios[0] > ratios[1] > ratios[2]


def EffectsCameraFor(world, cfg, optics):
    from icemap.sim.effects import EffectsCamera

    m = cfg.mission
    return EffectsCamera(world, m.size, cfg, optics=optics, seed=m.seed, fps=m.fps)


def test_particles_are_in_the_truth_where_they_are_drawn():
    cfg, world, cam, views = camera_for("murky")
    i = 120
    img = cam.render(views[i], i).astype(float)
    parts = cam.do_not_flag(views[i], i)["particles"]
    assert 0.0005 < parts.mean() < 0.05
    cfg2 = dataclasses.replace(cfg, water=dataclasses.replace(cfg.water, snow_per_frame=0,
                                                              bubbles=0))
    ref = make_camera(world, cfg2).render(views[i], i).astype(float)
    brighter = (img - ref).mean(2)
    assert brighter[parts].mean() > 10 and abs(brighter[~parts].mean()) < 1.0


# --------------------------------------------------------------------------- anomalies
@pytest.mark.slow
def test_extra_anomalies_white_black_elongated_moving_small():
    cfg, world, cam, views = camera_for("lit", rect_w_m=48.0, rect_h_m=24.0)
    recs = {a["id"]: a for a in world.anomalies}
    assert len(recs) == 24 + 14
    kinds = [(a["color_class"], a["kind"]) for a in recs.values()]
    assert sum(c == "achromatic" for c, _ in kinds) >= 6
    crack = max((a for a in recs.values() if a["kind"] == "crack"), key=lambda a: a["size_m"])
    assert crack["extent_m"][1] > 10           # 12 m along the left leg
    assert sum(a["size_m"] <= 0.12 for a in recs.values()) >= 6
    movers = [s for s in world.specs if s.moving]
    assert len(movers) == 3
    # a moving animal shows at different places of the ice at different times
    sp = world.sprites[0]
    seen = []
    for i in range(0, 600, 2):
        ice, ids = cam.labels(views[i])
        rows, cols = np.nonzero(ids == sp.spec.id)
        if len(rows) > 20 and rows.min() > 0 and cols.min() > 0 and rows.max() < SIZE[1] - 1 \
                and cols.max() < SIZE[0] - 1:
            v = views[i]
            u_m = (cols.mean() - SIZE[0] / 2) * v.footprint_w / SIZE[0]
            f_m = (SIZE[1] / 2 - rows.mean()) * v.footprint_h / SIZE[1]
            seen.append((i, v.a - u_m, v.b + f_m))
    assert len(seen) >= 5
    (i0, a0, b0), (i1, a1, b1) = seen[0], seen[-1]
    dt = (i1 - i0) / 10
    assert math.hypot(a1 - a0, b1 - b0) == pytest.approx(
        math.hypot(*sp.spec.velocity) * dt, rel=0.15)


def test_sediment_is_a_fifth_ice_type_with_yellow_brown_colour():
    cfg, world, cam, views = camera_for("sediment")
    assert world.ice_types[-1] == "sediment"
    i = 250
    ice, ids = cam.labels(views[i])
    sed = ice == 4
    assert sed.mean() > 0.5
    hsv = cv2.cvtColor(cam.render(views[i], i), cv2.COLOR_BGR2HSV)
    # the browner bands are outside the blue band: hue below 82
    h = hsv[..., 0][sed & (hsv[..., 1] >= 40)]
    assert np.mean(h < 82) > 0.1


def test_lamp_lit_sediment_in_murky_water_reads_khaki_yellow():
    """Particles attenuate almost evenly and the sediment is a saturated yellow-brown, so
    lamp-lit sediment in turbid water keeps its khaki yellow (MBARI's lamp-lit sediment: hue
    34-40), not olive-green (53 with the red taken twice and a paler brown)."""
    cfg, world, lit, views = camera_for("hard")
    i = 250  # sediment ice, turbidity 0.05/m at that time
    clean = cv2.cvtColor(lit.clean(views[i]), cv2.COLOR_BGR2HSV)
    bands = (clean[..., 0] < 40) & (clean[..., 1] > 60)
    assert bands.mean() > 0.05
    for j in range(i - 15, i + 1):  # the auto-exposure settles
        img = lit.render(views[j], j)
    hue = np.median(cv2.cvtColor(img, cv2.COLOR_BGR2HSV)[..., 0][bands])
    assert 30 <= hue <= 48, hue  # measured 44 (40 at 640x360); the old renderer: 53


@pytest.mark.slow
def test_presets_are_deterministic_per_seed():
    cfg = preset_config("hard", mission={**SMALL, "seed": 4})
    frames = []
    for _ in range(2):
        world = build_world(cfg.mission, sim=cfg)
        cam = make_camera(world, cfg)
        views = frame_views(trajectory(cfg.mission), cfg.mission.fps)
        frames.append([cam.render(views[i], i) for i in (0, 1, 2, 250)])
    for a, b in zip(*frames):
        assert np.array_equal(a, b)
    other = preset_config("hard", mission={**SMALL, "seed": 5})
    world = build_world(other.mission, sim=other)
    img = make_camera(world, other).render(frame_views(trajectory(other.mission), 10.0)[250],
                                           250)
    assert not np.array_equal(img, frames[0][3])


def test_moving_anomaly_spec_validates():
    s = AnomalySpec(1, "fish", "white", 0, 0, 0.3, 0, (0.5, 0.0))
    assert s.moving and s.color_class == "achromatic"


def test_the_docs_preset_table_is_the_registry():
    # docs/simulator.md's table of what each preset sets is what presets_markdown() prints
    doc = Path(__file__).resolve().parents[2] / "docs" / "simulator.md"
    assert presets_markdown() in doc.read_text(encoding="utf-8"), \
        "docs/simulator.md's preset table is stale: paste icemap.sim.config.presets_markdown()"
