"""The adaptive method: static mask, flat field, scene kinds, novelty, single images, the model's
round trip. Frames are built here with answers known by construction."""

import io
from dataclasses import replace

import cv2
import numpy as np
import pytest

from icemap.config import AdaptiveParams
from icemap.core.adaptive import (BackgroundModel, adaptive_anomalies, colour_novelty_pct,
                                  fit_background, scene_kind)
from icemap.core.adaptive._model import CellGrid, cell_lines, cell_shading
from icemap.core.adaptive._regions import Region, join_flanks
from icemap.errors import InputError

H, W = 180, 320
ICE = np.array([190, 120, 40], np.float32)  # BGR blue ice


def _ice_world(seed=0, size=(H, 4 * W), amplitude=15.0, scale=3.0):
    """A wide strip of textured blue ice the camera slides along (float32 BGR)."""
    rng = np.random.default_rng(seed)
    h, w = size
    m = int(4 * scale)  # the blur's reach: cut off the margin it reflects into
    noise = cv2.GaussianBlur(rng.normal(0, 1, (h + 2 * m, w + 2 * m)).astype(np.float32),
                             (0, 0), scale)[m:-m, m:-m]
    noise *= amplitude / noise.std()
    return ICE[None, None, :] + noise[..., None] * np.array([1.0, 0.8, 0.5], np.float32)


def _view(world, x):
    return np.clip(world[:, x:x + W], 0, 255).astype(np.uint8)


def _clip(n=30, step=24, seed=0, world=None):
    world = _ice_world(seed) if world is None else world
    return [_view(world, i * step) for i in range(n)]


def _with_overlays(frames, animal=True):
    out = []
    for i, f in enumerate(frames):
        f = f.copy()
        cv2.putText(f, "ICEFIN 12:00:00", (10, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (255, 255, 255), 1, cv2.LINE_AA)
        f[140:, 260:] = (90, 90, 90)                       # a grey vehicle part
        f[150:160, 270:300] = (40, 140, 240)               # with an orange cap
        if animal:                                          # an orange animal swims across
            cv2.circle(f, (30 + 8 * i, 100), 9, (30, 110, 230), -1)
        out.append(f)
    return out


@pytest.mark.slow
def test_static_mask_finds_text_and_vehicle_part_but_not_a_moving_animal():
    frames = _with_overlays(_clip())
    model = fit_background(frames)
    static = ~model.static_mask
    text = np.zeros((H, W), bool)
    cv2.putText(text.view(np.uint8), "ICEFIN 12:00:00", (10, 20), cv2.FONT_HERSHEY_SIMPLEX,
                0.5, 1, 1, cv2.LINE_AA)
    assert static[text].mean() > 0.9                     # the text strokes
    assert static[145:, 265:].mean() > 0.95               # the vehicle part
    assert not static[85:116, 20:280].any()               # the animal's path
    assert static.mean() < 0.12                           # little else
    # The animal is still found, and nothing is found on the masked overlays.
    found = adaptive_anomalies(frames[15], model=model).detections
    assert any(d.x0 <= 30 + 8 * 15 <= d.x1 and d.y0 <= 100 <= d.y1 for d in found)
    assert not any(d.x1 > 255 and d.y1 > 135 for d in found)
    assert not any(d.y0 < 25 and d.y1 < 30 for d in found)


@pytest.mark.slow
def test_caption_appearing_part_way_is_masked():
    frames = _clip(n=30)
    for f in frames[18:]:
        cv2.putText(f, "SAMPLE 7", (150, 170), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255),
                    1, cv2.LINE_AA)
    static = ~fit_background(frames).static_mask
    caption = np.zeros((H, W), np.uint8)
    cv2.putText(caption, "SAMPLE 7", (150, 170), cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1, 1,
                cv2.LINE_AA)
    assert static[caption != 0].mean() > 0.8


def test_a_defective_row_that_follows_the_scene_is_masked():
    # A camera's last row tinted red (a sensor or encoder defect, as on the WARM buoys): it
    # follows the scene's brightness, so it is never steady, but its offset from the rows
    # beside it is the same in every frame.
    gains = 0.6 + 0.8 * np.random.default_rng(1).random(30)          # the daylight varies
    frames = [np.clip(f * g, 0, 255).astype(np.uint8) for f, g in zip(_clip(n=30), gains)]
    for f in frames:
        f[-1, :, 2] = np.clip(f[-1, :, 2].astype(np.int16) + 80, 0, 255).astype(np.uint8)
    model = fit_background(frames)
    static = ~model.static_mask
    assert static[-1].mean() > 0.95
    # nothing above the row and its margin (2 px, and the pixel its fixed slope reaches)
    assert static[:-4].mean() < 0.001
    assert not any(d.y1 >= H - 2 for d in adaptive_anomalies(frames[9], model=model).detections)


def _rod(alpha_core=1.0, sigma=2.5):
    """(H, W) float32 opacity of an out-of-focus rod hanging into the view (a buoy's instrument
    string): a thick dark part from the bottom edge, a thin faint end, both blurred."""
    a = np.zeros((H, W), np.float32)
    cv2.line(a, (250, H + 5), (190, 100), 1.0, 9)
    cv2.line(a, (190, 100), (165, 65), 0.5, 3)      # the thin end, half as opaque
    return alpha_core * cv2.GaussianBlur(a, (0, 0), sigma)


def test_an_out_of_focus_rod_is_masked_with_its_blurred_edge_and_faint_end():
    # Its dark core is steady; its blurred edge mixes the rod and the scene, so it follows the
    # scene's brightness (never steady), but its slope is there in every frame.
    gains = 0.6 + 0.8 * np.random.default_rng(2).random(30)          # the daylight varies
    alpha = _rod()[..., None]
    frames = [np.clip((f * g) * (1 - alpha) + 10.0 * alpha, 0, 255).astype(np.uint8)
              for f, g in zip(_clip(n=30), gains)]
    model = fit_background(frames)
    static = ~model.static_mask
    rod = alpha[..., 0] > 0.1
    assert static[rod].mean() > 0.97                      # core, edge and thin end
    far = cv2.dilate(rod.astype(np.uint8), np.ones((21, 21), np.uint8)) == 0
    assert static[far].mean() < 0.001                     # nothing else
    for i in (5, 17, 26):
        assert not any(d.x1 > 150 and d.y1 > 55 and d.x0 < 260 for d in
                       adaptive_anomalies(frames[i], model=model).detections)


def test_an_object_in_every_sampled_frame_is_not_explained_as_a_tail_of_the_background():
    # The camera drifts slowly past a pale pink coral that stays in view the whole clip and
    # covers ~8 % of each frame: it fills the typical frame's tail, but it is a second colour
    # cloud, fewer cells than a mode needs, not a heavy tail of the ice.
    world = _ice_world(seed=3)
    coral = np.zeros(world.shape[:2], np.uint8)
    cv2.ellipse(coral, (2 * W - 200, 90), (22, 60), 0, 0, 360, 1, -1)
    world[coral == 1] += np.array([170, 150, 225], np.float32) - ICE  # textured like the ice
    frames = [_view(world, 150 + 8 * i) for i in range(30)]
    model = fit_background(frames)
    for i in (3, 15, 27):
        x = 290 - 8 * i                                  # the coral's centre in frame i
        found = adaptive_anomalies(frames[i], model=model).detections
        assert any(d.x0 <= x <= d.x1 and d.y0 <= 90 <= d.y1 for d in found)
        assert all(d.x0 >= x - 30 and d.x1 <= x + 30 for d in found)


def test_a_dark_clip_lit_only_at_one_edge_gets_a_finite_model():
    # A lamp lights only the bottom quarter; the rest is black water. The flat field's
    # polynomial, fitted on the lit band, is extrapolated over the black: it overflowed to inf
    # and the model to NaN, and a white patch in the lit band came out as one frame-wide box.
    world = _ice_world(seed=4) * 0.5
    rows = np.arange(H)[:, None, None]
    lamp = np.clip((rows - 0.75 * H) / (0.25 * H), 0, 1) ** 2
    frames = [np.clip(_view(world, 30 * i) * lamp + 1, 0, 255).astype(np.uint8)
              for i in range(20)]
    model = fit_background(frames)
    assert np.isfinite(model.flat_field).all() and np.isfinite(model.kind_centres).all()
    frame = frames[5].copy()
    frame[160:172, 150:166] = 235                          # a white patch in the lit band
    found = adaptive_anomalies(frame, model=model).detections
    assert len(found) == 1
    assert found[0].x0 <= 150 and found[0].x1 >= 166 and found[0].y0 <= 160
    assert found[0].x1 - found[0].x0 < 40 and found[0].y1 - found[0].y0 < 40


@pytest.mark.slow
def test_a_still_scene_gets_no_static_mask():
    # Nothing moves between the sampled frames: nothing tells overlay from scene.
    frame = _clip(n=1)[0]
    cv2.circle(frame, (100, 90), 12, (30, 110, 230), -1)
    model = fit_background([frame] * 10)
    assert model.static_mask.all()


@pytest.mark.slow
def test_flat_field_recovers_a_vignette():
    y, x = np.mgrid[0:H, 0:W]
    r2 = ((x - W / 2) / (W / 2)) ** 2 + ((y - H / 2) / (H / 2)) ** 2
    vignette = (1.0 - 0.15 * r2).astype(np.float32)          # 30 % darker corners
    world = _ice_world(seed=1, amplitude=15.0)
    frames = [np.clip(world[:, i * 30:i * 30 + W] * vignette[..., None], 0, 255)
              .astype(np.uint8) for i in range(30)]
    model = fit_background(frames)
    gh, gw = model.grid
    truth = cv2.resize(vignette, (gw, gh), interpolation=cv2.INTER_AREA)
    truth /= truth.mean()
    for ch in range(3):
        assert np.abs(model.flat_field[..., ch] / truth - 1).max() < 0.03
    # After the correction the corners are not darker than the centre: no detections there.
    assert adaptive_anomalies(frames[10], model=model).detections == ()


@pytest.mark.slow
def test_slow_change_of_ice_colour_is_a_change_of_kind_not_detections():
    world = _ice_world(seed=2, size=(H, 60 * 12 + W))
    green = np.array([90, 150, 60], np.float32)
    frames = []
    for i in range(60):  # blue ice turns green over the run, a little each frame
        t = i / 59
        f = world[:, i * 12:i * 12 + W] - ICE + (1 - t) * ICE + t * green
        frames.append(np.clip(f, 0, 255).astype(np.uint8))
    model = fit_background(frames[::2])
    results = [adaptive_anomalies(f, model=model) for f in frames]
    kinds = [r.scene_kind for r in results]
    assert kinds[0] != kinds[-1]
    changes = sum(a != b for a, b in zip(kinds, kinds[1:]))
    assert changes <= model.n_kinds                   # kinds follow the drift, no flicker
    assert sum(bool(r.detections) for r in results) <= 3
    # The reference stays the run's blue: the colour novelty ranks frames by greenness.
    novelty = [r.colour_novelty_pct for r in results]
    assert novelty[-1] > 50 and novelty[0] < 5
    assert np.corrcoef(np.arange(60), novelty)[0, 1] > 0.8


@pytest.mark.parametrize("colour, reason", [((245, 245, 245), "brightness"),
                                            ((255, 255, 255), "brightness"),   # clipped
                                            ((10, 10, 10), "brightness")])
@pytest.mark.slow
def test_white_and_black_features_on_smooth_ice(colour, reason):
    world = _ice_world(seed=3, amplitude=4.0, scale=8.0)          # smooth first-year ice
    frames = _clip(world=world)
    model = fit_background(frames)
    frame = frames[7].copy()
    cv2.circle(frame, (200, 80), 10, colour, -1)
    found = adaptive_anomalies(frame, model=model).detections
    assert len(found) == 1
    d = found[0]
    assert d.x0 <= 200 <= d.x1 and d.y0 <= 80 <= d.y1
    assert 0 < d.score <= 1 and reason in d.extra["reason"]
    assert adaptive_anomalies(frames[7], model=model).detections == ()


def _smooth_ice_model():
    world = _ice_world(seed=3, amplitude=4.0, scale=8.0)          # smooth first-year ice
    frames = _clip(world=world)
    return frames, fit_background(frames)


def test_bubbles_and_specks_are_not_objects_but_a_white_patch_is():
    frames, model = _smooth_ice_model()
    frame = frames[7].copy()
    rng = np.random.default_rng(5)
    for x, y in zip(rng.integers(10, 310, 60), rng.integers(10, 170, 60)):
        cv2.circle(frame, (int(x), int(y)), 1, (235, 235, 230), -1)   # marine snow, grains
    for x, y in ((60, 50), (150, 120), (250, 40)):
        cv2.circle(frame, (x, y), 9, (240, 240, 235), 1)              # bubbles: lit rims
    assert adaptive_anomalies(frame, model=model).detections == ()
    cv2.circle(frame, (200, 100), 10, (245, 245, 245), -1)            # a white patch
    found = adaptive_anomalies(frame, model=model).detections
    assert len(found) == 1
    assert found[0].x0 <= 200 <= found[0].x1 and found[0].y0 <= 100 <= found[0].y1


def test_a_change_of_exposure_is_not_a_change_of_scene():
    frames, model = _smooth_ice_model()
    brighter = np.clip(frames[7].astype(np.float32) * 1.3, 0, 255).astype(np.uint8)
    result = adaptive_anomalies(brighter, model=model)
    assert result.detections == ()
    assert result.scene_kind == adaptive_anomalies(frames[7], model=model).scene_kind
    # without exposure normalisation the whole frame is brighter than the background
    fixed = AdaptiveParams(exposure_gain_max=1.0)
    model = fit_background(frames, params=fixed)
    assert adaptive_anomalies(frames[7], model=model, params=fixed).detections == ()
    assert len(adaptive_anomalies(brighter, model=model, params=fixed).detections) == 1


def test_a_bump_in_smooth_ice_is_found_by_its_shading():
    frames, model = _smooth_ice_model()
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    dx, dy, sigma = xx - 200, yy - 90, 15.0
    bump = np.exp(-(dx ** 2 + dy ** 2) / (2 * sigma ** 2))
    slope = -(dx + dy) / sigma * bump          # lit from the upper left: one flank lighter
    frame = np.clip(frames[7] * (1 + 0.2 * slope)[..., None], 0, 255).astype(np.uint8)
    found = adaptive_anomalies(frame, model=model).detections
    assert found and all(d.extra["reason"] == "texture" for d in found)
    assert all(d.x0 <= 200 + 2 * sigma and d.x1 >= 200 - 2 * sigma for d in found)
    assert all(d.y0 <= 90 + 2 * sigma and d.y1 >= 90 - 2 * sigma for d in found)
    # without the shading cue the bump has neither colour nor fine texture of its own
    flat = AdaptiveParams(shading_floor=10.0)
    model = fit_background(frames, params=flat)
    assert adaptive_anomalies(frame, model=model, params=flat).detections == ()


def test_the_flanks_of_one_relief_are_one_detection():
    # a dome lit from the left: a lit flank (x 10-20) and a shaded flank (x 26-36), 10 cells
    # wide with a 6-cell crest between them, both found by their shading alone
    lit = Region((10, 40, 20, 70), 15.0, 55.0, 200, 3.0, "texture", True)
    shaded = Region((26, 42, 36, 72), 31.0, 57.0, 100, 4.0, "brightness+texture", True)
    (dome,) = join_flanks([lit, shaded])
    assert dome.box == (10, 40, 36, 72) and dome.area == 300 and dome.peak == 4.0
    assert dome.cx == pytest.approx((15 * 200 + 31 * 100) / 300)
    assert dome.reason == "brightness+texture"
    # a gap as wide as the narrower flank: two reliefs
    apart = shaded._replace(box=(30, 42, 40, 72))
    assert len(join_flanks([lit, apart])) == 2
    # an object with a core of its own (a sponge) is never joined to a flank beside it
    sponge = shaded._replace(flank=False)
    assert sorted(r.flank for r in join_flanks([lit, sponge])) == [False, True]


def test_a_slow_residue_of_illumination_is_not_an_object():
    frames, model = _smooth_ice_model()
    yy, xx = np.mgrid[0:H, 0:W]
    ramp = 1.0 + 0.25 * np.clip(1 - np.hypot(xx - W, yy) / 200.0, 0, 1)  # a lamp's corner
    lit = np.clip(frames[7] * ramp[..., None], 0, 255).astype(np.uint8)
    assert adaptive_anomalies(lit, model=model).detections == ()
    # it does rise above the threshold: only its share of cells above it tells it apart
    every = AdaptiveParams(fringe_cells=64)
    assert len(adaptive_anomalies(lit, model=model, params=every).detections) == 1


def test_colour_novelty_counts_what_is_yellower_than_the_clean_ice():
    # Algae and sediment absorb blue first: a cell yellower (higher b*) than the reference
    # explains is novel colour; a bluer one (clearer ice, open water) is not.
    frames, model = _smooth_ice_model()
    frame = frames[7].astype(np.float32)
    assert colour_novelty_pct(frames[7], model=model) < 1.0
    greener, bluer = frame.copy(), frame.copy()
    greener[:, :W // 2] = (90, 150, 60)               # the left half green (b* far above)
    bluer[:, :W // 2] += (60, 0, -40)                 # the left half a deeper blue
    greener, bluer = (np.clip(f, 0, 255).astype(np.uint8) for f in (greener, bluer))
    assert 49.0 <= colour_novelty_pct(greener, model=model) <= 51.0
    assert colour_novelty_pct(bluer, model=model) < 1.0


def test_the_edge_of_a_mask_is_no_shading():
    # Burned-in title on smooth ice, masked; the lamp lights the top of the frame. The masked
    # cells must not stand for the frame's median lightness (a step at the mask's edge, a
    # "bump" all along it) nor lend the glyphs' texture to the cells beside them.
    world = _ice_world(seed=3, amplitude=4.0, scale=8.0)
    mask = np.ones((H, W), np.uint8)
    mask[4:30, 4:204] = 0

    def title(f):
        f = f.copy()
        for colour, thickness in (((0, 0, 0), 4), ((255, 255, 255), 2)):  # outlined text
            cv2.putText(f, "AUV-2 DIVE 07", (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, colour,
                        thickness, cv2.LINE_AA)
        return f

    frames = [title(f) for f in _clip(world=world)]
    model = fit_background(frames, mask=mask)
    yy = np.mgrid[0:H, 0:W][0]
    ramp = 1.0 + 0.15 * np.clip(1 - yy / 90.0, 0, 1)            # lighter towards the top
    lit = title(np.clip(frames[7] * ramp[..., None], 0, 255).astype(np.uint8))
    assert adaptive_anomalies(lit, model=model, mask=mask).detections == ()
    # a white patch just below the title is still found, and alone
    cv2.circle(lit, (120, 44), 9, (245, 245, 245), -1)
    found = adaptive_anomalies(lit, model=model, mask=mask).detections
    assert len(found) == 1
    assert found[0].x0 <= 120 <= found[0].x1 and found[0].y0 <= 44 <= found[0].y1


def test_a_single_image_is_its_own_background():
    frame = _clip(n=1)[0]
    cv2.circle(frame, (120, 60), 10, (20, 200, 230), -1)          # a yellow sponge
    model = fit_background([frame])
    assert model.static_mask is None and model.n_kinds == 1 and model.n_sample == 1
    result = adaptive_anomalies(frame, model=model)
    assert [d.extra["reason"].split("+")[0] for d in result.detections] == ["colour"]
    d = result.detections[0]
    assert d.x0 <= 120 <= d.x1 and d.y0 <= 60 <= d.y1
    assert result.colour_novelty_pct > 0 and result.scene_kind == 0


def _water(seed, colour=(150, 110, 30)):
    """A still of open water (or ``colour``: sand): darker with depth, soft blotches of light."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    gain = 1.0 - 0.35 * yy / H + 0.1 * np.sin(3 * xx / W)
    img = np.array(colour, np.float32) * gain[..., None]
    blotch = cv2.GaussianBlur(rng.normal(0, 12, (H, W)).astype(np.float32), (0, 0), 6)
    return img + blotch[..., None] + rng.normal(0, 3, (H, W, 3))


def _salient(img, share, colour, centre, seed):
    """A textured elliptic animal of ``share`` of the still; returns the still and its box."""
    rng = np.random.default_rng(seed)
    a = np.sqrt(share * H * W / np.pi * 1.8)
    m = np.zeros((H, W), np.uint8)
    cv2.ellipse(m, centre, (int(a), int(a / 1.8)), 10, 0, 360, 1, -1)
    tex = cv2.GaussianBlur(rng.normal(0, 25, (H, W)).astype(np.float32), (0, 0), 1)
    soft = cv2.GaussianBlur(m.astype(np.float32), (0, 0), 1)[..., None]
    img = img * (1 - soft) + (np.float32(colour) + tex[..., None]) * soft
    ys, xs = np.nonzero(m)
    return np.clip(img, 0, 255).astype(np.uint8), (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)


def _inside(d, box):
    """Share of the detection's box inside ``box``."""
    ix = max(0, min(d.x1, box[2]) - max(d.x0, box[0]))
    iy = max(0, min(d.y1, box[3]) - max(d.y0, box[1]))
    return ix * iy / ((d.x1 - d.x0) * (d.y1 - d.y0))


STILL_ANIMALS = [((60, 120, 200), 0.25), ((90, 90, 95), 0.2), ((220, 225, 230), 0.15),
                 ((30, 35, 40), 0.25), ((60, 120, 200), 0.03)]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_a_still_finds_an_animal_up_to_a_quarter_of_it_and_an_empty_still_nothing(seed):
    # An orange fish, a grey robot, a white diver, a dark one, a small fish: each analysed
    # alone is its own background; learnt from the whole still, a quarter of it was background.
    rng = np.random.default_rng(seed)
    for i, (colour, share) in enumerate(STILL_ANIMALS):
        centre = (int(W * rng.uniform(0.4, 0.6)), int(H * rng.uniform(0.4, 0.6)))
        still, box = _salient(_water(10 * seed + i), share, colour, centre, i)
        result = adaptive_anomalies(still, model=fit_background([still]))
        on = [_inside(d, box) >= 0.3 for d in result.detections]
        assert on and all(on), (colour, share, box, result.detections)
    empty = np.clip(_water(seed + 100), 0, 255).astype(np.uint8)
    assert adaptive_anomalies(empty, model=fit_background([empty])).detections == ()
    ice = _clip(n=1, seed=seed)[0]
    assert adaptive_anomalies(ice, model=fit_background([ice])).detections == ()


@pytest.mark.slow
def test_a_folder_of_unlike_stills_learns_each_from_its_border():
    # Water, sand and green ice (a kind each): each animal is found in its own still.
    stills, boxes = [], []
    backs = [_water(0), _water(1, colour=(90, 140, 170)), _water(2, colour=(70, 150, 100))]
    for i, ((colour, share), back) in enumerate(zip(STILL_ANIMALS[:3], backs)):
        still, box = _salient(back, share, colour, (W // 2, H // 2), i)
        stills.append(still)
        boxes.append(box)
    model = fit_background(stills)
    assert model.n_kinds == 3
    for still, box in zip(stills, boxes):
        on = [_inside(d, box) >= 0.3 for d in adaptive_anomalies(still, model=model).detections]
        assert on and all(on)


def test_sensitivity_trades_recall_for_precision():
    frame = _clip(n=1)[0]
    cv2.circle(frame, (120, 60), 10, (150, 140, 70), -1)           # faintly greener ice
    model = fit_background([_clip(n=1)[0]])
    low = adaptive_anomalies(frame, model=model, params=AdaptiveParams(sensitivity=0.3))
    high = adaptive_anomalies(frame, model=model, params=AdaptiveParams(sensitivity=3.0))
    assert len(low.detections) <= len(high.detections)
    assert low.colour_novelty_pct <= high.colour_novelty_pct


@pytest.mark.slow
def test_model_round_trip_gives_identical_results():
    frames = _with_overlays(_clip(n=12))
    model = fit_background(frames)
    buf = io.BytesIO()
    np.savez(buf, **model.to_arrays())
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as arrays:
        again = BackgroundModel.from_arrays(arrays)
    assert again.describe() == model.describe()
    for f in frames[::3]:
        assert adaptive_anomalies(f, model=again) == adaptive_anomalies(f, model=model)
    assert scene_kind(frames[0], model=again) == scene_kind(frames[0], model=model)
    assert colour_novelty_pct(frames[0], model=again) == colour_novelty_pct(frames[0],
                                                                            model=model)


@pytest.mark.slow
def test_fit_is_deterministic_and_results_do_not_depend_on_other_frames():
    frames = _with_overlays(_clip(n=12))
    a, b = fit_background(frames), fit_background(list(frames))
    assert all(np.array_equal(v, b.to_arrays()[k]) for k, v in a.to_arrays().items())
    first = adaptive_anomalies(frames[5], model=a)
    for f in frames:
        adaptive_anomalies(f, model=a)
    assert adaptive_anomalies(frames[5], model=a) == first


def test_errors_say_what_is_wrong():
    with pytest.raises(InputError, match="at least one frame"):
        fit_background([])
    with pytest.raises(InputError, match=r"frames\[1\] has shape"):
        fit_background([np.zeros((10, 10, 3), np.uint8), np.zeros((10, 12, 3), np.uint8)])
    model = fit_background([np.full((10, 10, 3), 100, np.uint8)])
    with pytest.raises(InputError, match="fitted on 10x10 frames"):
        adaptive_anomalies(np.zeros((12, 10, 3), np.uint8), model=model)
    with pytest.raises(InputError, match="lacks 'mode_mean'"):
        BackgroundModel.from_arrays({k: v for k, v in model.to_arrays().items()
                                     if k != "mode_mean"})


def test_analyze_frame_runs_adaptive_as_a_registered_method():
    from icemap.config import AnalysisConfig
    from icemap.core.frame import analyze_frame

    frames = _clip(n=12)
    frame = frames[5].copy()
    cv2.circle(frame, (120, 60), 10, (20, 200, 230), -1)          # a yellow sponge
    config = AnalysisConfig().with_values(pipeline__methods=["points", "adaptive"])
    model = fit_background(frames)
    result = analyze_frame(frame, config=config, model=model)
    alone = adaptive_anomalies(frame, model=model)
    assert result.detections["adaptive"] == alone.detections and alone.detections
    assert result.values == dict(colour_novelty_pct=alone.colour_novelty_pct,
                                 texture_novelty=alone.texture_novelty,
                                 scene_kind=alone.scene_kind)
    # Without a model the frame is its own background (a single image).
    single = analyze_frame(frame, config=config)
    assert single.detections["adaptive"] == adaptive_anomalies(
        frame, model=fit_background([frame])).detections


def test_a_bubble_finer_than_the_grid_is_a_ring_but_a_white_patch_is_not():
    # 4-px cells (a 720p frame's): a bubble's 2-px rim and clear middle are finer than a cell.
    coarse = AdaptiveParams(grid_width=80)
    world = _ice_world(seed=3, amplitude=4.0, scale=8.0)
    frames = _clip(world=world)
    model = fit_background(frames, params=coarse)
    frame = frames[7].copy()
    cv2.circle(frame, (80, 90), 12, (240, 240, 235), 2)               # a bubble
    cv2.circle(frame, (200, 4), 12, (240, 240, 235), 2)               # one cut by the edge
    assert adaptive_anomalies(frame, model=model, params=coarse).detections == ()
    cv2.circle(frame, (140, 40), 7, (240, 240, 235), 4)               # small: a thick rim
    assert adaptive_anomalies(frame, model=model, params=coarse).detections == ()
    cv2.circle(frame, (260, 110), 12, (245, 245, 245), -1)            # a white patch
    found = adaptive_anomalies(frame, model=model, params=coarse).detections
    assert len(found) == 1 and found[0].x0 <= 260 <= found[0].x1
    # a yellow sponge with dark spots encloses many small dim holes, not one middle
    cv2.circle(frame, (40, 140), 13, (40, 220, 240), -1)
    for dx, dy in ((-5, -4), (4, -5), (-4, 5), (5, 4), (0, 0)):
        cv2.circle(frame, (40 + dx, 140 + dy), 2, (30, 60, 70), -1)
    found = adaptive_anomalies(frame, model=model, params=coarse).detections
    assert len(found) == 2 and any(d.x0 <= 40 <= d.x1 and d.y0 <= 140 <= d.y1 for d in found)


def test_a_coloured_object_with_a_light_rim_is_not_a_bubble():
    frames, model = _smooth_ice_model()
    frame = frames[7].copy()
    # an orange shrimp as light as the ice, its shell lit at the edge: not a rim round ice
    ice = cv2.cvtColor(frame[80:100, 150:170].astype(np.float32) / 255, cv2.COLOR_BGR2Lab)
    orange = np.float32([[[np.median(ice[..., 0]), 30.0, 45.0]]])
    bgr = cv2.cvtColor(orange, cv2.COLOR_Lab2BGR)[0, 0] * 255
    cv2.circle(frame, (160, 90), 18, (245, 245, 245), 3)
    cv2.circle(frame, (160, 90), 16, tuple(float(v) for v in bgr), -1)
    found = adaptive_anomalies(frame, model=model).detections
    assert len(found) == 1 and found[0].x0 <= 160 <= found[0].x1


def _bloom(frames, seed=7, n=14, darker=1.0):
    """Patches of ice algae (olive green) over a third of each frame: the ice's own colour."""
    rng = np.random.default_rng(seed)
    out = []
    for f in frames:
        f = f.copy()
        for x, y in zip(rng.integers(0, W, n), rng.integers(0, H, n)):
            cv2.circle(f, (int(x), int(y)), 22, (70, 130, 80), -1)
        out.append(f)
    return out


def test_a_patch_of_a_colour_common_in_its_frame_is_background():
    world = _ice_world(seed=3, amplitude=4.0, scale=8.0)
    frames = _clip(world=world)
    frames[5:25] = _bloom(frames[5:25])                    # a bloom for two thirds of the run
    model = fit_background(frames)
    frame = frames[15].copy()
    # one patch on clear ice, darker (a thicker patch, the lamp's fall-off): novel, but of the
    # chromaticity of a third of the frame
    clear = np.zeros((H, W), np.uint8)
    cv2.circle(clear, (260, 120), 40, 1, -1)
    frame[clear > 0] = _clip(world=world)[15][clear > 0]
    patch = np.zeros((H, W), np.uint8)
    cv2.circle(patch, (260, 120), 24, 1, -1)
    frame[patch > 0] = (50, 100, 60)
    assert adaptive_anomalies(frame, model=model).detections == ()
    off = AdaptiveParams(common_share=1.0)
    assert len(adaptive_anomalies(frame, model=model, params=off).detections) == 1
    # a patch of a colour the frame shows nowhere else is an object
    cv2.circle(frame, (60, 60), 20, (40, 60, 200), -1)
    found = adaptive_anomalies(frame, model=model).detections
    assert len(found) == 1 and found[0].x0 <= 60 <= found[0].x1


def test_a_large_anomaly_in_a_few_sampled_frames_does_not_widen_the_background():
    world = _ice_world(seed=3, amplitude=4.0, scale=8.0)
    frames = _clip(world=world)
    sample = [f.copy() for f in frames]
    for f in sample[::5]:                                   # in 6 of the 30 sampled frames,
        cv2.circle(f, (160, 90), 80, (160, 140, 55), -1)    # a greenish patch fills a third:
    # 7 % of the sampled cells, more than the 5 % a widening of the pooled cells allows for
    model = fit_background(sample)
    frame = frames[9].copy()
    cv2.circle(frame, (160, 90), 40, (160, 140, 55), -1)
    found = adaptive_anomalies(frame, model=model).detections
    assert len(found) == 1 and found[0].x0 <= 160 <= found[0].x1


def test_lightness_is_spread_per_side_a_light_tail_of_crystals_is_background():
    rng = np.random.default_rng(11)
    world = _ice_world(seed=3, amplitude=4.0, scale=8.0)
    frames = []
    for f in _clip(world=world):                            # platelet ice: lit crystals
        f = f.copy()
        for x, y, a in zip(rng.integers(0, W, 20), rng.integers(0, H, 20),
                           rng.integers(0, 180, 20)):
            cv2.ellipse(f, (int(x), int(y)), (9, 3), int(a), 0, 360, (235, 150, 50), -1)
        frames.append(f)
    model = fit_background(frames)
    below, above = model.mode_lightness[0]
    assert below == pytest.approx(np.sqrt(model.mode_cov[0, 0, 0])) and above > 1.5 * below
    # two crystals crossing are lighter than one, but no lighter than the ice's own tail
    frame = frames[7].copy()
    for a in (60, 120):
        cv2.ellipse(frame, (160, 90), (9, 3), a, 0, 360, (242, 155, 52), -1)
    assert adaptive_anomalies(frame, model=model).detections == ()
    # judged by the covariance's spread on both sides, lit crystals are novel
    symmetric = replace(model, mode_lightness=None)
    found = adaptive_anomalies(frame, model=symmetric).detections
    assert any(d.x0 <= 160 <= d.x1 and d.y0 <= 90 <= d.y1 for d in found)
    # smooth ice has no such tail
    smooth = fit_background(_clip(world=world)).mode_lightness[0]
    assert smooth[1] < 1.1 * smooth[0]


def test_clipped_cells_have_no_colour_only_lightness():
    from icemap.core.adaptive._model import frame_cells

    frame = np.full((H, W, 3), (190, 120, 40), np.uint8)
    frame[:20, :40] = (255, 200, 120)                       # a saturated highlight
    frame[100:120, :40] = (240, 150, 50)                    # lifted past the top below
    flat = np.ones((H, W, 3), np.float32)
    flat[100:120, :40] = 0.9
    cells = frame_cells(frame, (H, W), flat, None)
    assert cells.clipped[:20, :40].all() and cells.clipped[100:120, :40].all()
    assert cells.clipped.sum() == 2 * 20 * 40


def test_where_the_flat_field_is_capped_only_chroma_is_compared():
    world = _ice_world(seed=3, amplitude=4.0, scale=8.0)
    x = np.arange(W, dtype=np.float32)
    lamp = np.clip(0.25 + x / 120.0, 0.25, 1.0)[None, :, None]   # the lamp's cone ends left
    frames = [np.clip(f * lamp, 0, 255).astype(np.uint8) for f in _clip(world=world)]
    model = fit_background(frames)
    under_lit = model.scoring.under_lit
    assert under_lit[:, :10].all() and not under_lit[:, W // 2:].any()
    frame = frames[7].copy()
    cv2.circle(frame, (20, 90), 12, (20, 60, 60), -1)          # an olive patch in the dark
    found = adaptive_anomalies(frame, model=model).detections
    assert len(found) == 1 and found[0].x0 <= 20 <= found[0].x1
    # judged by its lightness too, the dim edge itself is novel
    uncapped = replace(model, flat_field=np.maximum(model.flat_field, np.float32(0.51)))
    assert len(adaptive_anomalies(frames[7], model=uncapped).detections) >= 1
    assert adaptive_anomalies(frames[7], model=model).detections == ()


def _light_cells(light):
    """The cells of a grid of lightness ``light`` (all valid), as frame_cells makes them."""
    lab = np.zeros((*light.shape, 3), np.float32)
    lab[..., 0] = light
    valid = np.ones(light.shape, bool)
    shade, steepness, smooth = cell_shading(light, valid)
    return CellGrid(lab=lab, tex=np.zeros(light.shape, np.float32), valid=valid, shade=shade,
                  clipped=~valid, steepness=steepness, smooth=smooth)


def test_a_thin_line_is_measured_along_its_length_and_a_speck_is_no_line():
    # L* 40 with a column of L* 28 (a crack a cell wide): -12 on it; the cells two across are
    # lighter than their flanks (the crack is one of them) by 6; no direction reaches past
    # the frame's edge, so the 4 rows at the top and at the bottom are 0 (a half is 4 cells).
    light = np.full((30, 40), 40.0, np.float32)
    light[:, 20] = 28.0
    line = cell_lines(_light_cells(light))
    assert np.all(line[4:26, 20] == -12.0)
    assert not line[:4, 20].any() and not line[26:, 20].any()
    assert np.all(line[4:26, 18] == 6.0) and np.all(line[4:26, 22] == 6.0)
    assert not line[:, [19, 21]].any() and not line[:, :17].any() and not line[:, 24:].any()
    # one dark cell: no direction has both halves darker than their flanks
    speck = np.full((30, 40), 40.0, np.float32)
    speck[15, 20] = 28.0
    assert not cell_lines(_light_cells(speck)).any()


def test_a_thin_crack_is_found_along_its_length_not_its_darkness_scattered():
    # 4-px cells; ice with fine texture and slow changes of lightness (the lamp's residue,
    # thicker and thinner ice): each cell's lightness spreads widely, a line's contrast with
    # the ice beside it little
    coarse = AdaptiveParams(grid_width=80)
    world = _ice_world(seed=3, amplitude=4.0, scale=4.0) + _ice_world(
        seed=4, amplitude=20.0, scale=40.0) - ICE
    frames = _clip(world=world)
    model = fit_background(frames, params=coarse)
    assert not any(adaptive_anomalies(f, model=model, params=coarse).detections for f in frames)
    crack = np.zeros((H, W), np.uint8)
    cv2.line(crack, (60, 20), (140, 160), 1, 3)                    # 3 px wide, 30 % darker
    frame = frames[7].astype(np.float32)
    frame[crack > 0] *= 0.7
    frame = np.clip(frame, 0, 255).astype(np.uint8)
    (found,) = adaptive_anomalies(frame, model=model, params=coarse).detections
    assert found.x0 <= 60 and found.x1 >= 140 and found.y0 <= 20 and found.y1 >= 160
    # without the line cue, no cell alone is novel enough
    no_line = replace(model, mode_line=None)
    assert adaptive_anomalies(frame, model=no_line, params=coarse).detections == ()
    # the same darkness in specks along the crack's path (every 8 px) is no line
    specks = np.zeros((H, W), np.uint8)
    for t in np.arange(0.0, 1.0, 0.05):
        cv2.circle(specks, (int(60 + 80 * t), int(20 + 140 * t)), 1, 1, -1)
    frame = frames[7].astype(np.float32)
    frame[specks > 0] *= 0.7
    frame = np.clip(frame, 0, 255).astype(np.uint8)
    assert adaptive_anomalies(frame, model=model, params=coarse).detections == ()


def test_a_lamp_lit_bubble_whose_middle_passes_light_is_a_ring():
    # Under a lamp a bubble's middle shows the lit ice above it: lighter than the ice round it
    # by 40 % of its rim's contrast, still below the halfway level that made the rim.
    coarse = AdaptiveParams(grid_width=80)
    world = _ice_world(seed=3, amplitude=4.0, scale=8.0)
    frames = _clip(world=world)
    model = fit_background(frames, params=coarse)
    frame = frames[7].copy()
    ice = frame[80:100, 70:90].reshape(-1, 3).mean(axis=0)
    rim = np.array([240.0, 240.0, 235.0])
    cv2.circle(frame, (80, 90), 9, tuple(float(v) for v in ice + 0.4 * (rim - ice)), -1)
    cv2.circle(frame, (80, 90), 10, tuple(float(v) for v in rim), 3)
    assert adaptive_anomalies(frame, model=model, params=coarse).detections == ()
    # lit across its middle (80 % of the rim's contrast): a white patch with a brighter edge
    cv2.circle(frame, (200, 90), 9, tuple(float(v) for v in ice + 0.8 * (rim - ice)), -1)
    cv2.circle(frame, (200, 90), 10, tuple(float(v) for v in rim), 3)
    found = adaptive_anomalies(frame, model=model, params=coarse).detections
    assert len(found) == 1 and found[0].x0 <= 200 <= found[0].x1


def _half_still(n=30, animal=True):
    """A camera whose left 60 % sees ice drifting past and whose right 40 % sees a still
    scene (ice the camera and it hold still over), with an orange animal lying still in it."""
    world = _ice_world(seed=5)
    still = _view(_ice_world(seed=6), 0)
    frames = []
    for i in range(n):
        f = _view(world, 12 * i)
        f[:, 192:] = still[:, 192:]
        if animal:
            cv2.circle(f, (255, 90), 12, (30, 110, 230), -1)
        frames.append(f)
    return frames


def test_a_still_animal_under_a_still_camera_is_not_masked_and_is_found():
    # The scene moves elsewhere in the frame (so the sample is informative), but not round the
    # animal: nothing says it is in front of the scene rather than of it.
    frames = _half_still()
    model = fit_background(frames)
    static = ~model.static_mask
    assert not static[70:111, 235:276].any()
    for i in range(0, 30, 3):
        found = adaptive_anomalies(frames[i], model=model).detections
        assert any(d.x0 <= 255 <= d.x1 and d.y0 <= 90 <= d.y1 for d in found), i


def test_text_over_the_moving_part_of_the_same_view_is_still_masked():
    frames = _half_still()
    for f in frames:
        cv2.putText(f, "DIVE 7", (20, 170), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                    cv2.LINE_AA)
    static = ~fit_background(frames).static_mask
    text = np.zeros((H, W), np.uint8)
    cv2.putText(text, "DIVE 7", (20, 170), cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1, 1, cv2.LINE_AA)
    assert static[text != 0].mean() > 0.9
    assert not static[70:111, 235:276].any()


def _vignetted(frames, radius=0.9):
    """Frames black outside a centred circle (the lens's vignette; radius in half-diagonals),
    and that circle as a (H, W) bool."""
    yy, xx = np.mgrid[0:H, 0:W]
    r = np.hypot((xx - W / 2) / (W / 2), (yy - H / 2) / (W / 2))
    inside = r < radius
    return [np.where(inside[..., None], f, 0).astype(np.uint8) for f in frames], inside


def test_vignetted_corners_go_to_the_optics_mask_not_the_static_mask():
    frames, inside = _vignetted(_clip(n=30))
    model = fit_background(frames)
    optics = ~model.optics_mask
    assert optics[~inside].mean() > 0.99                   # the black corners
    lit = cv2.erode(inside.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    assert not optics[lit].any()                           # never the lit scene
    assert (~model.static_mask).mean() < 0.001             # the corners are not static
    assert model.describe()["optics_mask_pct"] == pytest.approx(100 * optics.mean(), abs=1e-3)
    for i in (4, 16, 27):
        assert not adaptive_anomalies(frames[i], model=model).detections
    # written apart in the model's arrays
    again = BackgroundModel.from_arrays(model.to_arrays())
    assert np.array_equal(again.optics_mask, model.optics_mask)


def test_a_dark_thing_in_the_middle_of_the_view_is_not_optics():
    frames = _clip(n=30)
    for f in frames:
        f[80:100, 150:170] = 3                              # a black box held in the middle
    model = fit_background(frames)
    assert model.optics_mask is None or model.optics_mask[80:100, 150:170].all()


def test_a_caption_in_view_for_the_last_third_only_is_masked_and_a_moving_animal_is_not():
    # Steady in 8 of the 29 pairs (fewer than static_min_share): masked for its stretch.
    frames = _with_overlays(_clip(n=30), animal=True)
    for f in frames[21:]:
        cv2.putText(f, "SAMPLE 7", (150, 170), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255),
                    1, cv2.LINE_AA)
    static = ~fit_background(frames).static_mask
    caption = np.zeros((H, W), np.uint8)
    cv2.putText(caption, "SAMPLE 7", (150, 170), cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1, 1,
                cv2.LINE_AA)
    assert static[caption != 0].mean() > 0.9
    assert not static[85:116, 20:280].any()               # the animal's path
