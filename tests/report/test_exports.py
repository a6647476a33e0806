import io
import json
import xml.etree.ElementTree as ET

import geojson
import numpy as np
import pandas as pd
import pytest
from report_outputs import ORIGIN, make_out
from pyproj import Transformer

from icemap.report import write_exports
from icemap.report.exports import KML_NS, VIAME_COLUMNS, viame_tracks

K = {"k": KML_NS}


def _read_viame(path):
    text = path.read_text(encoding="utf-8")
    df = pd.read_csv(io.StringIO(text), comment="#", header=None, names=VIAME_COLUMNS)
    return text, df


def test_geojson_is_valid_rfc7946_points_in_wgs84(tmp_path):
    out = make_out(tmp_path / "out", nav="geographic", write_source=False)
    written = write_exports(out)
    assert written["anomalies.geojson"] == out / "anomalies.geojson"
    obj = geojson.loads((out / "anomalies.geojson").read_text(encoding="utf-8"))
    assert obj.is_valid, obj.errors()
    assert obj["type"] == "FeatureCollection" and "crs" not in obj  # RFC 7946: WGS84 only
    feats = obj["features"]
    assert [f["properties"]["anomaly_id"] for f in feats] == [1, 2, 3]
    for f in feats:
        lon, lat = f["geometry"]["coordinates"]
        assert f["geometry"]["type"] == "Point"
        assert -180 <= lon <= 180 and -90 <= lat <= 90
        assert abs(lat - ORIGIN[0]) < 0.01 and abs(lon - ORIGIN[1]) < 0.01  # McMurdo, not 0,0
    p = feats[0]["properties"]
    assert p["methods"] == ["points", "hue-peaks", "hue-threshold"]
    assert set(p) >= {"first_frame", "last_frame", "best_frame", "best_time_s", "size_m",
                      "first_time_s", "last_time_s"}
    assert p["size_m"] == 0.5
    assert feats[1]["properties"]["methods"] == ["points"]


def test_geojson_positions_match_the_tables(tmp_path):
    out = make_out(tmp_path / "out", nav="geographic", write_source=False)
    write_exports(out)
    an = pd.read_csv(out / "anomalies.csv")
    feats = json.loads((out / "anomalies.geojson").read_text())["features"]
    for f, (_, row) in zip(feats, an.iterrows()):
        assert f["geometry"]["coordinates"] == pytest.approx([row.lon, row.lat], abs=1e-7)


def test_projected_crs_is_converted_to_lonlat(tmp_path):
    out = make_out(tmp_path / "out", nav="epsg3031", write_source=False)
    write_exports(out)
    feats = json.loads((out / "anomalies.geojson").read_text())["features"]
    an = pd.read_csv(out / "anomalies.csv")
    lon, lat = Transformer.from_crs("EPSG:3031", "EPSG:4326", always_xy=True).transform(
        an["world_x"].to_numpy(), an["world_y"].to_numpy())
    got = np.array([f["geometry"]["coordinates"] for f in feats])
    np.testing.assert_allclose(got[:, 0], lon, atol=1e-7)
    np.testing.assert_allclose(got[:, 1], lat, atol=1e-7)
    assert (got[:, 1] < -60).all()  # Antarctica


def test_kml_parses_and_has_the_placemarks(tmp_path):
    out = make_out(tmp_path / "out", nav="geographic", write_source=False)
    # thumbnails of an earlier report are used in the balloons
    (out / "assets" / "anomalies").mkdir(parents=True)
    (out / "assets" / "anomalies" / "anomaly_0001.jpg").write_bytes(b"jpg")
    write_exports(out)
    root = ET.parse(out / "anomalies.kml").getroot()
    assert root.tag == f"{{{KML_NS}}}kml"
    pms = root.findall("k:Document/k:Placemark", K)
    assert [pm.findtext("k:name", namespaces=K) for pm in pms] == \
        ["Anomaly 1", "Anomaly 2", "Anomaly 3"]
    gj = json.loads((out / "anomalies.geojson").read_text())["features"]
    for pm, f in zip(pms, gj):
        lon, lat, _alt = map(float, pm.findtext("k:Point/k:coordinates", namespaces=K).split(","))
        assert [lon, lat] == pytest.approx(f["geometry"]["coordinates"], abs=1e-7)
        data = {d.get("name"): d.findtext("k:value", namespaces=K)
                for d in pm.findall("k:ExtendedData/k:Data", K)}
        assert data["anomaly_id"] == str(f["properties"]["anomaly_id"])
        assert data["best_frame"] == str(f["properties"]["best_frame"])
    balloon = pms[0].findtext("k:description", namespaces=K)
    assert "<img src='assets/anomalies/anomaly_0001.jpg'" in balloon
    assert "<img" not in pms[1].findtext("k:description", namespaces=K)


def test_local_positions_write_no_geojson_or_kml(tmp_path):
    out = make_out(tmp_path / "out", nav="local", write_source=False)
    (out / "anomalies.geojson").write_text("{}")  # stale, from an earlier geographic build
    written = write_exports(out)
    assert written["anomalies.geojson"] is None and written["anomalies.kml"] is None
    assert not (out / "anomalies.geojson").exists() and not (out / "anomalies.kml").exists()
    assert (out / "viame.csv").is_file()


def test_viame_csv_reads_with_pandas_and_opens_in_dive(tmp_path):
    out = make_out(tmp_path / "out", nav="geographic", write_source=False)
    write_exports(out)
    text, df = _read_viame(out / "viame.csv")
    lines = text.splitlines()
    assert lines[0].startswith("# 1: Detection or Track-id,")
    assert lines[1].startswith("# metadata,fps: 1")
    det = pd.read_csv(out / "detections.csv")
    assert len(df) == len(det)
    assert list(df.columns) == VIAME_COLUMNS
    assert (df["target_length"] == -1).all()
    assert set(df["class"]) == {"points", "hue-peaks", "hue-threshold"}
    assert df["video_or_image"].str.startswith("frames_src").all()
    # no track holds two boxes in one frame
    assert not df.duplicated(["track_id", "frame"]).any()
    assert (df["br_x"] > df["tl_x"]).all() and (df["br_y"] > df["tl_y"]).all()
    assert df["confidence"].between(0, 1).all()
    # each track is one anomaly and one method
    merged = df.merge(det, left_on=["frame", "tl_x", "tl_y", "br_x", "br_y", "class"],
                      right_on=["frame", "x0", "y0", "x1", "y1", "method"])
    assert len(merged) == len(df)
    per_track = merged.groupby("track_id").agg(a=("anomaly_id", "nunique"),
                                               m=("method", "nunique"))
    assert (per_track == 1).all().all()
    # anomaly 1 has a fragmented second hue-threshold box per frame: it got a second track
    a1 = merged[(merged["anomaly_id"] == 1) & (merged["method"] == "hue-threshold")]
    assert a1["track_id"].nunique() == 2
    # all other (anomaly, method) pairs are a single track
    assert merged.groupby(["anomaly_id", "method"])["track_id"].nunique().sum() == \
        len(merged.groupby(["anomaly_id", "method"])) + 1


def test_viame_tracks_split_same_frame_boxes_and_keep_unlinked_apart():
    d = pd.DataFrame({
        "frame": [0, 0, 1, 1, 2, 2],
        "method": ["points"] * 6,
        "anomaly_id": [1, 1, 1, np.nan, np.nan, 1],
        "score": [0.5, 0.9, 0.7, 0.1, 0.2, 0.3],
    })
    t = viame_tracks(d)
    pairs = pd.DataFrame({"t": t, "f": d["frame"]})
    assert not pairs.duplicated().any()
    # the best-scoring box of frame 0 continues in the main track with frames 1 and 2
    assert t[1] == t[2] == t[5]
    assert t[0] != t[1]
    assert t[3] != t[4] and {t[3], t[4]}.isdisjoint({t[0], t[1]})
    assert set(t) == {0, 1, 2, 3}


def test_viame_tracks_lead_with_the_primary_method():
    # points is seen first (frame 0), but adaptive is the primary: its tracks are numbered first
    d = pd.DataFrame({"frame": [0, 1, 3, 5, 6], "anomaly_id": [3, 3, 1, 2, 4],
                      "method": ["points", "points", "adaptive", "adaptive", "hue-peaks"],
                      "score": 0.5})
    t = viame_tracks(d, ["adaptive", "points"])
    assert list(t) == [2, 2, 0, 1, 3]  # adaptive by first frame, then points, then the rest
    assert list(viame_tracks(d)) == [3, 3, 0, 1, 2]  # no order given: methods by name


def test_viame_without_detections_is_just_the_header(tmp_path):
    out = make_out(tmp_path / "out", nav=None, write_source=False)
    det = pd.read_csv(out / "detections.csv").iloc[0:0]
    det.to_csv(out / "detections.csv", index=False)
    write_exports(out)
    text, df = _read_viame(out / "viame.csv")
    assert len(df) == 0 and "fps: 1" in text


def test_streamed_exports_do_not_depend_on_the_chunk_size(tmp_path, monkeypatch):
    # viame.csv and coco.json are written a chunk of rows at a time; the files must be the
    # same whatever the chunk, and the COCO file one valid document (commas between chunks)
    import kwcoco

    from icemap.report import exports

    out = make_out(tmp_path / "out", nav="geographic", write_source=False)
    write_exports(out)
    whole = {n: (out / n).read_text(encoding="utf-8") for n in ("viame.csv", "coco.json")}
    det = pd.read_csv(out / "detections.csv")
    assert len(det) > 7  # several chunks of 3 below, and one that is not full
    monkeypatch.setattr(exports, "CHUNK_ROWS", 3)
    write_exports(out)
    assert (out / "viame.csv").read_text(encoding="utf-8") == whole["viame.csv"]
    chunked = (out / "coco.json").read_text(encoding="utf-8")
    assert chunked == whole["coco.json"]
    ds = kwcoco.CocoDataset(str(out / "coco.json"))
    assert ds.n_annots == len(det) and ds.n_images == det["frame"].nunique()


@pytest.mark.slow
def test_an_export_is_one_function_and_one_entry(tmp_path, monkeypatch, fast_features):
    """docs/architecture.md's recipe, done: a toy export (one line per anomaly) written by
    ``icemap report`` and listed in the page from its entry alone; one that does not apply is
    skipped with its reason."""
    from icemap.report import build_report, exports

    def anomaly_lines(tables, thumbs):
        a = tables.anomalies
        yield "anomaly_id,best_frame,n_frames\n"
        for r in a.itertuples():
            yield f"{r.anomaly_id},{r.best_frame},{r.n_frames}\n"

    toy = exports.Export("anomalies.txt", "one line per anomaly (a toy)", anomaly_lines)
    never = exports.Export("never.txt", "needs a truth", lambda t, _: "x",
                           lambda t: "no truth: give --truth")
    monkeypatch.setattr(exports, "EXPORTS", (*exports.EXPORTS, toy, never))
    out = make_out(tmp_path / "out", nav="geographic")
    build_report(out)
    written = pd.read_csv(out / "anomalies.txt")
    anomalies = pd.read_csv(out / "anomalies.csv")
    assert written.values.tolist() == anomalies[["anomaly_id", "best_frame",
                                                 "n_frames"]].values.tolist()
    assert len(written) > 0 and not (out / "never.txt").exists()
    page = (out / "report.html").read_text()
    assert "anomalies.txt" in page and "one line per anomaly (a toy)" in page
    assert "No never.txt: no truth: give --truth." in page
