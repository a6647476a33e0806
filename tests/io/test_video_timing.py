"""Frames, times and frame rate of every container case, compared with PyAV's own decode."""

import logging
from datetime import UTC, datetime
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from conftest import decode_pattern, pattern, write_video
from containers import (
    NTSC,
    TS_MUX_DELAY_S,
    TS_WRAP_S,
    packet_pts,
    pyav_decode,
    write_hevc_with_audio,
    write_trimmed_mp4,
    write_ts,
    write_vfr_mp4,
)

from icemap.io.sources import open_source


def _realdata() -> Path:
    """``../shared/realdata`` beside the project (or beside the worktrees' folder)."""
    root = Path(__file__).resolve().parents[2]
    for base in (root.parent, root.parent.parent):
        if (base / "shared" / "realdata").is_dir():
            return base / "shared" / "realdata"
    return root.parent / "shared" / "realdata"


REALDATA = _realdata() / "mbari-deepsea-ai"
MBARI = sorted(REALDATA.glob("*.mp4")) if REALDATA.is_dir() else []


def read_all(src):
    return [(i, t, decode_pattern(f)) for i, t, f in src.read_range()]


def assert_like_pyav(path, *, caplog=None, **options):
    """icemap presents the frames of ``path`` as PyAV's decode loop does: the same count, every
    time (counted from the first frame) and the stream rate; nothing skipped or damaged."""
    n, times, rate = pyav_decode(path, **options)
    src = open_source(path)
    got = list(src.read_range())
    assert src.frame_count == len(got) == n
    assert src.skipped == []
    np.testing.assert_allclose(src.frame_times(), times - times[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose([t for _, t, _ in got], times - times[0], rtol=0, atol=1e-9)
    assert src.fps == float(rate)
    assert src.describe(hash=False)["frame_rate"] == f"{rate.numerator}/{rate.denominator}"
    assert src.describe(hash=False)["lost_frames"] == 0
    if caplog is not None:
        assert "damaged" not in caplog.text and "truncated" not in caplog.text
    return src


@pytest.fixture(scope="module")
def trimmed(tmp_path_factory):
    return write_trimmed_mp4(tmp_path_factory.mktemp("trim") / "trimmed.mp4")


def test_trimmed_mp4_is_the_auv_case(trimmed):
    # what the file holds: 298 packets, 27 of them pre-roll before the edit list's start
    pts = packet_pts(trimmed)
    assert len(pts) == 300 and sum(p < 0 for p in pts) == 27
    n, times, rate = pyav_decode(trimmed)
    assert (n, rate) == (273, NTSC) and times[-1] == pytest.approx(272 * 1001 / 30000)


def test_trimmed_mp4_edit_list_is_not_damage(trimmed, caplog):
    with caplog.at_level(logging.WARNING):
        src = assert_like_pyav(trimmed, caplog=caplog)
    assert src.fps == pytest.approx(29.97002997)
    desc = src.describe(hash=False)
    assert desc["frame_rate"] == "30000/1001" and desc["edit_list_preroll"] == 27
    # every frame is the right picture, the last one included
    assert [c for _, _, c in read_all(src)] == [(117 + k) & 255 for k in range(273)]
    assert src.frame_times()[-1] == pytest.approx(9.0757333)


def test_trimmed_mp4_reads_the_same_in_chunks(trimmed):
    src = open_source(trimmed)
    whole = [(i, c) for i, _, c in read_all(src)]
    starts = [int(k) for k in src.keyframe_indices()] + [src.frame_count]
    assert starts[0] == 0 and len(starts) > 3
    pieces = []
    for a, b in zip(starts, starts[1:]):
        part = open_source(trimmed, index=src.index_state())
        pieces += [(i, decode_pattern(f)) for i, _, f in part.read_range(a, b)]
        assert part.skipped == []
    assert pieces == whole
    # a chunk that starts between keyframes decodes from the keyframe before it
    middle = open_source(trimmed, index=src.index_state())
    assert [(i, decode_pattern(f)) for i, _, f in middle.read_range(starts[1] + 5, starts[1] + 9)
            ] == whole[starts[1] + 5:starts[1] + 9]


@pytest.mark.parametrize("kind", ["mp4", "mkv", "avi"])
def test_b_frames_and_mjpeg_like_pyav(videos, kind, caplog):
    with caplog.at_level(logging.WARNING):
        assert_like_pyav(videos[kind], caplog=caplog)


def test_variable_frame_rate_phone_video(tmp_path):
    durations = [33, 34, 33, 50, 67, 33, 100, 33, 34, 33] * 3
    path = write_vfr_mp4(tmp_path / "phone.mp4", durations)
    src = assert_like_pyav(path)
    np.testing.assert_allclose(np.diff(src.frame_times()), np.asarray(durations[:-1]) / 1000,
                               atol=1e-9)


def test_hevc_59_94_with_an_audio_stream(tmp_path, caplog):
    path = write_hevc_with_audio(tmp_path / "rov.mp4")
    with caplog.at_level(logging.WARNING):
        src = assert_like_pyav(path, caplog=caplog)
    assert src.describe(hash=False)["frame_rate"] == "60000/1001"
    assert [c for _, _, c in read_all(src)] == list(range(30))


@pytest.mark.skipif(not MBARI, reason=f"real footage not found at {REALDATA} (it is not part of "
                                      f"the project)")
@pytest.mark.parametrize("path", MBARI, ids=lambda p: p.name)
def test_mbari_hevc_clips_like_pyav(path, caplog):
    with caplog.at_level(logging.WARNING):
        src = assert_like_pyav(path, caplog=caplog)
    assert src.describe(hash=False)["frame_rate"] == "60000/1001"
    assert src.frame_count == 32


def test_mov_trim_with_edit_list(tmp_path, caplog):
    path = write_trimmed_mp4(tmp_path / "trimmed.mov", n=130, first=37, last=119)
    with caplog.at_level(logging.WARNING):
        src = assert_like_pyav(path, caplog=caplog)
    assert src.frame_count == 83 and src.describe(hash=False)["edit_list_preroll"] == 7
    assert [c for _, _, c in read_all(src)] == list(range(37, 120))


def test_mkv_starting_ten_hours_in(tmp_path):
    path = write_video(tmp_path / "high.mkv", n=30, pts=[36_000_000 + 40 * i for i in range(30)])
    assert packet_pts(path)[0] == 36_000_000  # ms
    src = assert_like_pyav(path)
    np.testing.assert_allclose(src.frame_times(), np.arange(30) * 0.04, atol=1e-9)


def test_mpeg_ts_starting_ten_hours_in(tmp_path):
    path = write_ts(tmp_path / "high.ts", first_s=36000)
    assert packet_pts(path)[0] * Fraction(1, 90000) >= 36000
    src = assert_like_pyav(path)
    assert src.frame_times()[-1] == pytest.approx(59 / 25)
    assert [c for _, _, c in read_all(src)] == list(range(60))


def test_mpeg_ts_whose_clock_wraps(tmp_path):
    # the first frame is stamped 1.2 s before the 33-bit 90 kHz clock wraps to 0
    path = write_ts(tmp_path / "wrap.ts", first_s=TS_WRAP_S - TS_MUX_DELAY_S - 1.2)
    raw = packet_pts(path, correct_ts_overflow="0")
    assert raw[0] > 2**33 - 2 * 90000 and raw[-1] < 2 * 90000  # the file's stamps wrap
    src = assert_like_pyav(path)
    np.testing.assert_allclose(src.frame_times(), np.arange(60) / 25, atol=1e-9)
    assert [c for _, _, c in read_all(src)] == list(range(60))


def test_truncated_trimmed_file_is_still_damaged(tmp_path, caplog):
    whole = write_trimmed_mp4(tmp_path / "trimmed.mp4", faststart=True)
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(whole.read_bytes()[: int(whole.stat().st_size * 0.6)])
    with caplog.at_level(logging.WARNING):
        src = open_source(cut)
    assert "truncated" in caplog.text
    assert src.describe(hash=False)["lost_frames"] > 0


# ---------------------------------------------------------------------------- start time
def tc_video(path, *, creation_time=None, timecode=None):
    metadata = {"creation_time": creation_time} if creation_time else None
    return write_video(path, n=5, metadata=metadata, stream_metadata=(
        {"timecode": timecode} if timecode else None))


@pytest.mark.parametrize("suffix", ["mov", "mp4", "mkv"])
def test_timecode_refines_creation_time(tmp_path, suffix):
    path = tc_video(tmp_path / f"tc.{suffix}", creation_time="2024-11-02T10:00:03Z",
                    timecode="10:00:00:12")
    src = open_source(path)
    assert src.creation_time == datetime(2024, 11, 2, 10, 0, 3, tzinfo=UTC)
    assert src.start_time == datetime(2024, 11, 2, 10, 0, 0, 480000, tzinfo=UTC)  # 12/25 s
    assert src.start_time_from == "timecode"
    assert src.describe(hash=False)["timecode"] == "10:00:00:12"


def test_timecode_across_midnight(tmp_path):
    path = tc_video(tmp_path / "tc.mov", creation_time="2024-11-03T00:00:20Z",
                    timecode="23:59:50:00")
    assert open_source(path).start_time == datetime(2024, 11, 2, 23, 59, 50, tzinfo=UTC)


def test_timecode_far_from_creation_time_is_not_used(tmp_path, caplog):
    # a camera clock in local time: the container's UTC creation_time wins, with a warning
    path = tc_video(tmp_path / "tc.mov", creation_time="2024-11-02T10:00:03Z",
                    timecode="13:00:00:00")
    with caplog.at_level(logging.WARNING):
        src = open_source(path)
    assert src.start_time == src.creation_time and src.start_time_from == "creation_time"
    assert "differ by 10797 s" in caplog.text


def test_timecode_alone_gives_no_start(tmp_path):
    src = open_source(tc_video(tmp_path / "tc.mov", timecode="10:00:00:00"))
    assert src.start_time is None and src.start_time_from is None
    assert src.describe(hash=False)["timecode"] == "10:00:00:00"


def test_creation_time_alone(tmp_path):
    src = open_source(tc_video(tmp_path / "c.mp4", creation_time="2024-11-02T10:00:03Z"))
    assert src.start_time == datetime(2024, 11, 2, 10, 0, 3, tzinfo=UTC)
    assert src.start_time_from == "creation_time"


# ---------------------------------------------------------------------------- icemap analyze
def analyze(args, tmp_path):
    from click.testing import CliRunner

    from icemap.cli.main import cli

    config = tmp_path / "chunks.toml"
    config.write_text("[pipeline]\nchunk_frames = 40\n")
    return CliRunner().invoke(cli, ["analyze", *map(str, args), "--config", str(config),
                                    "--workers", "1", "-q"], catch_exceptions=False)


def csv_column(path, name):
    """A column of a CSV as its text, to see how numbers are written."""
    import csv

    with open(path, newline="") as f:
        return [row[name] for row in csv.DictReader(f)]


INT_COLUMNS = ("frame", "texture_px", "n_gftt", "n_surf", "n_points_anomalies")


@pytest.mark.slow
def test_analyze_trimmed_mp4_writes_the_stream_rate_everywhere(trimmed, tmp_path):
    import json

    out = tmp_path / "out"
    result = analyze([trimmed, "-o", out], tmp_path)
    assert result.exit_code == 0, result.output
    info = json.loads((out / "run.json").read_text())
    assert info["frames"]["analysed"] == 273 and info["frames"]["skipped"] == 0
    assert info["inputs"]["source"]["fps"] == pytest.approx(30000 / 1001)
    assert info["inputs"]["source"]["frame_rate"] == "30000/1001"
    assert "# metadata,fps: 29.97003," in (out / "viame.csv").read_text()
    assert "29.97 frames/s" in (out / "report.html").read_text()
    for name in INT_COLUMNS:
        assert all(v.lstrip("-").isdigit() for v in csv_column(out / "frames.csv", name)), name
    assert csv_column(out / "frames.csv", "frame")[-1] == "272"


@pytest.mark.slow
def test_analyze_truncated_video_keeps_integer_columns(tmp_path):
    import json

    whole = write_trimmed_mp4(tmp_path / "trimmed.mp4", faststart=True)
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(whole.read_bytes()[: int(whole.stat().st_size * 0.6)])
    out = tmp_path / "out"
    result = analyze([cut, "-o", out, "--no-report"], tmp_path)
    assert result.exit_code == 0, result.output
    info = json.loads((out / "run.json").read_text())
    assert info["frames"]["skipped"] > 40  # at least one chunk holds lost frames only
    for name in INT_COLUMNS:
        assert all(v.isdigit() for v in csv_column(out / "frames.csv", name)), name


def test_analyze_video_start_from_timecode(tmp_path):
    import json

    path = tc_video(tmp_path / "tc.mov", creation_time="2024-11-02T10:00:03Z",
                    timecode="10:00:00:12")
    out = tmp_path / "out"
    result = analyze([path, "-o", out, "--no-report"], tmp_path)
    assert result.exit_code == 0, result.output
    info = json.loads((out / "run.json").read_text())
    assert info["time"]["video_start_utc"] == "2024-11-02T10:00:00.480000+00:00"
    assert info["time"]["video_start_from"] == "timecode"
    assert csv_column(out / "frames.csv", "utc")[1] == "2024-11-02T10:00:00.520+00:00"
    out2 = tmp_path / "out2"
    result = analyze([path, "-o", out2, "--no-report", "--video-start", "2024-11-02T09:00:00Z"],
                     tmp_path)
    assert result.exit_code == 0, result.output
    info = json.loads((out2 / "run.json").read_text())
    assert info["time"]["video_start_from"] == "video_start"


def test_analyze_image_folder_has_a_file_column(tmp_path):
    import cv2

    folder = tmp_path / "stills"
    folder.mkdir()
    for name in ("IMG_10.png", "IMG_2.png", "IMG_1.png"):
        cv2.imwrite(str(folder / name), pattern(int(name[4:-4])))
    out = tmp_path / "out"
    result = analyze([folder, "-o", out, "--fps", 1, "--no-report"], tmp_path)
    assert result.exit_code == 0, result.output
    assert csv_column(out / "frames.csv", "file") == ["IMG_1.png", "IMG_2.png", "IMG_10.png"]
    assert csv_column(out / "frames.csv", "frame") == ["0", "1", "2"]
