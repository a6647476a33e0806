"""``icemap evaluate`` on hand-made run tables and truths with answers known in advance."""

import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from icemap.cli.main import cli
from icemap.evaluate import MatchRules, evaluate_run, load_truth
from icemap.evaluate.truth import rle_encode

W, H = 100, 50          # frame area 5000 px: visible from 1.5 px (0.0003 of the frame)
METHODS = ["points", "hue-peaks", "hue-threshold"]


def box(x0, y0, x1, y1, mask=None):
    if mask is None:
        mask = np.ones((y1 - y0, x1 - x0), bool)
    return dict(box=[x0, y0, x1, y1], rle=rle_encode(mask), visible_px=int(mask.sum()))


L_MASK = np.zeros((10, 10), bool)
L_MASK[:, 0] = True     # an L: left column and bottom row of its box [50, 60) x [20, 30)
L_MASK[-1, :] = True

# visible anomalies per frame: 1 sponge (non-blue), 2 crack (texture-only), 3 algae (non-blue)
VISIBLE = {
    1: {1: box(10, 10, 20, 20)},
    2: {1: box(10, 10, 20, 20)},
    6: {2: box(50, 20, 60, 30, L_MASK)},
    8: {3: box(70, 5, 90, 25)},
    9: {3: box(99, 0, 100, 1)},      # a 1 px sliver: don't care
}


def truth_doc():
    frames = []
    for f in range(10):
        ice = "first-year" if f < 5 else "platelet"
        other = "platelet" if ice == "first-year" else "first-year"
        second = 0.3 if f == 4 else 0.0
        anomalies = [dict(id=a, visible_fraction=1.0, **b) for a, b in VISIBLE.get(f, {}).items()]
        nonblue = sum(b["visible_px"] for a, b in VISIBLE.get(f, {}).items() if a != 2)
        frames.append(dict(frame=f, time_s=f / 10, ice_type=ice,
                           ice_fractions={ice: 1 - second, other: second},
                           nonice_fraction=nonblue / (W * H), valid_px=W * H,
                           anomalies=anomalies, pose={}))
    anomalies = [dict(id=1, kind="sponge", color_class="non-blue", ice_type="first-year"),
                 dict(id=2, kind="crack", color_class="texture-only", ice_type="platelet"),
                 dict(id=3, kind="algae", color_class="non-blue", ice_type="platelet")]
    return dict(format="icemap-sim-truth", version=1, frame_size=[W, H], anomalies=anomalies,
                frames=frames)


def perfect_tables():
    doc = truth_doc()
    frames = pd.DataFrame(dict(
        frame=range(10), time_s=np.arange(10) / 10,
        texture_pct=[0.2, 0.3, 0.25, 0.2, 0.3, 48, 50, 47, 49, 51],
        texture_px=0, n_gftt=0, n_surf=0,
        nonice_pct=[100 * f["nonice_fraction"] for f in doc["frames"]]))
    det = []
    for f, method, b in [(1, "points", (12, 12, 18, 18)), (2, "points", (12, 12, 18, 18)),
                         (6, "points", (50, 26, 56, 30)), (8, "points", (75, 10, 85, 20))]:
        det.append((f, method, *b))
    for m in ("hue-peaks", "hue-threshold"):
        for f, b in [(1, (10, 10, 20, 20)), (2, (11, 11, 19, 19)), (8, (70, 5, 90, 25))]:
            det.append((f, m, *b))
    return frames, pd.DataFrame(det, columns=["frame", "method", "x0", "y0", "x1", "y1"])


def write_run(path, frames, det, truth=None, size=(W, H)):
    path.mkdir(parents=True, exist_ok=True)
    frames.to_csv(path / "frames.csv", index=False)
    det = det.assign(time_s=det["frame"] / 10, cx=0.0, cy=0.0, area_px=1, score=1.0,
                     anomaly_id=1)
    det.to_csv(path / "detections.csv", index=False)
    (path / "run.json").write_text(json.dumps(dict(
        config=dict(pipeline=dict(methods=METHODS)),
        inputs=dict(source=dict(width=size[0], height=size[1])))))
    if truth is not None:
        (path / "truth.json").write_text(json.dumps(truth))
    return path


def run_eval(tmp_path, frames, det, rules=MatchRules()):
    run = write_run(tmp_path / "run", frames, det, truth_doc())
    return evaluate_run(run, run / "truth.json", rules=rules)


def test_perfect_results_score_100(tmp_path):
    frames, det = perfect_tables()
    res = run_eval(tmp_path, frames, det)
    for m in METHODS:
        s = res["methods"][m]
        assert s["frame_accuracy_pct"] == 100.0, m
        assert s["anomalies"]["recall_pct"] == 100.0 and s["anomalies"]["missed_ids"] == []
        assert s["detections"]["false"] == 0 and s["detections"]["precision_pct"] == 100.0
        assert s["frames"]["with_false_detection"] == 0 and s["frames"]["missed"] == 0
        assert s["anomaly_frames"]["recall_pct"] == 100.0
        for t in ("first-year", "platelet", "straddling"):
            assert s["frame_accuracy_by_ice_pct"][t]["pct"] == 100.0
    # hue methods are scored on the 2 non-blue anomalies, points on all 3
    assert res["methods"]["points"]["anomalies"]["total"] == 3
    assert res["methods"]["hue-peaks"]["anomalies"]["total"] == 2
    assert res["texture"]["consistency_pct"] == 100.0
    assert res["texture"]["ranking"] == ["first-year", "platelet"]
    assert res["texture"]["ranking_as_paper"]
    assert res["colour"]["within_pct"] == 100.0
    assert res["frames"]["evaluated"] == 10 and res["frames"]["straddling"] == 1
    md = (tmp_path / "run" / "evaluation.md").read_text()
    assert "Table IV" in md and "93.33" in md and "88.5" in md and "18 / 24" in md
    assert json.loads((tmp_path / "run" / "evaluation.json").read_text()) == res


def test_one_missed_anomaly(tmp_path):
    frames, det = perfect_tables()
    det = det[~((det["method"] == "points") & (det["frame"] == 6))]
    s = run_eval(tmp_path, frames, det)["methods"]["points"]
    assert s["anomalies"] == dict(total=3, detected=2, recall_pct=66.67, detected_ids=[1, 3],
                                  missed_ids=[2])
    assert s["frame_accuracy_pct"] == 90.0
    assert s["frame_accuracy_by_ice_pct"]["platelet"] == dict(frames=5, correct=4, pct=80.0)
    assert s["frame_accuracy_by_ice_pct"]["first-year"]["pct"] == 100.0
    assert s["frames"]["missed"] == 1 and s["missed_frames"] == [6]
    assert s["detections"]["false"] == 0


def test_one_false_frame(tmp_path):
    frames, det = perfect_tables()
    det = pd.concat([det, pd.DataFrame([(0, "hue-peaks", 80, 40, 90, 48)], columns=det.columns)])
    res = run_eval(tmp_path, frames, det)
    s = res["methods"]["hue-peaks"]
    assert s["detections"] == dict(total=4, true=3, false=1, dont_care=0, precision_pct=75.0)
    assert s["frames"]["with_false_detection"] == 1 and s["false_frames"] == [0]
    assert s["frame_accuracy_pct"] == 90.0
    assert s["frame_accuracy_by_ice_pct"]["first-year"] == dict(frames=5, correct=4, pct=80.0)
    assert s["anomalies"]["recall_pct"] == 100.0
    assert res["methods"]["hue-threshold"]["frame_accuracy_pct"] == 100.0


def test_a_second_false_detection_in_a_frame_with_a_true_one(tmp_path):
    """Counted twice as detections, once as a frame; the frame stays correct (evaluation.md)."""
    frames, det = perfect_tables()
    extra = pd.DataFrame([(1, "points", 60, 30, 70, 40), (1, "points", 80, 0, 90, 5)],
                         columns=det.columns)
    s = run_eval(tmp_path, frames, pd.concat([det, extra]))["methods"]["points"]
    assert s["detections"]["false"] == 2 and s["frames"]["with_false_detection"] == 1
    assert s["frame_accuracy_pct"] == 100.0


@pytest.mark.parametrize("x0, matches", [(34, True), (35, False)])
def test_grown_by_15_px(tmp_path, x0, matches):
    """Anomaly 1's last column is x = 19: a box starting 15 px away meets it, 16 px does not."""
    frames, det = perfect_tables()
    det = det[~((det["method"] == "points") & det["frame"].isin([1, 2]))]
    det = pd.concat([det, pd.DataFrame([(1, "points", x0, 12, x0 + 5, 18)], columns=det.columns)])
    s = run_eval(tmp_path, frames, det)["methods"]["points"]
    assert (1 in s["anomalies"]["detected_ids"]) is matches
    assert s["detections"]["false"] == (0 if matches else 1)


def test_matching_uses_visible_pixels_not_the_box(tmp_path):
    """With no growth, a box in the empty corner of the L-shaped crack's box misses it."""
    frames, det = perfect_tables()
    det = det[~((det["method"] == "points") & (det["frame"] == 6))]
    det = pd.concat([det, pd.DataFrame([(6, "points", 55, 20, 60, 25)], columns=det.columns)])
    s0 = run_eval(tmp_path / "a", frames, det, MatchRules(grow_px=0))["methods"]["points"]
    assert s0["anomalies"]["missed_ids"] == [2] and s0["detections"]["false"] == 1
    s15 = run_eval(tmp_path / "b", frames, det)["methods"]["points"]
    assert s15["anomalies"]["missed_ids"] == []


def test_dont_care_slivers_and_unscored_classes(tmp_path):
    """A hue detection on the crack (texture-only) or on a sliver is neither true nor false."""
    frames, det = perfect_tables()
    extra = pd.DataFrame([(6, "hue-peaks", 50, 20, 60, 30), (9, "hue-peaks", 95, 0, 100, 4)],
                         columns=det.columns)
    s = run_eval(tmp_path, frames, pd.concat([det, extra]))["methods"]["hue-peaks"]
    assert s["detections"]["dont_care"] == 2 and s["detections"]["false"] == 0
    assert s["frame_accuracy_pct"] == 100.0


def test_colour_within_one_point(tmp_path):
    frames, det = perfect_tables()
    frames.loc[frames["frame"] == 8, "nonice_pct"] += 0.99   # still within 1 pp
    frames.loc[frames["frame"] == 3, "nonice_pct"] = 1.2     # 1.2 pp off: wrong
    col = run_eval(tmp_path, frames, det)["colour"]
    assert col["within_pct"] == 90.0 and col["bad_frames"] == [3]


def test_texture_consistency_counts_frames_nearest_their_median(tmp_path):
    frames, det = perfect_tables()
    frames.loc[frames["frame"] == 2, "texture_pct"] = 40.0   # first-year frame, platelet-like
    tex = run_eval(tmp_path, frames, det)["texture"]
    assert tex["consistency_pct"] == 90.0


VIAME = '''\
# 1: Detection or Track-id,2: Video or Image Identifier,3: Unique Frame Identifier,4-7: Img-bbox(TL_x,TL_y,BR_x,BR_y),8: Detection or Length Confidence,9: Target Length (0 or -1 if invalid),10-11+: Repeated Species,Confidence Pairs or Attributes
# metadata,fps: 10,"exported_by: ""dive:python"""
0,mission.mp4,1,10,10,20,20,1,-1,sponge,1
0,mission.mp4,2,10,10,20,20,1,-1,sponge,1
1,mission.mp4,6,50,20,60,30,1,-1,ice crack,1
2,mission.mp4,8,70,5,90,25,1,-1,green algae,1
'''


def test_viame_annotations_as_truth(tmp_path):
    # the colour class of each track from its class name (scoring: test_annotations.py)
    (tmp_path / "dive.csv").write_text(VIAME)
    truth = load_truth(tmp_path / "dive.csv")
    assert truth.kind == "viame"
    assert truth.anomalies["color_class"].tolist() == ["non-blue", "texture-only", "non-blue"]


def test_methods_come_from_the_run_and_its_detections(tmp_path):
    frames, det = perfect_tables()
    det = pd.concat([det, pd.DataFrame([(8, "fusion", 70, 5, 90, 25)], columns=det.columns)])
    res = run_eval(tmp_path, frames, det)
    assert list(res["methods"]) == METHODS + ["fusion"]
    assert res["methods"]["fusion"]["scored_on"] == ["non-blue", "achromatic", "texture-only"]


def test_cli_writes_both_files(tmp_path):
    frames, det = perfect_tables()
    run = write_run(tmp_path / "run", frames, det, truth_doc())
    result = CliRunner().invoke(cli, ["evaluate", str(run), "--truth", str(run / "truth.json"),
                                      "-o", str(tmp_path / "ev")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "ev" / "evaluation.json").is_file()
    assert (tmp_path / "ev" / "evaluation.md").is_file()
    assert "points" in result.output


@pytest.mark.parametrize("case", ["no-run", "no-truth", "bad-truth", "size"])
def test_cli_user_errors_are_one_line(tmp_path, case):
    frames, det = perfect_tables()
    run = write_run(tmp_path / "run", frames, det, truth_doc(),
                    size=(W * 2, H) if case == "size" else (W, H))
    truth = run / "truth.json"
    if case == "no-run":
        run = tmp_path / "nothing"
    elif case == "no-truth":
        truth = tmp_path / "missing.json"
    elif case == "bad-truth":
        truth.write_text('{"format": "something else"}')
    result = CliRunner().invoke(cli, ["evaluate", str(run), "--truth", str(truth)])
    assert result.exit_code == 2, result.output
    assert result.output.count("\n") == 1 and "error" in result.output


def test_no_detections_and_a_strided_run(tmp_path):
    """An empty detections.csv scores every truth frame as missed; only analysed frames count."""
    frames, det = perfect_tables()
    frames = frames[frames["frame"] % 2 == 0]          # as with --stride 2
    res = run_eval(tmp_path, frames, det.iloc[0:0])
    assert res["frames"]["evaluated"] == 5
    s = res["methods"]["points"]
    assert s["detections"]["total"] == 0 and s["detections"]["precision_pct"] is None
    # frames 2 (sponge), 6 (crack), 8 (algae) show anomalies; 0 and 4 are empty
    assert s["frames"]["with_truth"] == 3 and s["frame_accuracy_pct"] == 40.0
    assert s["anomalies"]["recall_pct"] == 0.0


def test_unique_anomalies_are_counted_per_method_against_the_truth(tmp_path):
    frames, det = perfect_tables()
    run = write_run(tmp_path / "run", frames, det, truth_doc())
    # per-method linking: points 1 (frames 1, 2), 2 (6), 3 (8); hue-peaks 4 (1, 2), 5 (8);
    # hue-threshold splits its sponge in two: 6 (1), 7 (2), 8 (8)
    ids = {("points", 1): 1, ("points", 2): 1, ("points", 6): 2, ("points", 8): 3,
           ("hue-peaks", 1): 4, ("hue-peaks", 2): 4, ("hue-peaks", 8): 5,
           ("hue-threshold", 1): 6, ("hue-threshold", 2): 7, ("hue-threshold", 8): 8}
    table = pd.read_csv(run / "detections.csv")
    table["anomaly_id"] = [ids[(m, f)] for m, f in zip(table["method"], table["frame"])]
    table.to_csv(run / "detections.csv", index=False)
    res = evaluate_run(run, run / "truth.json")["methods"]
    assert res["points"]["unique_anomalies"] == dict(found=3, truth=3, excess=0)
    assert res["hue-peaks"]["unique_anomalies"] == dict(found=2, truth=2, excess=0)
    assert res["hue-threshold"]["unique_anomalies"] == dict(found=3, truth=2, excess=1)


def test_do_not_flag_regions_make_detections_false_and_name_the_cause(tmp_path):
    """Version-2 truth: a title band (static), algae covering the background of frame 8 and
    particles in frame 3. A detection centred on the title is false even where it meets an
    anomaly; one on the algal background or a particle is false and says so; the colour
    target adds the algae coverage to the non-blue share."""
    doc = truth_doc()
    title = np.zeros((5, 40), bool)
    title[1:4, 2:38] = True
    doc["version"] = 2
    doc["do_not_flag_static"] = [dict(cause="overlay", box=[0, 0, 40, 5],
                                      rle=rle_encode(title))]
    algae = np.ones((10, 30), bool)
    doc["frames"][8]["do_not_flag"] = [dict(cause="algae-background", box=[0, 30, 30, 40],
                                            rle=rle_encode(algae))]
    doc["frames"][8]["algae_coverage"] = 300 / (W * H)
    doc["frames"][3]["do_not_flag"] = [dict(cause="particles", box=[60, 40, 62, 42],
                                            rle=rle_encode(np.ones((2, 2), bool)))]
    # an anomaly under the title's grown box in frame 1 (the sponge reaches up to y=10)
    frames, det = perfect_tables()
    frames.loc[8, "nonice_pct"] += 100 * 300 / (W * H)
    extra = pd.DataFrame([(1, "hue-peaks", 10, 0, 30, 4),    # centred on the title
                          (8, "hue-peaks", 5, 32, 25, 38),   # on the algal background
                          (3, "hue-peaks", 59, 39, 63, 43),  # on a particle
                          (5, "hue-peaks", 80, 40, 90, 48)],  # on nothing
                         columns=det.columns)
    run = write_run(tmp_path / "run", frames, pd.concat([det, extra]), doc)
    res = evaluate_run(run, run / "truth.json")
    s = res["methods"]["hue-peaks"]
    assert s["detections"]["false"] == 4 and s["detections"]["true"] == 3
    assert s["false_by_cause"] == {"overlay": dict(detections=1, frames=1),
                                   "algae-background": dict(detections=1, frames=1),
                                   "particles": dict(detections=1, frames=1),
                                   "other": dict(detections=1, frames=1)}
    assert res["colour"]["within_pct"] == 100.0
    assert load_truth(run / "truth.json").frames.loc[8, "algae_coverage"] == 0.06


def test_box_sums_count_the_mask_inside_each_box_either_way():
    from icemap.evaluate.scoring import _box_sums

    rng = np.random.default_rng(3)
    mask = rng.random((40, 64)) < 0.3
    x0, y0 = rng.integers(0, 60, 50), rng.integers(0, 36, 50)
    x1, y1 = x0 + rng.integers(0, 5, 50), y0 + rng.integers(0, 5, 50)
    want = [int(mask[b:d, a:c].sum()) for a, b, c, d in zip(x0, y0, x1, y1)]
    assert _box_sums(mask, x0, y0, x1, y1).tolist() == want  # small boxes: counted one by one
    big = np.zeros(40, int), np.zeros(40, int), np.full(40, 64), np.full(40, 40)
    assert _box_sums(mask, *big).tolist() == [int(mask.sum())] * 40  # integral image
