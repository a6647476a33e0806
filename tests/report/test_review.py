"""The review read back (decisions.json), the GeoTIFF rasters, coco.json and the evaluation's
truth matches: answers computed by hand from the synthetic mission of tests/report_outputs.py."""

import json

import numpy as np
import pandas as pd
import pytest
from report_outputs import FOOT_H, FOOT_W, OBJECTS, make_out

from icemap.errors import InputError
from icemap.report import build_report, review_precision
from icemap.report.review import (candidates, load_decisions, match_decisions, run_key)
from icemap.report.tables import load_run


def _decisions(tables, statuses, **extra):
    items = {it["key"]: it for it in candidates(tables)}
    rows = []
    for key, (status, cls) in statuses.items():
        it = items[key]
        rows.append(dict(kind=it["kind"], key=key, status=status, **{"class": cls}, note="",
                         time_s=it["time_s"], t0=it["t0"], t1=it["t1"], x=it["x"], y=it["y"],
                         **extra))
    return {"format": "icemap-review", "version": 1, "run": {"key": run_key(tables)},
            "decisions": rows}


def test_precision_per_method_against_the_decisions(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="geographic", write_source=False)
    t = load_run(out)
    doc = _decisions(t, {"a:1": ("accepted", "algae"), "a:2": ("rejected", None),
                         "a:3": ("accepted", "animal")})
    path = tmp_path / "decisions.json"
    path.write_text(json.dumps(doc))
    rows = {r["method"]: r for r in review_precision(out, path)}
    # points found objects 1 and 2 (one accepted, one rejected); the hue methods 1 and 3
    assert rows["points"] == dict(method="points", anomalies=2, reviewed=2, accepted=1,
                                  rejected=1, precision_pct=50.0)
    assert rows["hue-peaks"]["precision_pct"] == 100.0
    assert rows["hue-threshold"]["reviewed"] == 2


def test_decisions_follow_renumbered_anomalies_by_time_and_position(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="geographic", write_source=False)
    t = load_run(out)
    doc = _decisions(t, {"a:1": ("accepted", "algae"), "a:2": ("rejected", None)})
    # a re-analysis numbered them the other way round: same keys now name other anomalies
    for d in doc["decisions"]:
        d["key"] = {"a:1": "a:2", "a:2": "a:1"}[d["key"]]
    matched = match_decisions(doc, candidates(t))
    assert matched["a:1"]["status"] == "accepted" and matched["a:1"]["class"] == "algae"
    assert matched["a:2"]["status"] == "rejected"
    # a decision far from every candidate applies to none
    doc["decisions"][0].update(key="a:9", x=1e6)
    assert "a:9" not in match_decisions(doc, candidates(t))


def test_bad_review_files_are_one_line_errors(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_decisions(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("track,frame\n1,2\n")
    with pytest.raises(InputError, match="not valid JSON"):
        load_decisions(bad)
    bad.write_text(json.dumps({"format": "other"}))
    with pytest.raises(InputError, match="not an icemap review export"):
        load_decisions(bad)
    bad.write_text(json.dumps({"format": "icemap-review", "decisions": [
        {"kind": "anomaly", "key": "a:1", "status": "maybe"}]}))
    with pytest.raises(InputError, match="status 'maybe'"):
        load_decisions(bad)


@pytest.mark.parametrize("nav, crs", [("epsg3031", "EPSG:3031"), ("geographic", None)])
def test_geotiffs_have_the_runs_crs_and_grid(tmp_path, fast_features, nav, crs):
    import rasterio

    out = make_out(tmp_path / "out", nav=nav, write_source=False)
    build_report(out)
    t = load_run(out)
    det = pd.read_csv(out / "detections.csv")
    names = {p.stem for p in (out / "maps").glob("*.tif")}
    assert names == {"texture_pct", "nonice_pct", "coverage"}  # no colour_novelty_pct column
    cell = min(FOOT_W, FOOT_H) / 4
    for name in names:
        with rasterio.open(out / "maps" / f"{name}.tif") as r:
            if crs:
                assert r.crs.to_epsg() == 3031
            else:
                assert r.crs == rasterio.crs.CRS.from_user_input(t.coordinates["crs"])
            assert r.dtypes == ("float32",) and np.isnan(r.nodata)
            assert r.transform.a == pytest.approx(cell) and r.transform.e == pytest.approx(-cell)
            band = r.read(1)
            # every detection's world position falls in a cell some footprint covered
            for x, y in zip(det["world_x"], det["world_y"]):
                row, col = r.index(x, y)
                assert np.isfinite(band[row, col]), (name, x, y)
            if name == "coverage":
                assert np.nanmax(band) >= 2 and np.nanmin(band) >= 1
            if name == "texture_pct":
                # the vehicle's first leg (x < 5 m) is textured ice: 80 % +- 3 % by construction
                row, col = r.index(*(t.frames.loc[1, ["x", "y"]].to_numpy(float)))
                assert 70 < band[row, col] < 90


def test_colour_novelty_raster_when_the_column_is_there(tmp_path, fast_features):
    import rasterio

    out = make_out(tmp_path / "out", nav="epsg3031", write_source=False)
    f = pd.read_csv(out / "frames.csv")
    f["colour_novelty_pct"] = 7.5
    f.to_csv(out / "frames.csv", index=False)
    build_report(out)
    with rasterio.open(out / "maps" / "colour_novelty_pct.tif") as r:
        band = r.read(1)
    assert np.nanmin(band) == pytest.approx(7.5) and np.nanmax(band) == pytest.approx(7.5)


def test_no_geotiffs_without_a_crs(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="local", write_source=False)
    (out / "maps").mkdir()
    (out / "maps" / "texture_pct.tif").write_bytes(b"stale")
    page = build_report(out)
    assert not list((out / "maps").glob("*.tif"))
    assert "No GeoTIFFs in maps/" in page.read_text(encoding="utf-8")


def test_coco_json_loads_in_kwcoco_as_a_video(tmp_path, fast_features):
    kwcoco = pytest.importorskip("kwcoco")
    out = make_out(tmp_path / "out", nav="local", write_source=False)
    build_report(out)
    ds = kwcoco.CocoDataset(str(out / "coco.json"))
    det = pd.read_csv(out / "detections.csv")
    assert ds.n_annots == len(det) and ds.n_videos == 1
    assert ds.n_images == det["frame"].nunique()
    from icemap.methods import default_methods

    # a category per method that ran (the fixture's run.json names none: the defaults)
    assert sorted(c["name"] for c in ds.cats.values()) == sorted(default_methods())
    frames = sorted(img["frame_index"] for img in ds.imgs.values())
    assert frames == sorted(det["frame"].unique())
    assert ds.validate(missing=False)["errors"] == []
    # one track per (anomaly, method), as in viame.csv; the boxes are x, y, w, h
    viame = pd.read_csv(out / "viame.csv", comment="#", header=None)
    assert len(ds.index.trackid_to_aids) == viame[0].nunique()
    first = det.iloc[0]
    ann = next(a for a in ds.anns.values() if ds.imgs[a["image_id"]]["frame_index"]
               == first["frame"] and a["bbox"][0] == first["x0"])
    assert ann["bbox"] == [first["x0"], first["y0"], first["x1"] - first["x0"],
                           first["y1"] - first["y0"]]


def _sim_truth(path, tables):
    """A simulator-format truth.json with the three objects of report_outputs, and their boxes in
    every frame where a detection of them lies (so matching is exact)."""
    det = pd.read_csv(tables.out_dir / "detections.csv")
    frames = []
    for f in sorted(tables.frames["frame"]):
        an = []
        for k, g in det[det["frame"] == f].groupby("anomaly_id"):
            an.append(dict(id=int(k), visible_px=400, box=[int(g.x0.min()), int(g.y0.min()),
                                                           int(g.x1.max()), int(g.y1.max())]))
        frames.append(dict(frame=int(f), ice_type="first-year", ice_fractions={"first-year": 1},
                           nonice_fraction=0.0, anomalies=an))
    anomalies = [dict(id=i + 1, kind=k, color_class="texture-only" if c is None else "non-blue",
                      x=x, y=y, outline_xy=[[x - .3, y - .3], [x + .3, y - .3], [x + .3, y + .3]])
                 for i, (x, y, _m, c, _h), k in zip(range(3), OBJECTS,
                                                    ("algae", "crack", "sponge"))]
    path.write_text(json.dumps(dict(format="icemap-sim-truth", frame_size=[192, 108],
                                    anomalies=anomalies, frames=frames)))
    return path


def test_evaluation_matches_truth_ids_to_icemap_ids(tmp_path, fast_features):
    from icemap.evaluate import evaluate_run

    out = make_out(tmp_path / "out", nav="local", write_source=False)
    truth = _sim_truth(tmp_path / "truth.json", load_run(out))
    result = evaluate_run(out, truth)
    det = pd.read_csv(out / "detections.csv")
    rows = {(r["truth_id"], r["method"]): r for r in result["matches"]}
    # report_outputs' anomaly k is object k: each truth id is found by its object's methods
    for k, (_x, _y, methods, colour, _h) in enumerate(OBJECTS, 1):
        for m in methods:
            if colour is None and m != "points":
                continue
            r = rows[(k, m)]
            assert r["anomaly_id"] == k
            assert r["first_frame"] == det.loc[(det.anomaly_id == k) & (det.method == m),
                                               "frame"].min()
    md = (out / "evaluation.md").read_text()
    assert "| truth id | kind | class | method | icemap anomaly | first detected frame |" in md
    page = build_report(out, truth=truth).read_text(encoding="utf-8")
    section = page[page.index('id="truth-matches"'):]
    assert 'href="#anomaly-2"' in section[:section.index("</table>")]
    # the truth map is drawn in the run's frame, not copied from the simulator
    assert (out / "assets" / "maps" / "truth_map.png").is_file()
    assert "east to the right" in page


def test_review_classes_come_from_the_config(tmp_path, fast_features):
    from icemap.config import AnalysisConfig, ConfigError, load_config

    assert AnalysisConfig().report.review_classes[0] == "animal"
    cfg = load_config({"report": {"review_classes": ["seal", "fish"], "raster_cell_m": 0.5}})
    assert cfg.report.review_classes == ("seal", "fish")
    with pytest.raises(ConfigError, match="report.review_classes must be a non-empty list"):
        load_config({"report": {"review_classes": []}})
    out = make_out(tmp_path / "out", nav="local", write_source=False)
    run = json.loads((out / "run.json").read_text())
    run["config"]["report"] = {"review_classes": ["seal", "fish"]}
    (out / "run.json").write_text(json.dumps(run))
    html = build_report(out).read_text(encoding="utf-8")
    assert '"classes": ["seal", "fish"]' in html


def test_frame_of_interest_labels_never_overlap():
    from icemap.report.series import _label_rows

    xs = np.array([0.0, 1.0, 1.5, 10.0, 2.0])
    rows = _label_rows(xs, np.full(5, 2.0))
    for r in set(rows):
        mine = np.sort(xs[rows == r])
        assert np.all(np.diff(mine) > 2.0)
    assert rows[3] == 0  # a label with room stays on the top row


def test_frame_labels_of_one_object_are_one_label_and_labels_never_overlap():
    from icemap.report.frames import _draw_labels, _label_groups

    # four methods' anomalies on one object, a fifth anomaly beside it, a sixth far away
    boxes = {21: (100, 100, 140, 140), 45: (102, 101, 141, 139), 69: (99, 98, 142, 141),
             89: (101, 100, 140, 142), 7: (141, 100, 170, 130), 3: (10, 10, 30, 30)}
    groups = _label_groups(boxes)
    assert [ids for ids, _ in groups] == [[3], [7], [21, 45, 69, 89]]
    img = np.zeros((200, 300, 3), np.uint8)
    rects = _draw_labels(img, boxes, font_scale=0.42, lw=1, gap=2)
    assert len(rects) == 3
    for i, a in enumerate(rects):
        for b in rects[i + 1:]:
            assert a[2] < b[0] or a[0] > b[2] or a[3] < b[1] or a[1] > b[3], (a, b)
