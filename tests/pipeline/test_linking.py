"""Linking detections into anomalies and ranking frames of interest, on hand-made tables."""

import numpy as np
import pandas as pd

from icemap.config import PipelineParams
from icemap.pipeline.planner import plan
from icemap.pipeline.interest import frames_of_interest, series_peaks
from icemap.pipeline.linking import link_detections, summarise_anomalies


def dets(rows):
    df = pd.DataFrame(rows, columns=["frame", "method", "cx", "cy", "half", "score"])
    df["x0"] = (df.cx - df.half).astype(int)
    df["x1"] = (df.cx + df.half).astype(int)
    df["y0"] = (df.cy - df.half).astype(int)
    df["y1"] = (df.cy + df.half).astype(int)
    df["area_px"] = (df.x1 - df.x0) * (df.y1 - df.y0)
    df["time_s"] = df.frame / 10.0
    return df.drop(columns="half")


def test_a_blob_drifting_through_consecutive_frames_is_one_anomaly():
    rows = [(f, "hue-peaks", 100 + 5 * f, 200, 20, 0.9) for f in range(10)]
    rows += [(f, "points", 600, 100 + 3 * f, 15, 0.8) for f in range(3, 8)]
    d = dets(rows)
    ids, static = link_detections(d, n_frames=100, params=PipelineParams(primary="hue-peaks"))
    assert set(ids[:10]) == {1} and set(ids[10:]) == {2}
    assert not static.any()
    table = summarise_anomalies(d.assign(anomaly_id=ids), static)
    assert table.loc[0, "first_frame"] == 0 and table.loc[0, "last_frame"] == 9
    assert table.loc[1, "method"] == "points" and table.loc[1, "n_frames"] == 5


def test_a_gap_longer_than_allowed_splits_an_anomaly():
    d = dets([(0, "points", 100, 100, 15, 1.0), (1, "points", 100, 100, 15, 1.0),
              (10, "points", 100, 100, 15, 1.0)])
    ids, _ = link_detections(d, n_frames=100, params=PipelineParams(link_max_gap_frames=3))
    assert list(ids) == [1, 1, 2]
    # With stride 5 the same frames are consecutive analysed frames apart by 2.
    ids, _ = link_detections(d, n_frames=100, frame_step=5)
    assert list(ids) == [1, 1, 1]


def test_each_method_links_its_own_anomalies_primary_first():
    d = dets([(4, "hue-peaks", 300, 300, 30, 0.9), (4, "points", 310, 305, 15, 0.7),
              (5, "points", 312, 305, 15, 0.7)])
    ids, _ = link_detections(d, n_frames=10, params=PipelineParams(primary="points"))
    # the same object, seen by two methods: one anomaly per method; the primary's is 1
    assert list(ids) == [2, 1, 1]
    table = summarise_anomalies(d.assign(anomaly_id=ids), np.zeros(3, bool))
    assert list(table["method"]) == ["points", "hue-peaks"]
    assert list(table["n_detections"]) == [2, 1]
    ids, _ = link_detections(d, n_frames=10, params=PipelineParams(primary="hue-peaks"))
    assert list(ids) == [1, 2, 2]


def test_a_methods_count_does_not_depend_on_which_others_ran():
    rng = np.random.default_rng(3)
    rows = [(int(f), "points", float(x), float(y), 12, 0.8)
            for f, x, y in zip(rng.integers(0, 60, 40), rng.uniform(0, 600, 40),
                               rng.uniform(0, 400, 40))]
    # a hue blob that bridges two points detections in space and time
    others = [(f, "hue-peaks", 300, 200, 200, 0.9) for f in range(60)]
    alone = dets(rows)
    both = dets(rows + others)
    ids_alone, _ = link_detections(alone, n_frames=60)
    ids_both, _ = link_detections(both, n_frames=60)
    assert list(ids_both[:len(rows)]) == list(ids_alone)  # the primary's ids, even
    assert len(set(ids_both[len(rows):])) == 1


def test_world_positions_link_a_revisit():
    d = dets([(0, "points", 100, 100, 10, 1.0), (500, "points", 900, 600, 10, 1.0),
              (250, "points", 100, 100, 10, 1.0)])
    d["world_x"] = [5.0, 5.1, 40.0]
    d["world_y"] = [2.0, 2.0, 9.0]
    d["m_per_px"] = 0.005
    ids, _ = link_detections(d, n_frames=600)
    assert ids[0] == ids[1] != ids[2]


def test_a_detection_at_the_same_pixels_all_run_is_static():
    rows = [(f, "points", 50, 680, 15, 0.9) for f in range(80)]  # 80 of 100 frames
    rows += [(30, "hue-peaks", 600, 300, 20, 0.9)]
    d = dets(rows)
    d["world_x"] = np.linspace(0, 50, len(d))  # the vehicle moves: world positions differ
    d["world_y"] = 0.0
    d["m_per_px"] = 0.005
    ids, static = link_detections(d, n_frames=100)
    assert len(set(ids[:-1])) == 1 and static[:-1].all() and not static[-1]


def test_one_or_two_frames_say_nothing_static():
    """A still, or two frames: every box is 'in most frames', and none is static (a box on
    the frame's edge would otherwise be taken for a vehicle part); three frames are enough."""
    for n in (1, 2, 3):
        d = dets([(f, "hue-peaks", 30, 100, 30, 0.9) for f in range(n)])   # touches the edge
        _, static = link_detections(d, n_frames=n, frame_size=(640, 360))
        assert static.tolist() == [n == 3] * n


def test_static_places_link_through_their_latest_sighting():
    # two places fixed in the frame, 30 px apart (within reach: 2 x 14.1 + 10), seen in all
    # 200 frames, boxes never overlapping: two anomalies; a third place seen in frames 0-9
    # and again in 190-199 is one anomaly across the gap
    rows = [(f, "points", 100, 100, 10, 0.9) for f in range(200)]
    rows += [(f, "points", 130, 100, 10, 0.9) for f in range(200)]
    rows += [(f, "points", 400, 300, 10, 0.9) for f in (*range(10), *range(190, 200))]
    d = dets(rows)
    # the vehicle moves (0.25 m a frame): places that hold still in the picture are in view
    d["world_x"], d["world_y"], d["m_per_px"] = d["frame"] * 0.25, 0.0, 0.005
    ids, static = link_detections(d, n_frames=200, params=PipelineParams(
        static_min_fraction=0.05))
    assert static.all()
    assert [len(set(ids[k:k + 200])) for k in (0, 200)] == [1, 1]
    assert len(set(ids[400:])) == 1 and len({ids[0], ids[200], ids[400]}) == 3


def test_a_static_detection_is_compared_with_the_latest_sightings_only():
    # each detection is a candidate link of the sightings before it, not of every earlier
    # detection (300 x 299 / 2 links for one place in 300 frames)
    from icemap.pipeline import linking
    from icemap.pipeline._linking_kernels import join_latest_sightings

    def links(rows):
        d = dets(rows)
        li = linking.link_inputs(d)
        g = linking._Groups(li.frame, li.boxes)
        order = np.argsort(li.frame, kind="stable").astype(np.int64)
        return join_latest_sightings(g.parent, g.size, g.ring, g.seen, order, li.cx, li.cy,
                                     li.half_diag, 10.0, g.frame, g.block_lo, g.block_hi,
                                     g.by_frame, g.boxes)

    # one place: 299 links, all joined
    assert links([(f, "points", 100, 100, 10, 0.9) for f in range(300)]) == (299, 299, 0)
    # two places 30 px apart (reach 38.3 px), boxes apart: from the second frame on, each
    # detection reaches both sightings of the frame before; its own is joined (distance 0
    # first), the other's refused (the two meet in that frame without overlapping)
    two = [(f, "points", x, 100, 10, 0.9) for f in range(200) for x in (100, 130)]
    assert links(two) == (4 * 199, 2 * 199, 2 * 199)


def test_chunk_plan_is_aligned_and_covers_the_range():
    chunks = plan(5, 103, stride=2, chunk_frames=10).chunks
    assert [(c.start, c.stop) for c in chunks] == [(5, 20), (20, 40), (40, 60), (60, 80),
                                                    (80, 100), (100, 103)]
    assert [c.id for c in chunks] == list(range(6))


def test_series_peaks_find_bumps_not_noise():
    rng = np.random.default_rng(0)
    values = 5 + rng.normal(0, 0.1, 300)
    values[100] += 3
    values[200:205] += 2
    peaks, strength = series_peaks(values, distance=10, baseline=101, params=PipelineParams())
    assert list(peaks) in ([100, 200], [100, 201], [100, 202], [100, 203], [100, 204])
    assert (strength > 0.5).all() and (strength < 1).all()
    flat = series_peaks(np.zeros(50), distance=1, baseline=11, params=PipelineParams())
    assert len(flat[0]) == 0


def test_frames_of_interest_rank_detections_and_peaks():
    frames = pd.DataFrame({"frame": np.arange(100), "time_s": np.arange(100) / 10.0,
                           "texture_pct": np.ones(100), "nonice_pct": np.zeros(100),
                           "n_points_anomalies": 0})
    frames.loc[40, "nonice_pct"] = 8.0
    frames.loc[40, "n_points_anomalies"] = 1
    anomalies = pd.DataFrame({"anomaly_id": [1, 2], "method": ["points", "points"],
                              "best_frame": [40, 70], "best_score": [0.9, 0.6],
                              "static": [False, True]})
    foi = frames_of_interest(frames, anomalies, fps=10, primary="points")
    assert foi.loc[0, "frame"] == 40 and foi.loc[0, "rank"] == 1
    assert set(foi.loc[0, "reason"].split(";")) == {"colour-peak", "detection:points"}
    assert 70 not in set(foi["frame"])  # static anomalies are not frames of interest
    assert foi.loc[0, "anomaly_ids"] == "1" and foi.loc[0, "n_detections"] == 1


def test_anomalies_seen_together_share_one_frame_of_interest():
    frames = pd.DataFrame({"frame": np.arange(100), "time_s": np.arange(100) / 10.0,
                           "texture_pct": 1.0, "nonice_pct": 0.0})
    anomalies = pd.DataFrame({"anomaly_id": [1, 2, 3], "method": ["hue-peaks"] * 3,
                              "best_frame": [40, 42, 90], "best_score": [0.9, 0.8, 0.7],
                              "static": [False, False, False]})
    detections = pd.DataFrame({"frame": [39, 40, 41, 40, 41, 42, 90],
                               "anomaly_id": [1, 1, 1, 2, 2, 2, 3]})
    foi = frames_of_interest(frames, anomalies, fps=10, detections=detections,
                             primary="hue-peaks")
    assert list(foi["frame"]) == [40, 90]
    assert foi.loc[0, "anomaly_ids"] == "1;2"
    # Not detected in frame 40, anomaly 2 keeps its own frame.
    alone = frames_of_interest(frames, anomalies, fps=10, primary="hue-peaks",
                               detections=detections[detections.frame != 40])
    assert list(alone["frame"]) == [40, 42, 90]


def test_two_detections_in_one_frame_at_different_places_are_never_one_anomaly():
    # a large box in frame 0 overlaps both small ones of frame 1 (grown boxes link)
    d = dets([(0, "points", 200, 200, 60, 0.9), (1, "points", 160, 200, 15, 0.9),
              (1, "points", 240, 200, 15, 0.9)])
    ids, _ = link_detections(d, n_frames=10)
    assert ids[1] != ids[2]
    assert ids[0] == ids[1]  # the nearer one (cost: distance) takes the link
    # overlapping boxes in one frame are the same place: they may be one anomaly
    d = dets([(0, "points", 200, 200, 20, 0.9), (0, "points", 210, 205, 20, 0.9)])
    ids, _ = link_detections(d, n_frames=10)
    assert ids[0] == ids[1]


def test_an_objects_parts_overlapping_its_body_in_one_frame_are_one_anomaly():
    # per frame: a body (half 30) and two rims above and below it (half 12) that each overlap
    # the body but not each other - one sponge with its textured rim, three frames long
    rows = []
    for f in range(3):
        x = 200 + 4 * f
        rows += [(f, "adaptive", x, 160, 12, 0.7), (f, "adaptive", x, 200, 30, 0.9),
                 (f, "adaptive", x, 240, 12, 0.7)]
    d = dets(rows)
    ids, _ = link_detections(d, n_frames=10)
    assert set(ids) == {1}
    # without the body the two rims of a frame are at different places: never one anomaly
    rims = d[d.area_px < 30 * 30].reset_index(drop=True)
    ids, _ = link_detections(rims, n_frames=10)
    assert len(set(ids)) == 2 and all(ids[k] != ids[k + 1] for k in range(0, 6, 2))


def test_a_chain_through_other_frames_does_not_join_one_frames_separate_boxes():
    # A (frame 0) links to B1 (frame 1) and to B2 (frame 2); B2 sits where C (frame 1) is.
    d = dets([(0, "points", 100, 100, 20, 0.9), (1, "points", 100, 110, 20, 0.9),
              (1, "points", 100, 160, 20, 0.9), (2, "points", 100, 135, 20, 0.9)])
    ids, _ = link_detections(d, n_frames=10)
    assert ids[1] != ids[2]
    assert len(set(ids)) == 2


def _revisit(first, later):
    """A detection seen at frame 0 and one at frame 500, at the same place on the ice."""
    d = dets([(0, "points", 300, 300, first["half"], 0.9),
              (500, "points", 600, 200, later["half"], 0.9)])
    d["world_x"], d["world_y"], d["m_per_px"] = [5.0, 5.05], [2.0, 2.0], 0.005
    for c in ("mean_l", "mean_a", "mean_b"):
        d[c] = [first.get(c, 50.0), later.get(c, 50.0)]
    return d


def test_a_revisit_links_only_when_the_appearance_agrees():
    same = _revisit(dict(half=20), dict(half=24))
    ids, _ = link_detections(same, n_frames=600)
    assert ids[0] == ids[1]
    bigger = _revisit(dict(half=10), dict(half=40))  # 4x the size: another object
    ids, _ = link_detections(bigger, n_frames=600)
    assert ids[0] != ids[1]
    # a white thing where a green one was: another object, whatever its size
    other = _revisit(dict(half=20, mean_l=90, mean_a=0, mean_b=0),
                     dict(half=20, mean_l=50, mean_a=-40, mean_b=30))
    ids, _ = link_detections(other, n_frames=600)
    assert ids[0] != ids[1]
    # hue methods: the mean hue decides the same way
    hue = _revisit(dict(half=20), dict(half=20)).drop(columns=["mean_l", "mean_a", "mean_b"])
    hue["mean_hue"] = [30.0, 170.0]
    assert len(set(link_detections(hue, n_frames=600)[0])) == 2
    hue["mean_hue"] = [175.0, 5.0]  # hue is circular: 10 apart
    assert len(set(link_detections(hue, n_frames=600)[0])) == 1


def test_a_crack_the_vehicle_follows_is_one_anomaly():
    """A 4 m crack along the track, seen 240 px wide and cut by the frame's top and bottom edge;
    the detector misses it now and then (gaps longer than the linking gap), and the visible
    length changes. The vehicle moves 2 cm a frame; a pixel is 5 mm."""
    W, H = 640, 480
    rows, world = [], []
    for f in range(0, 200):
        if f % 20 in (7, 8, 9, 10, 11, 12):
            continue  # missed for 6 frames
        y0 = 0 if f < 190 else 120  # the crack ends inside the view at the end
        rows.append(dict(frame=f, method="points", x0=300, x1=320, y0=y0, y1=H,
                         cx=310.0, cy=(y0 + H) / 2, area_px=20 * (H - y0), score=0.8,
                         time_s=f / 10))
        world.append(0.02 * f)
    d = pd.DataFrame(rows)
    d["world_x"], d["world_y"], d["m_per_px"] = 0.0, world, 0.005
    d["mean_l"], d["mean_a"], d["mean_b"] = 30.0, 0.0, 0.0
    # 200 frames of a 1000-frame run (one followed all run long looks like a vehicle part)
    ids, static = link_detections(d, n_frames=1000, frame_size=(W, H))
    assert len(set(ids)) == 1 and not static.any()
    # without the frame size, boxes spanning the extent of all boxes count as cut too
    assert len(set(link_detections(d, n_frames=1000)[0])) == 1
    # boxes not cut by the frame's edge have their lengths compared (480 vs 360 px): then the
    # gap at frames 187..192, where the visible length changes, splits the crack
    strict = PipelineParams(link_revisit_size_ratio=1.2)
    assert len(set(link_detections(d, n_frames=1000, frame_size=(W, H), params=strict)[0])) == 1
    inside = d.assign(y0=d.y0 + 10, y1=d.y1 + 10, cy=d.cy + 10)
    assert len(set(link_detections(inside, n_frames=1000, frame_size=(2 * W, 2 * H),
                                   params=strict)[0])) == 2


def test_stride_counts_gaps_in_analysed_frames_for_every_method():
    d = dets([(0, "hue-peaks", 100, 100, 15, 1.0), (10, "hue-peaks", 100, 100, 15, 1.0)])
    assert list(link_detections(d, n_frames=100)[0]) == [1, 2]
    assert list(link_detections(d, n_frames=100, frame_step=5)[0]) == [1, 1]


def test_a_sustained_change_of_scene_is_one_transition_flicker_is_none():
    from icemap.pipeline.interest import scene_transitions

    kinds = np.array([0] * 50 + [1, 0, 1, 0] + [0] * 20 + [1] * 40 + [2] * 5 + [1] * 30, float)
    at, strength = scene_transitions(kinds, dwell=10)
    assert list(at) == [74]  # the run of kind 1 that lasts; the flickers and kind 2 do not
    assert strength[0] == 40 / 50
    # back and forth, each lasting: every change counts once
    at, _ = scene_transitions(np.array([0] * 20 + [1] * 20 + [0] * 20, float), dwell=10)
    assert list(at) == [20, 40]
    # missing kinds are skipped, not changes
    gaps = np.array([0] * 20 + [np.nan] * 3 + [0] * 20, float)
    assert len(scene_transitions(gaps, dwell=5)[0]) == 0


def test_frames_of_interest_show_transitions_and_the_primary_methods_anomalies():
    n = 200
    frames = pd.DataFrame({"frame": np.arange(n), "time_s": np.arange(n) / 10.0,
                           "texture_pct": 1.0, "nonice_pct": 0.0, "colour_novelty_pct": 0.0,
                           "scene_kind": [0] * 100 + [1] * 100,
                           "n_adaptive_anomalies": 0, "n_points_anomalies": 0})
    frames.loc[150, "n_adaptive_anomalies"] = 1
    frames.loc[30, "n_points_anomalies"] = 3
    anomalies = pd.DataFrame({"anomaly_id": [1, 2], "method": ["adaptive", "points"],
                              "best_frame": [150, 30], "best_score": [0.9, 0.9],
                              "static": [False, False]})
    foi = frames_of_interest(frames, anomalies, fps=10, primary="adaptive",
                             params=PipelineParams(transition_min_dwell_s=3.0))
    assert list(foi["frame"]) == [150, 100]
    assert list(foi["reason"]) == ["detection:adaptive", "transition"]
    assert list(foi["n_detections"]) == [1, 0]
    # the primary's colour series makes the colour peaks
    frames.loc[60, "colour_novelty_pct"] = 20.0
    foi = frames_of_interest(frames, anomalies, fps=10, primary="adaptive")
    assert "colour-peak" in set(foi.loc[foi.frame == 60, "reason"])
    foi = frames_of_interest(frames, anomalies, fps=10, primary="points")
    assert list(foi["frame"]) == [30, 100] and foi.loc[0, "n_detections"] == 3


def unoriented_dets(places, *, frames=5, speed=0.4, m_per_px=0.01, heading=None):
    """Fixed places on the ice seen from a vehicle going north at ``speed`` m per frame,
    640x480 frames, top = forward, right = port. ``heading=None``: the heading is unknown, so
    each detection sits at the vehicle's position with its offset as if the heading were 0
    (the pipeline's off_x, off_y); else at its true place."""
    rows = []
    for f in range(frames):
        px, py = 0.0, speed * f
        for qx, qy in places:
            ox, oy = qx - px, qy - py  # heading 0: forward = north, port = west
            u, v = 320 - ox / m_per_px, 240 - oy / m_per_px
            rows.append((f, "hue-peaks", u, v, 8, 0.9, px, py, ox, oy))
    d = dets([r[:6] for r in rows])
    extra = np.array([r[6:] for r in rows])
    if heading is None:
        return d.assign(world_x=extra[:, 0], world_y=extra[:, 1], off_x=extra[:, 2],
                        off_y=extra[:, 3], m_per_px=m_per_px)
    return d.assign(world_x=extra[:, 0] + extra[:, 2], world_y=extra[:, 1] + extra[:, 3],
                    m_per_px=m_per_px)


def test_without_heading_detections_link_by_how_far_the_vehicle_moved():
    places = [(1.0, 1.5), (-1.5, 1.2)]
    # 40 px between frames: farther than pixel linking reaches, so pixels alone split each
    # place into one anomaly per frame
    pixels = unoriented_dets(places).drop(columns=["world_x", "world_y", "off_x", "off_y"])
    ids, _ = link_detections(pixels, n_frames=100)
    assert len(set(ids)) == 10
    # at the vehicle's position with the offsets, each place is one anomaly, as with a heading
    ids, _ = link_detections(unoriented_dets(places), n_frames=100)
    assert list(ids) == [1, 2] * 5
    ids, _ = link_detections(unoriented_dets(places, heading=0.0), n_frames=100)
    assert list(ids) == [1, 2] * 5


def test_without_heading_a_revisit_is_not_linked():
    d = unoriented_dets([(0.5, 0.5)], frames=2)
    again = unoriented_dets([(0.5, 0.5)], frames=2).assign(frame=lambda t: t.frame + 50)
    ids, _ = link_detections(pd.concat([d, again], ignore_index=True), n_frames=100)
    assert list(ids) == [1, 1, 2, 2]


def test_a_thing_at_the_same_pixels_is_static_only_on_evidence():
    # A sole lying still in the middle of the view of a still camera: the same pixels all run,
    # but nothing says it is in view and fixed.
    sole = dets([(f, "adaptive", 600, 300, 60, 0.9) for f in range(80)])
    ids, static = link_detections(sole, n_frames=100, frame_size=(1280, 720))
    assert len(set(ids)) == 1 and not static.any()
    # ... the same while the vehicle moves (the world moved behind it): static
    moving = sole.assign(world_x=np.linspace(0, 20, 80), world_y=0.0, m_per_px=0.005)
    assert link_detections(moving, n_frames=100, frame_size=(1280, 720))[1].all()
    # ... a vehicle part cut by the frame's edge, and a line of text: static
    part = dets([(f, "adaptive", 1260, 600, 40, 0.9) for f in range(80)])
    assert link_detections(part, n_frames=100, frame_size=(1280, 720))[1].all()
    text = sole.assign(x0=400, x1=800, y0=290, y1=310)
    assert link_detections(text, n_frames=100, frame_size=(1280, 720))[1].all()


def test_detections_and_transitions_rank_above_colour_peaks_of_blank_ice():
    # Three sharp colour peaks on blank ice (0 detections), a faint detection and a change of
    # scene: the detection and the transition are the frames worth a look first.
    n = 300
    frames = pd.DataFrame({"frame": np.arange(n), "time_s": np.arange(n) / 10.0,
                           "texture_pct": 1.0, "nonice_pct": 0.0, "colour_novelty_pct": 0.0,
                           "scene_kind": [0] * 150 + [1] * 150, "n_adaptive_anomalies": 0})
    blank = [40, 90, 230]
    frames.loc[blank, "colour_novelty_pct"] = 30.0
    frames.loc[200, "n_adaptive_anomalies"] = 1
    anomalies = pd.DataFrame({"anomaly_id": [1], "method": ["adaptive"], "best_frame": [200],
                              "best_score": [0.3], "static": [False]})
    foi = frames_of_interest(frames, anomalies, fps=10, primary="adaptive")
    assert list(foi["frame"][:2]) == [150, 200]  # the transition (0.5..1), the detection (0.3)
    assert sorted(foi["frame"][2:]) == blank and list(foi["rank"]) == [1, 2, 3, 4, 5]
    assert set(foi["reason"][2:]) == {"colour-peak"} and (foi["n_detections"][2:] == 0).all()


def test_linking_a_table_uses_the_kernels_the_warm_up_compiled():
    # pandas hands out read-only arrays, another numba type than the warm-up's: the kernels
    # would compile a second time in every run (seconds of a core)
    from icemap.pipeline import warmup
    from icemap.pipeline._linking_kernels import join_latest_sightings, join_pairs, roots

    warmup._linking_group(None)
    d = dets([(f, "points", x, 100, 10, 0.9) for f in range(50) for x in (100, 130)])
    link_detections(d, n_frames=50)
    assert [len(k.signatures) for k in (join_latest_sightings, join_pairs, roots)] == [1, 1, 1]
