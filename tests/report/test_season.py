"""The season page over a batch folder: one row per dive from its tables, the tracks as GeoJSON,
the best frames of interest across dives, and a re-run that reads only what changed."""

import json
import os
import re
from html.parser import HTMLParser

import pandas as pd
import pytest
from click.testing import CliRunner
from report_outputs import make_out

from icemap.cli.main import cli
from icemap.report import build_report
from icemap.report.season import build_season, is_season


def _dive(root, name):
    """A dive of the report tests' mission, its anomalies each one method's (as per-method
    linking writes them) and hue-peaks its primary."""
    out = make_out(root / name, nav="geographic")
    an = pd.read_csv(out / "anomalies.csv")
    an["method"] = ["points", "hue-peaks", "hue-peaks"][:len(an)]
    an.to_csv(out / "anomalies.csv", index=False)
    (out / "anomalies.parquet").unlink(missing_ok=True)
    run = json.loads((out / "run.json").read_text())
    run["anomalies"] = {"primary": "hue-peaks"}
    (out / "run.json").write_text(json.dumps(run))
    build_report(out)
    return out


class _Table(HTMLParser):
    """The cells' text of the table with id dive-table."""

    def __init__(self):
        super().__init__()
        self.rows, self.inside, self.cell = [], False, None

    def handle_starttag(self, tag, attrs):
        if tag == "table" and ("id", "dive-table") in attrs:
            self.inside = True
        elif self.inside and tag == "tr":
            self.rows.append([])
        elif self.inside and tag in ("td", "th"):
            self.cell = []

    def handle_endtag(self, tag):
        if tag == "table":
            self.inside = False
        elif self.inside and tag in ("td", "th") and self.cell is not None:
            self.rows[-1].append(" ".join("".join(self.cell).split()))
            self.cell = None

    def handle_data(self, data):
        if self.cell is not None:
            self.cell.append(data)


def _rows(page):
    html = page.read_text(encoding="utf-8")
    p = _Table()
    p.feed(html)
    head, *body = p.rows
    table = pd.DataFrame(body, columns=head)
    for c in ("frames", "frames of interest"):
        table[c] = table[c].str.replace("\u2009", "").astype(int)
    table["median texture (%)"] = table["median texture (%)"].astype(float)
    return html, table


def test_a_season_page_one_row_per_dive_and_a_rerun_reads_only_the_new_one(tmp_path,
                                                                            fast_features):
    season = tmp_path / "season-out"
    a, b = _dive(season, "dive-a"), _dive(season, "dive-b")
    assert is_season(season) and not is_season(a)
    result = CliRunner().invoke(cli, ["report", str(season)])
    assert result.exit_code == 0, result.output
    page = season / "season.html"
    html, table = _rows(page)
    assert list(table["dive"]) == ["dive-a", "dive-b"]
    frames = pd.read_csv(a / "frames.csv")
    an = pd.read_csv(a / "anomalies.csv")
    run = json.loads((a / "run.json").read_text())
    row = table.iloc[0]
    assert row["frames"] == len(frames)
    assert row["unique anomalies"] == "2 (hue-peaks)"  # of 3: one is points'
    assert (an["method"] == run["anomalies"]["primary"]).sum() == 2
    assert row["frames of interest"] == len(pd.read_csv(a / "frames_of_interest.csv"))
    assert row["median texture (%)"] == pytest.approx(frames["texture_pct"].median(), abs=0.05)
    assert 'href="dive-a/report.html"' in html and "dive-a/assets/foi/frame_" in html
    # every image the page shows is a file of the season folder
    for src in re.findall(r'<img src="([^"]+)"', html):
        assert (season / src).is_file(), src
    # the tracks as WGS84 LineStrings, one per dive, along the dive's own positions
    gj = json.loads((season / "season.geojson").read_text())
    assert [f["id"] for f in gj["features"]] == ["dive-a", "dive-b"]
    line = gj["features"][0]["geometry"]
    assert line["type"] == "LineString"
    assert line["coordinates"][0] == pytest.approx([frames["lon"][0], frames["lat"][0]], abs=1e-7)
    assert "2 dives read anew" in html
    # again: nothing changed, nothing read; one more dive: only it is read
    build_season(season)
    assert "0 dives read anew" in page.read_text(encoding="utf-8")
    _dive(season, "dive-c")
    build_season(season)
    html, table = _rows(page)
    assert list(table["dive"]) == ["dive-a", "dive-b", "dive-c"] and "1 dive read anew" in html
    # a dive whose tables changed is read again
    f = pd.read_csv(b / "frames.csv").head(10)
    f.to_csv(b / "frames.csv", index=False)
    for p in b.glob("frames.parquet"):
        os.remove(p)
    build_season(season)
    html, table = _rows(page)
    assert "1 dive read anew" in html and table.iloc[1]["frames"] == 10


def test_a_season_option_for_one_dive_is_one_line_and_exit_2(tmp_path, fast_features):
    season = tmp_path / "season-out"
    _dive(season, "dive-a")
    result = CliRunner().invoke(cli, ["report", str(season), "--tiles-for", "points"])
    assert result.exit_code == 2
    assert "apply to one dive" in result.output and len(result.output.strip().splitlines()) == 1
