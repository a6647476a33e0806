"""A dive recorded in segment files (``icemap analyze SEG... --dive NAME``, a manifest's ``dive``
column): one time line, one set of tables, the same as the one file the segments were cut from."""

from __future__ import annotations

import json
import signal

import av
import numpy as np
import pandas as pd
import pytest

from helpers import assert_same_tables, one_line_error, run, run_until_chunks, tables

CUTS = [(0, 16), (16, 32), (32, 48)]  # the mission's 48 frames in three segments


def _write(path, frames, *, creation_time=None):
    # FFV1: lossless and every frame coded on its own, so a frame decodes the same in the
    # whole file and in a segment
    container = av.open(str(path), "w")
    if creation_time:
        container.metadata["creation_time"] = creation_time
    stream = container.add_stream("ffv1", rate=10)
    stream.height, stream.width = frames[0].shape[:2]
    stream.pix_fmt = "yuv444p"
    stream.options = {"g": "1"}
    for frame in frames:
        for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="bgr24")):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()
    return path


@pytest.fixture(scope="module")
def cut(mission, tmp_path_factory):
    """The mission's frames as one file, as three segments end to end, and as three segments
    whose creation times are 10 s apart."""
    root = tmp_path_factory.mktemp("segments")
    with av.open(str(mission["video"])) as container:
        frames = [f.to_ndarray(format="bgr24") for f in container.decode(video=0)]
    assert len(frames) == 48
    out = {"whole": _write(root / "whole.mkv", frames), "root": root}
    out["segments"] = [_write(root / f"seg{k + 1}.mkv", frames[a:b])
                       for k, (a, b) in enumerate(CUTS)]
    out["timed"] = [_write(root / f"timed{k + 1}.mkv", frames[a:b],
                           creation_time=f"2024-11-02T10:00:{10 * k:02d}Z")
                    for k, (a, b) in enumerate(CUTS)]
    (root / "chunks.toml").write_text("[pipeline]\nchunk_frames = 10\n")
    return out


def _analyse(inputs, out, cut, mission, *more, nav=True):
    result = run([*inputs, "-o", out, *(["--nav", mission["nav"]] if nav else []), "--config",
                  cut["root"] / "chunks.toml", "-q", "--no-report", *more])
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="module")
def whole(cut, mission, tmp_path_factory):
    return _analyse([cut["whole"]], tmp_path_factory.mktemp("whole") / "out", cut, mission,
                    "--workers", 2)


def test_segments_end_to_end_give_the_whole_files_tables(cut, mission, whole, tmp_path):
    out = _analyse([*cut["segments"], "--dive", "d7"], tmp_path / "d7", cut, mission,
                   "--workers", 2)
    assert_same_tables(whole, out)
    frames = pd.read_csv(out / "frames.csv")
    # one time line: frame k at k / 10 s (10 frames/s), across the files' boundaries
    assert frames["frame"].tolist() == list(range(48))
    assert np.allclose(frames["time_s"], np.arange(48) / 10)
    source = json.loads((out / "run.json").read_text())["inputs"]["source"]
    assert source["kind"] == "dive" and source["dive"] == "d7"
    assert [s["first_frame"] for s in source["segments"]] == [0, 16, 32]
    assert [s["offset_s"] for s in source["segments"]] == pytest.approx([0.0, 1.6, 3.2])


def test_segments_start_where_their_creation_times_say(cut, mission, whole, tmp_path):
    # (the mission's navigation covers its first 6 s only: none here)
    out = _analyse([*cut["timed"], "--dive", "timed"], tmp_path / "timed", cut, mission,
                   "--workers", 1, nav=False)
    frames = pd.read_csv(out / "frames.csv")
    # segment k starts 10 k s after the first: 8.4 s of gap after each 1.6 s segment
    expected = np.concatenate([10 * k + np.arange(b - a) / 10 for k, (a, b) in enumerate(CUTS)])
    assert np.allclose(frames["time_s"], expected)
    assert frames["time_s"][16] - frames["time_s"][15] == pytest.approx(8.5)
    utc = pd.to_datetime(frames["utc"])
    assert str(utc[16]) == "2024-11-02 10:00:10+00:00"
    # the same frames analysed: the same detections, by frame, at the dive's times
    a, b = tables(whole)["detections.csv"], tables(out)["detections.csv"]
    boxes = ["frame", "method", "x0", "y0", "x1", "y1"]
    assert a[boxes].values.tolist() == b[boxes].values.tolist()
    assert np.allclose(b["time_s"], expected[b["frame"]])


@pytest.mark.slow
def test_a_dive_resumes_and_runs_on_dask_with_the_same_tables(cut, mission, whole, tmp_path):
    out = tmp_path / "resumed"
    base = [*cut["segments"], "--dive", "d7", "-o", out, "--nav", mission["nav"], "--config",
            cut["root"] / "chunks.toml", "-q", "--no-report", "--workers", 1]
    status, stderr = run_until_chunks(base, out, sig=signal.SIGINT, chunks=2)
    assert status == 130, stderr
    resumed = run([*base, "--resume"])
    assert resumed.exit_code == 0, resumed.output
    assert_same_tables(whole, out)
    dask = _analyse([*cut["segments"], "--dive", "d7"], tmp_path / "dask", cut, mission,
                    "--engine", "dask", "--workers", 2)
    assert_same_tables(whole, dask)


def test_a_manifest_dive_column_makes_one_dive_of_its_rows(cut, mission, whole, tmp_path):
    manifest = tmp_path / "dives.csv"
    rows = [f"{p},,,,d7" for p in cut["segments"]] + [f"{cut['whole']},,,,"]
    manifest.write_text("input,nav,mask,nav_offset,dive\n" + "\n".join(rows) + "\n")
    out = tmp_path / "season"
    result = run(["--manifest", manifest, "-o", out, "--nav", mission["nav"], "--config",
                  cut["root"] / "chunks.toml", "-q", "--no-report", "--workers", 2])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["d7", "whole"]
    assert_same_tables(whole, out / "d7")
    assert_same_tables(whole, out / "whole")


def test_a_dive_with_a_bad_segment_is_a_one_line_error(cut, mission, tmp_path):
    other = _write(tmp_path / "small.mkv", [np.zeros((48, 64, 3), np.uint8)] * 3)
    one_line_error(run([cut["segments"][0], other, "--dive", "d", "-o", tmp_path / "o"]),
                   "small.mkv", "frame size")
    one_line_error(run([cut["segments"][0], tmp_path / "gone.mkv", "--dive", "d", "-o",
                        tmp_path / "o"]), "gone.mkv", "does not exist")
    one_line_error(run([cut["segments"][0], "--dive", "a/b", "-o", tmp_path / "o"]),
                   "a/b", "folder")
