"""The reader registry: open_source and the run's plan ask its entries, so adding an input kind
is one module with its FrameSource and one entry."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from click.testing import CliRunner
from conftest import write_video

from icemap.cli.main import cli
from icemap.errors import InputError
from icemap.io.nav import Navigation
from icemap.io.readers import READERS, Reader, reader_for
from icemap.io.sources import open_source
from icemap.io.video import VideoSource


def test_each_kind_of_path_goes_to_its_reader(tmp_path):
    folder = tmp_path / "stills"
    folder.mkdir()
    (tmp_path / "one.png").write_bytes(b"")
    (tmp_path / "dive.mp4").write_bytes(b"")
    (tmp_path / "dive.bag").write_bytes(b"")
    assert reader_for(folder).name == "images"
    assert reader_for(tmp_path / "one.png").name == "image"
    assert reader_for(tmp_path / "dive.mp4").name == "video"
    assert reader_for(tmp_path / "dive.bag").name == "bag"
    assert list(READERS)[-1] == "video"  # FFmpeg's, for anything the others do not take


def test_an_option_no_reader_of_the_path_takes_is_refused(tmp_path):
    video = write_video(tmp_path / "v.mp4", n=5)
    with pytest.raises(InputError, match="--image-topic reads a ROS bag"):
        open_source(video, image_topic="/camera")


class ToySource(VideoSource):
    """The test's input kind: a video under another suffix, with navigation of its own."""

    kind = "toy"


def _open_toy(path, *, index, threads, fps=None):
    return ToySource(path, index=index, threads=threads)


def _toy_navigation(source, *, nav_topic, params, video_start, nav_offset_s):
    times = source.frame_times()
    table = pd.DataFrame({"time": [times[0], times[-1]], "x": [0.0, 4.0], "y": [0.0, 0.0]})
    return Navigation.from_fixes(source.path, table, params=params, video_start=video_start,
                                 nav_offset_s=nav_offset_s, digest="toy")


@pytest.fixture
def toy_reader():
    kept = dict(READERS)
    video = READERS.pop("video")  # the fallback stays last
    READERS["toy"] = Reader(
        name="toy", what="a toy video", can_open=lambda p: p.suffix == ".toy", open=_open_toy,
        options=("fps",), navigation=_toy_navigation, index_is_enough=True)
    READERS["video"] = video
    yield READERS["toy"]
    READERS.clear()
    READERS.update(kept)


def test_a_new_reader_is_one_entry(tmp_path, toy_reader):
    # the toy reader takes *.toy files; the run opens its input with it, asks it for navigation
    # (none was given) and hands the workers its index alone (index_is_enough)
    clip = write_video(tmp_path / "clip.mp4", n=12)
    toy = clip.rename(tmp_path / "clip.toy")
    source = open_source(toy, fps=5.0)  # fps is the toy's: no warning, no error
    assert source.kind == "toy" and source.frame_count == 12
    source.close()
    out = tmp_path / "out"
    result = CliRunner().invoke(cli, ["analyze", str(toy), "-o", str(out), "--workers", "1",
                                      "-q", "--no-report"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    frames = pd.read_csv(out / "frames.csv")
    assert len(frames) == 12
    assert frames["x"].iloc[0] == pytest.approx(0.0) and frames["x"].iloc[-1] == pytest.approx(4.0)
    inputs = json.loads((out / "run.json").read_text())["inputs"]
    assert inputs["source"]["kind"] == "toy" and inputs["nav"]["rows"] == 2
