import json
import logging
import re
from html.parser import HTMLParser

import cv2
import numpy as np
import pandas as pd
import pytest
from report_outputs import HOSTILE, make_out

from icemap.errors import InputError
from icemap.report import build_report

pytestmark = pytest.mark.slow  # whole reports: maps, plots, frames of interest


class _Page(HTMLParser):
    """Collects what the tests look at; fails on unbalanced tags."""

    VOID = frozenset({"meta", "img", "br", "link", "input", "hr", "source", "wbr"})

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.stack, self.images, self.links, self.ids, self.text = [], [], [], set(), []
        self.rows = 0
        self.scripts = 0
        self.script_attrs = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.images.append(a.get("src"))
        if tag == "a" and "href" in a:
            self.links.append(a["href"])
        if tag == "script":
            self.scripts += 1
            self.script_attrs.append(a)
        if "id" in a:
            self.ids.add(a["id"])
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if tag in self.VOID:
            return
        assert self.stack and self.stack[-1] == tag, f"</{tag}> closes <{self.stack[-1:]}>"
        self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


def _parse(page):
    html = page.read_text(encoding="utf-8")
    p = _Page()
    p.feed(html)
    p.close()
    assert p.stack == [], f"unclosed tags {p.stack}"
    return html, p, " ".join(" ".join(p.text).split())


def test_build_report_writes_everything(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="geographic")
    page = build_report(out)
    assert page == out / "report.html"
    for name in ("texture", "colour", "detections_points", "detections_hue-peaks",
                 "detections_hue-threshold", "footprints", "anomalies", "time_series"):
        png = out / "assets" / "maps" / f"{name}.png"
        assert png.stat().st_size > 10_000, name
        assert cv2.imread(str(png)).std() > 15
    for f in (out / "anomalies.geojson", out / "anomalies.kml", out / "viame.csv"):
        assert f.is_file()
    html, p, text = _parse(page)
    # every image is a local file inside OUT
    assert p.images and all((out / src).is_file() for src in p.images)
    assert not re.search(r"https?://", html)
    # one inline script and its JSON data, nothing loaded from anywhere
    assert p.scripts == 2 and not any("src" in a for a in p.script_attrs)
    assert [a.get("type") for a in p.script_attrs] == ["application/json", None]
    data = json.loads(re.search(r'<script type="application/json" id="icemap-data">(.*?)</script>',
                                html, re.S).group(1))
    an = pd.read_csv(out / "anomalies.csv")
    assert data["anomalies"]["id"] == list(an["anomaly_id"])
    assert [i["key"] for i in data["foi"]] == [f"f:{f}" for f in
                                               pd.read_csv(out / "frames_of_interest.csv")["frame"]]
    assert data["classes"][:3] == ["animal", "algae", "crack"]
    # the gallery in rank order, with full-size images behind the thumbnails
    foi = pd.read_csv(out / "frames_of_interest.csv")
    cards = [int(m) for m in re.findall(r'id="frame-(\d+)"', html)]
    assert cards == list(foi.sort_values("rank")["frame"])
    for f in cards:
        assert (out / "assets" / "foi" / f"frame_{f:07d}.jpg").is_file()
        assert (out / "assets" / "foi" / f"frame_{f:07d}_cover.png").is_file()
    # the table of unique anomalies (drawn by the page's script from these columns, a page at
    # a time) with their world coordinates and their methods as a bit mask
    an = pd.read_csv(out / "anomalies.csv")
    cols = data["anomalies"]
    assert "anomaly-rows" in p.ids and "Unique anomalies" in text
    assert cols["lat"] == pytest.approx(list(an["lat"]), abs=1e-6)
    assert cols["x"] == pytest.approx(list(an["world_x"]), abs=0.005)
    assert [[m for b, m in enumerate(data["methods"]) if mask >> b & 1] for mask in cols["m"]] \
        == [sorted(s.split(";"), key=data["methods"].index) for s in an["methods"]]
    # summary: inputs, frames, settings that differ from the defaults
    assert "gftt.min_distance" in text and "frames analysed" in text
    # links to the exports and tables
    assert {"anomalies.geojson", "anomalies.kml", "viame.csv", "anomalies.csv"} <= set(p.links)


def test_full_frames_are_not_copied_wholesale(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="geographic")
    build_report(out, max_gallery=2)
    full = [f for f in (out / "assets" / "foi").glob("frame_*.jpg") if "_" not in f.stem[6:]]
    assert len(full) == 2
    assert len(list((out / "assets" / "foi").glob("frame_???????_thumb.jpg"))) == 2
    assert len(list((out / "assets" / "foi").glob("frame_???????_clean.jpg"))) == 2


def test_hostile_file_name_is_escaped(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="local", source_name=HOSTILE, write_source=False)
    html, p, text = _parse(build_report(out))
    assert "<script>alert(1)" not in html and p.scripts == 2
    assert "&lt;script&gt;alert(1)&lt;/script&gt;.mp4" in html
    assert HOSTILE in text
    # in the review script's data it is JSON with <, > escaped, so it cannot close the element
    blob = re.search(r'id="icemap-data">(.*?)</script>', html, re.S).group(1)
    assert "\\u003cscript\\u003ealert(1)" in blob
    assert json.loads(blob)["run"]["source"] == HOSTILE


def test_evaluation_is_the_tables_of_evaluation_md_escaped(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="local", write_source=False)
    (out / "evaluation.json").write_text(json.dumps({
        "truth": {"path": "truth/truth.json"},
        "methods": {"points": {"anomalies": {"detected_ids": [1, 2]}}},
        "frames": {"frame_size": [1280, 720]},
    }), encoding="utf-8")
    (out / "evaluation.md").write_text(
        "# icemap evaluation\n\n- truth: `<img src=x onerror=alert(1)>`\n\n"
        "## Frame detection accuracy (Table IV)\n\n| ice type | points | paper |\n"
        "|---|---:|---:|\n| first-year <b>x</b> | 93.89 % (12) | 98.33 % |\n", encoding="utf-8")
    html, p, text = _parse(build_report(out))
    assert "<img src=x" not in html and "&lt;img src=x onerror=alert(1)&gt;" in html
    assert "<b>x</b>" not in html
    assert "evaluation" in p.ids and "evaluation.md" in p.links
    section = html[html.index('id="evaluation"'):html.index('id="files"')]
    assert "Frame detection accuracy (Table IV)" in section
    assert re.search(r"<td[^>]*>93.89 % \(12\)</td>\s*<td[^>]*>98.33 %</td>", section)
    # no JSON dump: neither its keys nor the old headed blocks
    assert "detected_ids" not in section and "frame_size" not in section and "›" not in section


def test_truth_map_is_shown_beside_the_maps(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="geographic", write_source=False)
    truth = tmp_path / "truth"
    truth.mkdir()
    img = np.zeros((100, 160, 3), np.uint8)
    img[:, :80] = (200, 120, 40)
    cv2.imwrite(str(truth / "truth_map.png"), img)
    (truth / "truth.json").write_text("{}")
    _html, p, _ = _parse(build_report(out, truth=truth / "truth.json"))
    assert "assets/maps/truth_map.png" in p.images
    assert (out / "assets" / "maps" / "truth_map.png").is_file()


def test_local_positions_say_why_there_is_no_geojson(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="local", write_source=False)
    _html, p, text = _parse(build_report(out))
    assert not (out / "anomalies.geojson").exists() and not (out / "anomalies.kml").exists()
    assert "No anomalies.geojson or anomalies.kml:" in text
    assert "local metric frame" in text and "anomalies.csv" in text
    assert "anomalies.geojson" not in p.links
    assert (out / "assets" / "maps" / "texture.png").is_file()


def test_without_navigation_there_are_no_maps_but_a_time_series(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav=None)
    html, p, text = _parse(build_report(out))
    assert not (out / "assets" / "maps" / "texture.png").exists()
    assert "assets/maps/time_series.png" in p.images
    assert "No maps: no navigation was given" in text
    assert "the run has no navigation" in text
    assert len(re.findall(r'id="frame-\d+"', html)) > 0


def test_missing_source_still_builds_with_one_warning(tmp_path, fast_features, caplog):
    out = make_out(tmp_path / "out", nav="geographic", source_name="gone/dive.mp4",
                   write_source=False)
    with caplog.at_level(logging.WARNING, logger="icemap"):
        html, _p, text = _parse(build_report(out))
    warnings = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warnings) == 1 and "gone/dive.mp4" in warnings[0].getMessage()
    assert "could not be drawn" in text and "gone/dive.mp4" in text
    assert not re.findall(r'id="frame-\d+"', html)
    assert "Unique anomalies" in text  # the tables are still there


def test_rebuild_replaces_old_assets(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="geographic")
    build_report(out)
    stale = out / "assets" / "foi" / "frame_9999999.jpg"
    stale.write_bytes(b"old")
    build_report(out)
    assert not stale.exists()
    assert not (out / ".report-build").exists() and not (out / "assets.old").exists()


def test_real_frame_algorithms_draw_keypoints_and_cover(tmp_path):
    # No fake: the core's analyze_frame recomputes keypoints and the point cover.
    out = make_out(tmp_path / "out", nav="local", n=12)
    build_report(out, max_gallery=1)
    covers = list((out / "assets" / "foi").glob("*_cover.png"))
    assert len(covers) == 1
    cover = cv2.imread(str(covers[0]), cv2.IMREAD_GRAYSCALE)
    assert 0 < (cover > 127).mean() < 1


def test_missing_or_malformed_out_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        build_report(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="run.json is missing.*icemap analyze"):
        build_report(tmp_path / "empty")
    out = make_out(tmp_path / "out", nav="local", write_source=False)
    pd.read_csv(out / "frames.csv").drop(columns="texture_pct").to_csv(out / "frames.csv",
                                                                      index=False)
    with pytest.raises(InputError, match="frames.csv lacks column.*texture_pct"):
        build_report(out)
    (out / "run.json").write_text("{not json")
    with pytest.raises(InputError, match="run.json is not valid JSON"):
        build_report(out)


def test_summary_counts_the_primary_methods_anomalies(tmp_path, fast_features):
    # anomalies are linked per method: the summary's count is the primary's, with the total
    out = make_out(tmp_path / "out", nav="geographic")
    an = pd.read_csv(out / "anomalies.csv")
    an["method"] = an["methods"].str.split(";").str[0]
    an.to_csv(out / "anomalies.csv", index=False)
    run = json.loads((out / "run.json").read_text())
    run.setdefault("config", {}).setdefault("pipeline", {})["primary"] = "hue-peaks"
    (out / "run.json").write_text(json.dumps(run))
    _, _, text = _parse(build_report(out))
    mine = int((an["method"] == "hue-peaks").sum())
    assert 0 < mine < len(an)
    assert f"{mine} unique anomalies (hue-peaks; {len(an)} over every method)" in text


def test_frames_of_interest_show_the_primary_methods_boxes_with_the_others_a_click_away(
        tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="geographic")
    run = json.loads((out / "run.json").read_text())
    run["anomalies"] = {"primary": "hue-peaks"}
    (out / "run.json").write_text(json.dumps(run))
    html, _p, _text = _parse(build_report(out))
    det = pd.read_csv(out / "detections.csv")
    foi = pd.read_csv(out / "frames_of_interest.csv")
    methods = det.groupby("frame")["method"].agg(set)
    # a frame where all three methods found the green ice (object 0)
    frame = next(int(f) for f in foi["frame"] if len(methods.get(f, ())) == 3)
    card = html[html.index(f'id="frame-{frame}"'):]
    card = card[:card.index("</h3>")]
    labels = re.findall(r'class="viewbtn[^"]*"[^>]*>([^<]+)</button>', card)
    assert labels == ["hue-peaks", "points", "hue-threshold", "all methods"]
    foi_dir = out / "assets" / "foi"
    default = cv2.imread(str(foi_dir / f"frame_{frame:07d}.jpg")).astype(int)
    every = cv2.imread(str(foi_dir / f"frame_{frame:07d}_m-all.jpg")).astype(int)
    points = cv2.imread(str(foi_dir / f"frame_{frame:07d}_m-points.jpg")).astype(int)
    clean = cv2.imread(str(foi_dir / f"frame_{frame:07d}_clean.jpg")).astype(int)
    # the points box (drawn in its green, #009E73) is in 'all' and 'points', not the default
    green = np.array([0x73, 0x9E, 0x00])

    def greens(img):
        return int((np.abs(img - green).sum(axis=2) < 60).sum())

    assert greens(default) <= greens(clean) + 5
    assert greens(points) > greens(clean) + 100 and greens(every) > greens(clean) + 30


def test_tiles_are_drawn_for_the_budget_and_the_rest_on_demand(tmp_path, fast_features):
    from icemap.report.frames import tile_budget

    an = pd.DataFrame({"anomaly_id": [1, 2, 3, 4, 5], "method": ["a", "a", "a", "b", "b"],
                       "best_score": [0.2, 0.9, 0.5, 0.1, np.nan]})
    drawn, counts = tile_budget(an, max_tiles=2)
    assert drawn == {2, 3, 4, 5} and counts == {"a": (2, 1), "b": (2, 0)}
    drawn, counts = tile_budget(an, max_tiles=1, tiles_for=("a",))
    assert drawn == {1, 2, 3, 4} and counts == {"a": (3, 0), "b": (1, 1)}
    out = make_out(tmp_path / "out", nav="geographic")
    _html, _p, text = _parse(build_report(out, max_tiles=1))
    chips = sorted((out / "assets" / "anomalies").glob("anomaly_*_chip.jpg"))
    assert len(chips) == 1  # make_out's anomalies have no method column: one group of 3
    assert "2 more of" in text and "--tiles-for METHOD" in text
    with pytest.raises(InputError, match="no method of that name"):
        build_report(out, tiles_for=("nonesuch",))


def test_frame_features_are_analyze_frames_keypoints_and_cover_without_the_methods():
    # The report draws keypoints and cover without running the anomaly methods again; they
    # must be exactly what the analysis measured the texture with (mask and config included).
    from icemap.config import AnalysisConfig
    from icemap.core.frame import analyze_frame
    from icemap.report.frames import frame_features

    rng = np.random.default_rng(3)
    frame = cv2.GaussianBlur(rng.integers(0, 255, (120, 200, 3), dtype=np.uint8), (5, 5), 0)
    mask = np.ones((120, 200), np.uint8)
    mask[:, :30] = 0
    config = AnalysisConfig().with_values(texture__radius_px=9)
    full = analyze_frame(frame, mask=mask, config=config, keep_keypoints=True, keep_cover=True)
    mine = frame_features(frame, mask=mask, config=config)
    assert len(full.gftt) > 20 and len(full.surf) > 5
    np.testing.assert_array_equal(mine.gftt, np.asarray(full.gftt.xy))
    np.testing.assert_array_equal(mine.surf, np.asarray(full.surf.xy))
    np.testing.assert_array_equal(mine.cover, full.texture.cover)


def test_masks_side_by_side_and_a_live_runs_skipped_rows_not_counted(tmp_path, fast_features):
    out = make_out(tmp_path / "out", nav="local", write_source=False)
    frames = pd.read_csv(out / "frames.csv")
    frames["skipped"] = False
    frames.loc[frames.index[-5:], "skipped"] = True  # received, never analysed
    frames.to_csv(out / "frames.csv", index=False)
    (out / "frames.parquet").unlink(missing_ok=True)
    run = json.loads((out / "run.json").read_text())
    run["frames"].pop("analysed", None)
    run["adaptive_model"] = {"model": {"static_mask_pct": 2.5, "optics_mask_pct": 7.25},
                             "optics_mask": {"path": "optics_mask.png", "masked_px": 10}}
    (out / "run.json").write_text(json.dumps(run))
    for name in ("static_mask.png", "optics_mask.png"):
        cv2.imwrite(str(out / name), np.full((108, 192), 255, np.uint8))
    html, p, text = _parse(build_report(out))
    assert {"static_mask.png", "optics_mask.png"} <= set(p.images)
    assert "Static mask" in text and "Optics mask" in text
    assert "2.5 % of the frame is static" in text and "7.2 % of the frame" in text
    n = len(frames) - 5
    assert f"{n} frames analysed (5 more received but skipped)" in text
    assert f"analysed {n} " in text


def test_the_runs_own_warnings_are_in_the_report(tmp_path, fast_features):
    """What the run warned of on the terminal (a large mask, too few frames to learn from) is
    said in the report too."""
    out = make_out(tmp_path / "out", nav="local", write_source=False)
    run = json.loads((out / "run.json").read_text())
    said = ["the static mask leaves out 12.0 % of the frame", "3 frames are too few to learn"]
    run["adaptive_model"] = {"model": {}, "warnings": said}
    (out / "run.json").write_text(json.dumps(run))
    _, _, text = _parse(build_report(out))
    assert all(f"The run warned: {w}" in text for w in said)
