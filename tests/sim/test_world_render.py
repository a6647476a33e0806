"""The simulator's geometry is icemap's pixel mapping (docs/inputs.md) and its truth is the
rendered pixels."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from icemap.config import CameraParams
from icemap.core.geometry import pixel_to_world
from icemap.evaluate.truth import ICE_TYPES, rle_decode, rle_encode
from icemap.sim.anomalies import AnomalySpec, default_anomalies
from icemap.sim.mission import (
    MissionParams,
    mission_to_pixel,
    mission_to_xy,
    pixel_to_mission,
    trajectory,
)
from icemap.sim.render import Camera, View, world_affine
from icemap.sim.truth import frame_truth
from icemap.sim.world import build_world

SIZE = (480, 270)
# a small world: a 12 m x 6 m rectangle with one anomaly of each colour class and kind
SPECS = [
    AnomalySpec(1, "algae", "green", 2.0, 0.2, 1.2),
    AnomalySpec(2, "sponge", "yellow", 4.0, -0.3, 0.35),
    AnomalySpec(3, "sponge", "purple", 5.0, 0.4, 0.35),
    AnomalySpec(4, "anemone", "pink", 6.0, -0.2, 0.3),
    AnomalySpec(5, "shrimp", "orange", 7.0, 0.3, 0.32, 30),
    AnomalySpec(6, "sea-slug", "orange-yellow", 8.0, -0.4, 0.42),
    AnomalySpec(7, "white-feature", "white", 9.0, 0.0, 0.45),
    AnomalySpec(8, "hole", "black", 10.0, 0.5, 0.5),
    AnomalySpec(9, "crack", "ice", 12.3, -2.0, 2.0, 80),
    AnomalySpec(10, "deformation", "ice", 11.5, -4.5, 1.2),
]
PARAMS = MissionParams(frames=40, width_px=SIZE[0], height_px=SIZE[1], rect_w_m=12.0,
                       rect_h_m=6.0, seed=3)


@pytest.fixture(scope="module")
def world():
    return build_world(PARAMS, SPECS)


def views(params=PARAMS):
    tr = trajectory(params)
    for i in range(len(tr)):
        yield i, View(float(tr.a[i]), float(tr.b[i]), float(tr.range_m[i]),
                      float(tr.footprint_w_m[i]), float(tr.footprint_h_m[i]))


def test_trajectory_is_a_closed_rectangle_at_constant_heading():
    tr = trajectory(MissionParams(frames=61, rect_w_m=10, rect_h_m=5))
    assert (tr.x[0], tr.y[0]) == (0.0, 0.0)
    assert tr.x[-1] == pytest.approx(0.0, abs=1e-9) and tr.y[-1] == pytest.approx(0.0, abs=1e-9)
    assert tr.x.max() == pytest.approx(10) and tr.y.min() == pytest.approx(-5)
    assert np.all(tr.heading_deg == 0.0)
    assert np.all(np.abs(tr.range_m - 4.0) <= 0.4 + 1e-9)
    np.testing.assert_allclose(tr.footprint_w_m, 2 * tr.range_m * np.tan(np.radians(40)))
    np.testing.assert_allclose(tr.footprint_h_m, 2 * tr.range_m * np.tan(np.radians(25)))


def test_a_hover_holds_the_pose_and_range_where_asked_and_flies_the_path_in_the_rest():
    plain = trajectory(MissionParams(frames=61, rect_w_m=10, rect_h_m=5))
    tr = trajectory(MissionParams(frames=61, rect_w_m=10, rect_h_m=5, hover_s=2.0,
                                  hover_at=0.41))
    moved = np.hypot(np.diff(tr.a), np.diff(tr.b)) > 0
    still = np.flatnonzero(~moved)
    # 2 s at 10 fps: 20 frames at one pose (19 steps of none), all in a row
    assert len(still) == 19 and np.ptp(still) == 18
    at = still[0]
    # 0.41 of the way round the 10 x 5 m rectangle (12.3 m of 30): 2.3 m down its right side
    assert (tr.a[at], tr.b[at]) == (pytest.approx(10.0), pytest.approx(-2.3))
    assert np.ptp(tr.range_m[at:at + 20]) == 0.0 and np.ptp(tr.range_m) > 0
    assert (tr.x[-1], tr.y[-1]) == (pytest.approx(0.0, abs=1e-9), pytest.approx(0.0, abs=1e-9))
    assert len(tr) == len(plain) == 61


@pytest.mark.parametrize("heading", [0.0, 37.0, 270.0])
def test_pixel_mapping_is_spec2_as_the_analysis_computes_it(heading):
    u = np.array([0, 640, 1279, 17, 333])
    v = np.array([0, 360, 719, 700, 5])
    a0, b0, rng = 3.0, -2.0, 4.2
    fw, fh = 2 * rng * np.tan(np.radians(40)), 2 * rng * np.tan(np.radians(25))
    pa, pb = pixel_to_mission(u, v, a=a0, b=b0, footprint_w=fw, footprint_h=fh,
                              size=(1280, 720))
    x, y = mission_to_xy(pa, pb, heading)
    vx, vy = mission_to_xy(a0, b0, heading)
    ex, ey = pixel_to_world(u, v, width=1280, height=720, x=vx, y=vy, heading_deg=heading,
                            range_m=rng, camera=CameraParams())
    np.testing.assert_allclose(x, ex, atol=1e-9)
    np.testing.assert_allclose(y, ey, atol=1e-9)
    uu, vv = mission_to_pixel(pa, pb, a=a0, b=b0, footprint_w=fw, footprint_h=fh,
                              size=(1280, 720))
    np.testing.assert_allclose(uu, u, atol=1e-9)
    np.testing.assert_allclose(vv, v, atol=1e-9)


def test_frame_crop_is_the_pixel_mapping(world):
    view = View(5.0, -1.0, 4.1, 6.9, 3.8)
    m = world_affine(world, view, SIZE)
    u = np.array([0.0, 239.0, 479.0, 100.0])
    v = np.array([0.0, 135.0, 269.0, 200.0])
    col = m[0, 0] * u + m[0, 1] * v + m[0, 2]
    row = m[1, 0] * u + m[1, 1] * v + m[1, 2]
    pa, pb = pixel_to_mission(u, v, a=view.a, b=view.b, footprint_w=view.footprint_w,
                              footprint_h=view.footprint_h, size=SIZE)
    np.testing.assert_allclose(world.a_min + col * world.res, pa, atol=1e-9)
    np.testing.assert_allclose(world.b_max - row * world.res, pb, atol=1e-9)


def test_world_is_deterministic_per_seed(world):
    again = build_world(PARAMS, SPECS)
    assert np.array_equal(again.bgr, world.bgr) and np.array_equal(again.ids, world.ids)
    other = build_world(MissionParams(**{**PARAMS.__dict__, "seed": 4}), SPECS)
    assert not np.array_equal(other.bgr, world.bgr)


def test_every_anomaly_is_placed_with_its_record(world):
    assert [a["id"] for a in world.anomalies] == [s.id for s in SPECS]
    for spec, rec in zip(SPECS, world.anomalies):
        assert rec["kind"] == spec.kind and rec["color_class"] == spec.color_class
        assert rec["world_px"] == np.count_nonzero(world.ids == spec.id)
        assert rec["ice_type"] in ICE_TYPES
        outline = np.asarray(rec["outline_xy"])
        assert outline.shape[1] == 2 and len(outline) >= 3
        # the outline surrounds the anomaly's centre, within its size
        assert np.all(np.hypot(outline[:, 0] - rec["x"], outline[:, 1] - rec["y"])
                      <= spec.size_m)


def test_default_mission_has_the_papers_24_anomalies_20_non_blue():
    specs = default_anomalies()
    assert len(specs) == 24
    assert sum(s.color_class == "non-blue" for s in specs) == 20
    assert {s.kind for s in specs} >= {"algae", "sponge", "anemone", "shrimp", "sea-slug",
                                       "crack", "hole", "deformation", "white-feature"}
    assert sum(s.kind == "sponge" and s.color == "yellow" and 21 < s.a < 23 for s in specs) == 5


@given(st.integers(1, 7).flatmap(
    lambda w: st.lists(st.lists(st.booleans(), min_size=w, max_size=w), min_size=1, max_size=9)))
@settings(max_examples=60, deadline=None)
def test_rle_round_trip(rows):
    mask = np.array(rows, bool)
    runs = rle_encode(mask)
    assert sum(runs) == mask.size and all(r >= 0 for r in runs)
    assert np.array_equal(rle_decode(runs, mask.shape), mask)


def test_truth_is_the_rendered_pixels(world):
    """Boxes in the frame, RLE = the label mask, non-ice fraction = the masks', hue classes."""
    cam = Camera(world, SIZE, seed=PARAMS.seed)
    by_id = {a["id"]: a for a in world.anomalies}
    n_frame_px = SIZE[0] * SIZE[1]
    seen = {}
    for i, view in views():
        frame = cam.render(view, i)
        ice, ids = cam.labels(view)
        px_area = view.footprint_w / SIZE[0] * view.footprint_h / SIZE[1]
        truth = frame_truth(ice, ids, anomalies=by_id, px_area_m2=px_area,
                            world_cell_m2=world.res ** 2)
        assert truth["ice_type"] in ICE_TYPES
        assert sum(truth["ice_fractions"].values()) == pytest.approx(1.0, abs=1e-4)
        hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
        chroma = (hsv[..., 1] >= 40) & (hsv[..., 2] >= 40)
        nonice = chroma & ((hsv[..., 0] < 82) | (hsv[..., 0] > 151))
        nonblue_px = 0
        for a in truth["anomalies"]:
            x0, y0, x1, y1 = a["box"]
            assert 0 <= x0 < x1 <= SIZE[0] and 0 <= y0 < y1 <= SIZE[1]
            mask = np.zeros(ids.shape, bool)
            mask[y0:y1, x0:x1] = rle_decode(a["rle"], (y1 - y0, x1 - x0))
            assert np.array_equal(mask, ids == a["id"])
            assert a["visible_px"] == mask.sum()
            assert 0 < a["visible_fraction"] <= 1
            cls = by_id[a["id"]]["color_class"]
            if cls == "non-blue":
                nonblue_px += a["visible_px"]
            s = seen.setdefault(a["id"], [0, 0])
            s[0] += int(nonice[mask].sum())
            s[1] += int(mask.sum())
        assert truth["nonice_fraction"] == pytest.approx(nonblue_px / n_frame_px, abs=1e-6)
    assert set(seen) == {s.id for s in SPECS}, "the path sees every anomaly"
    for aid, (n_nonice, n) in seen.items():
        share = n_nonice / n
        if by_id[aid]["color_class"] == "non-blue":
            assert share >= 0.8, (by_id[aid]["kind"], share)
        else:
            assert share <= 0.02, (by_id[aid]["kind"], share)


def test_visible_fraction_of_a_fully_visible_anomaly_is_one(world):
    """Sponge 2 at (4, -0.3) seen from straight below is wholly in view."""
    cam = Camera(world, SIZE)
    view = View(4.0, -0.3, 4.0, 6.71, 3.73)
    ice, ids = cam.labels(view)
    truth = frame_truth(ice, ids, anomalies={a["id"]: a for a in world.anomalies},
                        px_area_m2=6.71 / SIZE[0] * 3.73 / SIZE[1], world_cell_m2=world.res ** 2)
    sponge = next(a for a in truth["anomalies"] if a["id"] == 2)
    assert sponge["visible_fraction"] == pytest.approx(1.0, abs=0.08)
    x0, y0, x1, y1 = sponge["box"]
    assert abs((x0 + x1) / 2 - SIZE[0] / 2) < 3 and abs((y0 + y1) / 2 - SIZE[1] / 2) < 3


def test_plain_ice_is_blue(world):
    """Ice without anomalies stays in the blue band (few false colour pixels)."""
    cam = Camera(world, SIZE)
    for i, view in list(views())[::5]:
        frame = cam.render(view, i)
        _, ids = cam.labels(view)
        hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
        chroma = (hsv[..., 1] >= 40) & (hsv[..., 2] >= 40)
        nonice = chroma & ((hsv[..., 0] < 82) | (hsv[..., 0] > 151)) & (ids == 0)
        assert nonice.mean() < 0.001


def test_vehicle_mask_hides_anomalies_and_is_drawn(world):
    cam = Camera(world, SIZE, vehicle=True)
    assert cam.valid is not None and 0.02 < (~cam.valid).mean() < 0.2
    _, view = next(views())
    frame = cam.render(view, 0)
    _, ids = cam.labels(view)
    assert np.all(ids[~cam.valid] == 0)
    assert frame[~cam.valid].std() > 10  # the part's own colours, not ice
