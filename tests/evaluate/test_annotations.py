"""``icemap evaluate`` against box annotations (VIAME, COCO, Pascal VOC): IoU one-to-one matching
on the annotated frames only, with every count worked out by hand below.

Frames 0..9 of 100x50. Truth: a sponge (track 0) at (10, 10, 20, 20) in frames 1 and 2, an ice
crack (track 1, texture-only) at (50, 20, 60, 30) in frame 6, green algae (track 2) at
(70, 5, 90, 25) in frame 8. perfect_tables' detections against it:
points  f1 (12,12,18,18) IoU 36/100 = 0.36, f2 the same, f6 (50,26,56,30) 24/100 = 0.24,
        f8 (75,10,85,20) 100/400 = 0.25: 4 false, 0 true.
hue-*   f1 (10,10,20,20) IoU 1; f2 (11,11,19,19) 64/100 = 0.64; f8 exact: 3 true; the crack is
        not scored for them (texture-only), so 3 truth boxes, all found.
"""

import json
import logging

import pandas as pd
import pytest
from click.testing import CliRunner
from test_evaluate import VIAME, perfect_tables, write_run

from icemap.cli.main import cli
from icemap.evaluate import evaluate_run
from icemap.evaluate.annotations import iou, match_boxes


def test_viame_by_frame_number_only_annotated_frames_are_scored(tmp_path):
    frames, det = perfect_tables()
    run = write_run(tmp_path / "run", frames, det)
    (tmp_path / "dive.csv").write_text(VIAME)
    res = evaluate_run(run, tmp_path / "dive.csv")
    assert res["truth"]["kind"] == "viame" and "paper" not in res
    assert res["frames"]["evaluated"] == 4  # frames 1, 2, 6, 8
    p = res["methods"]["points"]
    assert p["detections"] == dict(total=4, true=0, false=4, dont_care=0, precision_pct=0.0)
    assert p["boxes"] == dict(truth=4, found=0, missed=4, recall_pct=0.0)
    for m in ("hue-peaks", "hue-threshold"):
        s = res["methods"][m]
        assert s["detections"]["true"] == 3 and s["detections"]["false"] == 0, m
        assert s["boxes"] == dict(truth=3, found=3, missed=0, recall_pct=100.0), m
        assert s["per_class"] == {"green algae": dict(boxes=1, found=1, recall_pct=100.0),
                                  "sponge": dict(boxes=2, found=2, recall_pct=100.0)}
        assert s["anomalies"]["detected_ids"] == [0, 2]
    md = (run / "evaluation.md").read_text()
    assert "Precision and recall" in md and "paper (Table" not in md and "18 / 24" not in md


def test_one_to_one_and_a_whole_frame_box_is_no_hit(tmp_path):
    frames, det = perfect_tables()
    extra = pd.DataFrame([(1, "hue-peaks", 10, 10, 20, 20),      # the sponge a second time
                          (1, "hue-threshold", 0, 0, 100, 50)],  # the whole frame
                         columns=det.columns)
    run = write_run(tmp_path / "run", frames, pd.concat([det, extra], ignore_index=True))
    (tmp_path / "dive.csv").write_text(VIAME)
    res = evaluate_run(run, tmp_path / "dive.csv")["methods"]
    assert res["hue-peaks"]["detections"]["true"] == 3
    assert res["hue-peaks"]["detections"]["false"] == 1
    # IoU of the frame with the sponge: 100 / 5000 = 0.02
    assert res["hue-threshold"]["detections"]["false"] == 1
    assert res["hue-threshold"]["boxes"]["found"] == 3  # its own exact boxes still hit


def test_iou_threshold_and_exhaustive(tmp_path):
    frames, det = perfect_tables()
    extra = pd.DataFrame([(4, "points", 0, 0, 5, 5)], columns=det.columns)
    run = write_run(tmp_path / "run", frames, pd.concat([det, extra], ignore_index=True))
    (tmp_path / "dive.csv").write_text(VIAME)
    # frame 4 is not listed: not scored ...
    assert evaluate_run(run, tmp_path / "dive.csv")["methods"]["points"]["detections"][
        "false"] == 4
    # ... unless the CSV says every frame was looked at
    res = evaluate_run(run, tmp_path / "dive.csv", exhaustive=True)
    assert res["frames"]["evaluated"] == 10
    assert res["methods"]["points"]["detections"]["false"] == 5
    # at IoU >= 0.3 points' f1 and f2 boxes (0.36) hit the sponge
    s = evaluate_run(run, tmp_path / "dive.csv", min_iou=0.3)["methods"]["points"]
    assert s["detections"]["true"] == 2 and s["boxes"]["found"] == 2


def test_viame_by_image_name(tmp_path):
    frames, det = perfect_tables()
    frames["file"] = [f"img_{i:02d}.png" for i in range(10)]
    run = write_run(tmp_path / "run", frames, det)
    # the frame column is another file's index; the image names say which frame
    lines = [ln for ln in VIAME.splitlines() if not ln.startswith("#")]
    rows = []
    for ln in lines:
        c = ln.split(",")
        c[1], c[2] = f"img_{int(c[2]):02d}.png", str(100 + int(c[2]))
        rows.append(",".join(c))
    (tmp_path / "named.csv").write_text("\n".join(rows) + "\n")
    res = evaluate_run(run, tmp_path / "named.csv")
    assert res["frames"]["evaluated"] == 4
    assert res["methods"]["hue-peaks"]["boxes"]["found"] == 3


def test_no_annotated_frame_in_the_run_is_an_error(tmp_path):
    frames, det = perfect_tables()
    run = write_run(tmp_path / "run", frames, det)
    rows = [ln.replace("mission.mp4,", "mission.mp4,10") for ln in VIAME.splitlines()
            if not ln.startswith("#")]  # frames 101, 102, 106, 108
    (tmp_path / "other.csv").write_text("\n".join(rows) + "\n")
    result = CliRunner().invoke(cli, ["evaluate", str(run), "--truth", str(tmp_path / "other.csv")])
    assert result.exit_code == 2, result.output
    assert result.output.count("\n") == 1 and "no annotated frame" in result.output
    assert "101..108" in result.output and "--truth-frame-offset" in result.output
    # shifted back onto the run, it scores as the original
    result = CliRunner().invoke(cli, ["evaluate", str(run), "--truth", str(tmp_path / "other.csv"),
                                      "--truth-frame-offset", "-100"])
    assert result.exit_code == 0, result.output
    assert "hue-peaks      precision 100.0 % (3 of 3 detections), recall 100.0 % (3 of 3" in \
        result.output
    assert "paper" not in result.output


def test_frames_outside_the_run_are_counted_in_a_warning(tmp_path, caplog):
    frames, det = perfect_tables()
    run = write_run(tmp_path / "run", frames, det)
    (tmp_path / "dive.csv").write_text(VIAME + "3,mission.mp4,50,1,1,5,5,1,-1,sponge,1\n")
    with caplog.at_level(logging.WARNING, logger="icemap"):
        res = evaluate_run(run, tmp_path / "dive.csv")
    assert res["frames"]["evaluated"] == 4 and res["truth"]["unmatched_frames"] == 1
    assert "1 of 5 annotated frames" in caplog.text


def coco_doc(scale=2):
    """The VIAME truth as COCO at twice the run's size, with an annotated-empty image 3."""
    boxes = {1: (10, 10, 20, 20, 1), 2: (10, 10, 20, 20, 1), 6: (50, 20, 60, 30, 2),
             8: (70, 5, 90, 25, 3)}
    images = [dict(id=i + 1, file_name=f"frames/frame_{f:04d}.jpg", width=100 * scale,
                   height=50 * scale) for i, f in enumerate([1, 2, 3, 6, 8])]
    ids = {f: i + 1 for i, f in enumerate([1, 2, 3, 6, 8])}
    anns = [dict(id=k, image_id=ids[f], category_id=c,
                 bbox=[x0 * scale, y0 * scale, (x1 - x0) * scale, (y1 - y0) * scale])
            for k, (f, (x0, y0, x1, y1, c)) in enumerate(boxes.items(), 1)]
    return dict(images=images, annotations=anns,
                categories=[dict(id=1, name="sponge"), dict(id=2, name="ice crack"),
                            dict(id=3, name="green algae")])


def test_coco_by_file_name_rescaled_with_an_empty_image(tmp_path, caplog):
    frames, det = perfect_tables()
    extra = pd.DataFrame([(3, "hue-peaks", 30, 30, 40, 40)], columns=det.columns)
    run = write_run(tmp_path / "run", frames, pd.concat([det, extra], ignore_index=True))
    (tmp_path / "coco.json").write_text(json.dumps(coco_doc()))
    with caplog.at_level(logging.WARNING, logger="icemap"):
        res = evaluate_run(run, tmp_path / "coco.json")
    assert "drawn on 200x100 images: rescaled to the run's 100x50" in caplog.text
    assert res["truth"]["kind"] == "coco" and res["frames"]["evaluated"] == 5
    s = res["methods"]["hue-peaks"]
    # frame 3 was annotated and holds nothing: the detection there is false
    assert s["detections"]["true"] == 3 and s["detections"]["false"] == 1
    assert s["false_frames"] == [3]
    assert s["boxes"]["found"] == 3


def test_voc_folder_numbered_from_one(tmp_path):
    frames, det = perfect_tables()
    run = write_run(tmp_path / "run", frames, det)
    voc = tmp_path / "voc"
    voc.mkdir()
    truth = {1: [("sponge", 10, 10, 20, 20)], 2: [("sponge", 10, 10, 20, 20)], 5: [],
             6: [("ice crack", 50, 20, 60, 30)], 8: [("green algae", 70, 5, 90, 25)]}
    for f, objs in truth.items():
        body = "".join(f"<object><name>{n}</name><bndbox><xmin>{a}</xmin><ymin>{b}</ymin>"
                       f"<xmax>{c}</xmax><ymax>{d}</ymax></bndbox></object>"
                       for n, a, b, c, d in objs)
        # numbered from 1, and <filename> names one image for all, as MBARI's files do
        (voc / f"f{f + 1:06d}.xml").write_text(
            f"<annotation><filename>all.png</filename><size><width>100</width>"
            f"<height>50</height></size>{body}</annotation>")
    res = evaluate_run(run, voc, frame_offset=-1)
    assert res["truth"]["kind"] == "voc" and res["frames"]["evaluated"] == 5  # 5 is empty
    assert res["methods"]["hue-peaks"]["boxes"] == dict(truth=3, found=3, missed=0,
                                                        recall_pct=100.0)
    # without the offset the boxes fall one frame late: f1's sponge is sought in frame 2, ...
    late = evaluate_run(run, voc)["methods"]["hue-peaks"]
    assert late["boxes"]["found"] == 1  # only frame 2's sponge box (truth of frame 1) hits


def test_match_boxes_takes_the_best_scoring_detection_first():
    det = pd.DataFrame(dict(x0=[0, 0], y0=[0, 0], x1=[10, 10], y1=[10, 9], score=[0.2, 0.9]))
    truth = pd.DataFrame(dict(x0=[0], y0=[0], x1=[10], y1=[10]))
    outcome, j = match_boxes(det, truth, min_iou=0.5, counted=[True])
    assert outcome.tolist() == ["false", "true"] and j.tolist() == [-1, 0]
    assert iou([[0, 0, 10, 10]], [[10, 0, 20, 10]]).tolist() == [[0.0]]


@pytest.mark.skipif(not __import__("pathlib").Path(
    "/work/shared/realdata/mbari-deepsea-track/benthic").is_dir(),
    reason="the real MBARI benthic VOC folder (../shared/realdata) is not on this machine")
def test_the_mbari_benthic_voc_folder_reads_as_is():
    from icemap.evaluate.annotations import load_annotations

    ann = load_annotations("/work/shared/realdata/mbari-deepsea-track/benthic")
    assert ann.kind == "voc" and len(ann.annotated) == 11 and len(ann.boxes) == 11
    assert sorted(ann.annotated["frame"].astype(int)) == list(range(1, 12))
    assert set(ann.boxes["label"]) == {"MICROSTOMUS"}
    assert (ann.boxes["width"] == 2048).all()
