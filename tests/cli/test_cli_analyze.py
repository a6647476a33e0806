"""``icemap analyze`` end to end on a tiny mission: outputs, resume, workers, bad input."""

from __future__ import annotations

import json
import signal

import pandas as pd
import pytest
from click.testing import CliRunner

from icemap.cli.main import cli
from icemap.io.sources import open_source
from icemap.pipeline.chunks import Chunk, chunk_done
from helpers import (assert_same_tables, one_line_error, run, run_until_chunks, tables,
                     wait_group_gone)

FAST = ["--config", None]  # filled per test with a small-chunk config


@pytest.fixture()
def small_chunks(tmp_path):
    path = tmp_path / "chunks.toml"
    path.write_text("[pipeline]\nchunk_frames = 10\n")
    return str(path)


def test_video_with_nav_writes_every_table(mission, tmp_path, small_chunks):
    out = tmp_path / "out"
    result = run([mission["video"], "--nav", mission["nav"], "--mask", mission["mask"],
                  "-o", out, "--config", small_chunks, "--workers", 1, "-q", "--no-report"])
    assert result.exit_code == 0, result.output
    t = tables(out)
    frames = t["frames.csv"]
    assert list(frames["frame"]) == list(range(48))
    assert frames["time_s"].iloc[10] == pytest.approx(1.0)
    for col in ("texture_pct", "nonice_pct", "x", "y", "range_m", "heading_deg",
                "footprint_w_m", "footprint_h_m", "n_hue_peaks_anomalies"):
        assert col in frames, col
    assert frames["x"].iloc[10] == pytest.approx(0.2)
    det = t["detections.csv"]
    hue = det[det.method == "hue-threshold"]
    assert len(hue) >= 40  # the sponge, in (nearly) every frame
    assert {"world_x", "world_y", "anomaly_id", "score"} <= set(det)
    sponge = t["anomalies.csv"].set_index("anomaly_id").loc[hue.anomaly_id.mode()[0]]
    assert sponge["n_frames"] >= 40 and not sponge["static"]
    info = json.loads((out / "run.json").read_text())
    primary = info["anomalies"]["primary"]
    foi = t["frames_of_interest.csv"]
    reasons = set(";".join(foi["reason"]).split(";"))
    # frames of interest come from the primary method's anomalies (and the series' peaks)
    assert foi["rank"].iloc[0] == 1 and f"detection:{primary}" in reasons
    assert {r for r in reasons if r.startswith("detection:")} == {f"detection:{primary}"}
    anomalies = t["anomalies.csv"]
    assert anomalies["method"].iloc[0] == primary
    assert info["anomalies"]["unique"] == (anomalies["method"] == primary).sum()
    assert sum(v["unique"] for v in info["anomalies"]["by_method"].values()) == len(anomalies)
    assert info["frames"]["analysed"] == 48 and info["frames"]["skipped"] == 0
    assert info["inputs"]["source"]["sha256"] and info["inputs"]["mask"]["valid_px"] > 0
    assert info["coordinates"]["frame"] == "local"
    assert (out / "frames.parquet").exists()


def test_static_vehicle_part_is_flagged_without_mask(mission, tmp_path, small_chunks):
    out = tmp_path / "out"
    cfg = tmp_path / "c.toml"
    cfg.write_text("[pipeline]\nchunk_frames = 24\n[color]\nmin_value = 0\nmin_saturation = 0\n")
    result = run([mission["video"], "-o", out, "--config", cfg, "--workers", 1, "-q",
                  "--no-report"])
    assert result.exit_code == 0, result.output
    anomalies = pd.read_csv(out / "anomalies.csv")
    static = anomalies[anomalies["static"]]
    assert len(static) >= 1
    assert (static["best_x0"] < 44).all() and (static["best_y1"] > 160).all()


@pytest.mark.slow
def test_workers_and_chunking_give_identical_tables(mission, tmp_path, small_chunks):
    one, two = tmp_path / "one", tmp_path / "two"
    assert run([mission["video"], "-o", one, "--config", small_chunks, "--workers", 1, "-q",
                "--no-report"]).exit_code == 0
    assert run([mission["video"], "-o", two, "--config", small_chunks, "--workers", 2, "-q",
                "--no-report"]).exit_code == 0
    assert_same_tables(one, two)


@pytest.fixture
def tiny_chunks(tmp_path):
    """Chunks of 2 frames: a stopped run has many left to do, however fast it was."""
    path = tmp_path / "tiny-chunks.toml"
    path.write_text("[pipeline]\nchunk_frames = 2\n")
    return str(path)


@pytest.mark.slow
def test_resume_after_a_crash_equals_uninterrupted(mission, tmp_path, tiny_chunks):
    full, part = tmp_path / "full", tmp_path / "part"
    base = ["--config", tiny_chunks, "--workers", 2, "-q", "--no-report"]
    assert run([mission["video"], "-o", full, *base]).exit_code == 0
    # the machine dies: the run and its workers are killed once its first chunk is saved
    status, _ = run_until_chunks([mission["video"], "-o", part, *base], part,
                                 sig=signal.SIGKILL)
    assert status == -signal.SIGKILL
    assert not (part / "frames.csv").exists()
    again = run([mission["video"], "-o", part, *base])
    assert again.exit_code == 2 and "--resume" in again.output
    assert (part / ".icemap" / "chunks").is_dir()  # an interrupted run keeps its chunks
    resumed = run([mission["video"], "-o", part, *base, "--resume"])
    assert resumed.exit_code == 0, resumed.output
    assert_same_tables(full, part)
    assert not (part / ".icemap" / "chunks").exists()  # a finished one does not


@pytest.mark.slow
def test_a_finished_run_removes_its_chunks_and_resume_keeps_its_outputs(mission, tmp_path,
                                                                        small_chunks):
    out = tmp_path / "out"
    base = [mission["video"], "-o", out, "--config", small_chunks, "--workers", 1, "-q",
            "--no-report"]
    assert run(base).exit_code == 0
    assert not (out / ".icemap" / "chunks").exists()
    before = (out / "run.json").read_text()
    # resuming a finished run analyses nothing again and leaves its outputs as they are
    again = run([*base, "--resume"])
    assert again.exit_code == 0, again.output
    assert (out / "run.json").read_text() == before
    kept = tmp_path / "kept"
    assert run([*base[:2], kept, *base[3:], "--keep-chunks"]).exit_code == 0
    assert len(list((kept / ".icemap" / "chunks").glob("*.done.json"))) == 5
    assert_same_tables(out, kept)


@pytest.mark.slow
def test_ctrl_c_saves_the_chunks_and_says_how_to_resume(mission, tmp_path, tiny_chunks):
    full, part = tmp_path / "full", tmp_path / "part"
    base = ["--config", tiny_chunks, "--workers", 1, "-q", "--no-report"]
    assert run([mission["video"], "-o", full, *base]).exit_code == 0
    status, stderr = run_until_chunks([mission["video"], "-o", part, *base], part,
                                      sig=signal.SIGINT)
    assert status == 130, stderr
    saved = len(list((part / ".icemap" / "chunks").glob("*.done.json")))
    planned = len(json.loads((part / ".icemap" / "chunk_plan.json").read_text())["chunks"])
    assert saved < planned
    assert f"interrupted, {saved} of {planned} chunks are saved in {part}" in stderr
    assert "--resume" in stderr and "Traceback" not in stderr
    assert not (part / "frames.csv").exists()
    resumed = run([mission["video"], "-o", part, *base, "--resume"])
    assert resumed.exit_code == 0, resumed.output
    assert_same_tables(full, part)


@pytest.mark.slow
def test_workers_end_when_the_run_is_killed(mission, tmp_path, tiny_chunks):
    # the run itself killed outright (SIGKILL: it cannot close its pool); its two workers must
    # not go on analysing chunks nobody collects
    import os
    import subprocess
    import sys
    import time

    import psutil

    def _workers(parent):
        found = []
        for child in parent.children():
            try:
                if "resource_tracker" not in " ".join(child.cmdline()):
                    found.append(child)
            except psutil.Error:
                continue
        return found

    out = tmp_path / "out"
    cmd = [sys.executable, "-c", "from icemap.cli.main import cli; cli()", "analyze",
           str(mission["video"]), "-o", str(out), "--config", tiny_chunks, "--workers", "2",
           "-q", "--no-report"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        parent = psutil.Process(proc.pid)
        deadline = time.monotonic() + 300
        # Once both workers are up, stop the run where it is (SIGSTOP): from then on it cannot
        # finish before it is killed, however fast the chunks go on this machine.
        while len(_workers(parent)) < 2:
            assert proc.poll() is None and time.monotonic() < deadline, "run ended too early"
            time.sleep(0.002)
        os.kill(proc.pid, signal.SIGSTOP)
        assert proc.poll() is None, "run ended before it could be stopped"
        os.kill(proc.pid, signal.SIGKILL)  # the run only, not its process group
        proc.wait()
        wait_group_gone(proc.pid, timeout=10.0)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_chunks_start_on_keyframes(mission, tmp_path, small_chunks):
    out = tmp_path / "out"
    assert run([mission["video"], "-o", out, "--config", small_chunks, "--workers", 1, "-q",
                "--no-report", "--keep-chunks"]).exit_code == 0
    with open_source(mission["video"]) as src:
        assert list(src.keyframe_indices()) == [0, 11, 22, 33, 44]  # x264 -g 12 -bf 2
    markers = sorted((out / ".icemap" / "chunks").glob("*.done.json"))
    ranges = [(m["start"], m["stop"]) for m in (json.loads(p.read_text()) for p in markers)]
    # the boundaries of 10-frame chunks (10, 20, 30, 40) move to the next keyframe
    assert ranges == [(0, 11), (11, 22), (22, 33), (33, 44), (44, 48)]


@pytest.mark.slow
def test_resume_ignores_chunks_of_another_plan(mission, tmp_path, tiny_chunks):
    full, part = tmp_path / "full", tmp_path / "part"
    base = ["--config", tiny_chunks, "--workers", 1, "-q", "--no-report"]
    assert run([mission["video"], "-o", full, *base]).exit_code == 0
    status, _ = run_until_chunks([mission["video"], "-o", part, *base], part,
                                 sig=signal.SIGKILL, marker="chunk-000001.done.json")
    assert status == -signal.SIGKILL
    # as if an older icemap had cut chunk 1 elsewhere: its marker no longer counts
    marker = part / ".icemap" / "chunks" / "chunk-000001.done.json"
    summary = json.loads(marker.read_text())
    start, stop = summary["start"], summary["stop"]
    assert 0 < start < stop
    marker.write_text(json.dumps({**summary, "start": start - 1, "stop": stop - 1}))
    assert not chunk_done(part / ".icemap" / "chunks", Chunk(1, start, stop))
    assert run([mission["video"], "-o", part, *base, "--resume", "--keep-chunks"]).exit_code == 0
    assert json.loads(marker.read_text())["start"] == start
    assert_same_tables(full, part)


def test_resume_with_other_settings_is_refused(mission, tmp_path, small_chunks):
    out = tmp_path / "out"
    base = ["--config", small_chunks, "--workers", 1, "-q", "--no-report"]
    assert run([mission["video"], "-o", out, *base, "--end", 1.0]).exit_code == 0
    again = run([mission["video"], "-o", out, *base, "--resume", "--stride", 2])
    assert again.exit_code == 2 and "cannot resume" in again.output


def test_stride_start_end(mission, tmp_path, small_chunks):
    out = tmp_path / "out"
    result = run([mission["video"], "-o", out, "--config", small_chunks, "--stride", 3,
                  "--start", 1.0, "--end", 3.0, "--workers", 1, "-q", "--no-report"])
    assert result.exit_code == 0, result.output
    assert list(pd.read_csv(out / "frames.csv")["frame"]) == [12, 15, 18, 21, 24, 27, 30]


def test_image_folder(mission, tmp_path):
    out = tmp_path / "out"
    result = run([mission["images"], "-o", out, "--fps", 2, "--workers", 1, "-q",
                  "--no-report"])
    assert result.exit_code == 0, result.output
    frames = pd.read_csv(out / "frames.csv")
    assert len(frames) == 12 and frames["time_s"].iloc[3] == pytest.approx(1.5)


def test_bad_inputs(mission, tmp_path):
    out = tmp_path / "out"
    one_line_error(run([tmp_path / "missing.mp4", "-o", out]), "does not exist")
    text = tmp_path / "notes.mp4"
    text.write_text("not a video")
    one_line_error(run([text, "-o", out]))
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    one_line_error(run([empty, "-o", out]))
    small = tmp_path / "small.png"
    import cv2
    import numpy as np

    cv2.imwrite(str(small), np.full((10, 10), 255, np.uint8))
    one_line_error(run([mission["video"], "--mask", small, "-o", out]), "mask")
    bad_nav = tmp_path / "nav.csv"
    bad_nav.write_text("t,east,north\n0,1,2\n")
    one_line_error(run([mission["video"], "--nav", bad_nav, "-o", out]), "time")
    cfg = tmp_path / "c.toml"
    cfg.write_text("[points]\nrule = 'median'\n")
    one_line_error(run([mission["video"], "--config", cfg, "-o", out]), "points.rule")
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "x.txt").write_text("mine")
    one_line_error(run([mission["video"], "-o", busy]), "not empty", "--overwrite")
    assert (busy / "x.txt").read_text() == "mine"


def test_truncated_video_keeps_the_frames_before_the_damage(mission, tmp_path):
    data = mission["video"].read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) * 2 // 3])
    out = tmp_path / "out"
    result = run([cut, "-o", out, "--workers", 1, "-q", "--no-report"])
    if result.exit_code == 2:  # the container's index sits past the cut: unreadable, said so
        assert "\n" not in result.output.strip()
        return
    assert result.exit_code == 0, result.output
    info = json.loads((out / "run.json").read_text())
    frames = pd.read_csv(out / "frames.csv")
    assert 0 < info["frames"]["analysed"] < 48 and info["frames"]["skipped"] > 0
    assert info["frames"]["analysed"] + info["frames"]["skipped"] == 48
    assert list(frames["frame"]) == list(range(len(frames)))


def test_unreadable_image_in_a_folder_is_skipped_and_counted(mission, tmp_path):
    import shutil

    folder = tmp_path / "stills"
    shutil.copytree(mission["images"], folder)
    (folder / "img5.png").write_bytes(b"not a png")
    out = tmp_path / "out"
    result = run([folder, "-o", out, "--fps", 1, "--workers", 1, "-q", "--no-report"])
    assert result.exit_code == 0, result.output
    info = json.loads((out / "run.json").read_text())
    assert info["frames"]["skipped"] == 1 and info["frames"]["analysed"] == 11
    assert info["frames"]["skipped_frames"][0]["frame"] == 5


def test_nav_problems(mission, tmp_path):
    out = tmp_path / "out"
    nav = tmp_path / "nav.csv"
    nav.write_text("time,x,y,range_m,heading_deg\n100,0,0,2,0\n101,1,0,2,0\n")
    one_line_error(run([mission["video"], "--nav", nav, "-o", out]), "do not overlap",
                   "100.000", "4.700")
    nav.write_text("time,lat\n0,1\n")
    one_line_error(run([mission["video"], "--nav", nav, "-o", out]), "lacks a position", "it has time, lat")
    nav.write_text("time,x,y\n2024-01-01T00:00:00Z,0,0\n2024-01-01T00:00:05Z,1,1\n")
    one_line_error(run([mission["video"], "--nav", nav, "-o", out]), "--video-start")
    ok = run([mission["video"], "--nav", nav, "--video-start", "2024-01-01T00:00:00Z", "-o", out,
              "--workers", 1, "-q", "--no-report"])
    assert ok.exit_code == 0, ok.output
    frames = pd.read_csv(out / "frames.csv")
    assert frames["utc"].iloc[10].startswith("2024-01-01T00:00:01")
    assert frames["x"].iloc[25] == pytest.approx(0.5)


def test_messy_nav_rows_are_cleaned_with_a_warning(mission, tmp_path):
    nav = tmp_path / "nav.csv"
    nav.write_text("time,x,y,range_m,heading_deg\n0,0,0,2,0\n3,3,0,2,0\n1,1,0,2,0\n1,9,9,2,0\n"
                   "2,,0,2,0\n5,5,0,2,0\n")
    out = tmp_path / "out"
    result = CliRunner().invoke(cli, ["analyze", str(mission["video"]), "--nav", str(nav),
                                      "-o", str(out), "--workers", "1", "--no-report"])
    assert result.exit_code == 0, result.output
    info = json.loads((out / "run.json").read_text())["inputs"]["nav"]
    assert (info["rows"], info["rows_used"], info["dropped_rows"]) == (6, 4, 2)
    assert (info["nan_rows"], info["duplicate_rows"], info["unordered_rows"]) == (1, 1, 1)
    assert "repeat an earlier time" in result.output and "not in order" in result.output
    frames = pd.read_csv(out / "frames.csv")
    # Fixes kept: t = 0, 1 (the first of the two), 3, 5, all at x = t.
    assert frames["x"].iloc[20] == pytest.approx(2.0)


@pytest.mark.slow
def test_nav_without_heading_still_maps_and_exports(mission, tmp_path):
    t = [0.5 * k for k in range(12)]  # a fix every 0.5 s over the 4.8 s video, no heading
    pd.DataFrame({"time": t, "lat": [-77.85 + 1e-6 * v for v in t],
                  "lon": [166.67 + 1e-6 * v for v in t], "range_m": 2.0}).to_csv(
        tmp_path / "nav.csv", index=False)
    out = tmp_path / "out"
    result = CliRunner().invoke(cli, ["analyze", str(mission["video"]), "--nav",
                                      str(tmp_path / "nav.csv"), "-o", str(out),
                                      "--workers", "1"])
    assert result.exit_code == 0, result.output
    assert result.output.count("nav.heading") == 1  # one warning names it
    frames = pd.read_csv(out / "frames.csv")
    det = pd.read_csv(out / "detections.csv")
    assert frames["lat"].notna().all() and frames["footprint_w_m"].notna().all()
    # each detection at the vehicle's position in its frame
    at = frames.set_index("frame").loc[det["frame"]]
    assert len(det) and det["lat"].notna().all()
    assert (det["lat"].to_numpy() == at["lat"].to_numpy()).all()
    features = json.loads((out / "anomalies.geojson").read_text())["features"]
    anomalies = pd.read_csv(out / "anomalies.csv")
    assert len(features) == len(anomalies) > 0
    assert (out / "assets" / "maps" / "anomalies.png").exists()
    assert (out / "assets" / "maps" / "footprints.png").exists()
