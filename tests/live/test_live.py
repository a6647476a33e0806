"""``icemap live``: streams on the loopback, a growing folder, replay equivalence with
``analyze``, drops, kill -9 and Ctrl-C, the status counters. Network only on 127.0.0.1; every
loop is bounded by a duration or an idle timeout."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from conftest import (RtspServer, UdpSender, free_udp_port, http_server, mpegts_bytes,
                      rtp_sender, scene, tcp_server, write_video)

from icemap.config import AnalysisConfig
from icemap.core.frame import analyze_frame
from icemap.live import LiveOptions, LiveRun, run_live
from icemap.errors import InputError
from icemap.live.sources import source_kind, stream_options

PAPER = AnalysisConfig().with_values(pipeline__methods=("points", "hue-peaks", "hue-threshold"))
ICEMAP = [str(Path(sys.executable).with_name("icemap"))]


def test_source_kinds_and_options(tmp_path, clip):
    assert source_kind("udp://0.0.0.0:5000") == "stream"
    assert source_kind("rtsp://10.0.0.2/live") == "stream"
    assert source_kind("/dev/video0") == "device"
    assert source_kind(str(tmp_path)) == "folder"
    assert source_kind(str(clip), replay=True) == "replay"
    with pytest.raises(InputError, match="--replay"):
        source_kind(str(clip))
    with pytest.raises(InputError, match="neither"):
        source_kind(str(tmp_path / "nothing"))
    url, fmt, opts = stream_options("udp://0.0.0.0:5000?pkt_size=1316")
    assert "fifo_size=65536" in url and "overrun_nonfatal=1" in url and "pkt_size=1316" in url
    assert stream_options("rtsp://cam/1")[2]["rtsp_transport"] == "tcp"
    sdp = tmp_path / "video.sdp"
    sdp.write_text("v=0\n")
    assert stream_options(str(sdp))[1] == "sdp"
    assert stream_options("/dev/video2")[1] == "v4l2"


def test_status_before_the_first_frame(tmp_path):
    (tmp_path / "incoming").mkdir()
    run = LiveRun(str(tmp_path / "incoming"), tmp_path / "out")
    s = run.status.snapshot()
    for key in ("frames_received", "frames_analysed", "frames_skipped", "latency_p50_s",
                "latency_p95_s", "anomalies", "model", "source_state"):
        assert key in s
    assert (s["frames_received"], s["frames_analysed"], s["frames_skipped"]) == (0, 0, 0)
    assert s["model"] == "none" and s["source_state"] == "waiting"
    assert s["latency_p50_s"] is None


def _write_slowly(path: Path, data: bytes):
    """Half the file, a pause longer than a poll, then the rest: a camera still writing."""
    with open(path, "wb") as f:
        f.write(data[: len(data) // 2])
        f.flush()
        time.sleep(0.15)
        f.write(data[len(data) // 2:])


def test_growing_image_folder(tmp_path):
    incoming = tmp_path / "DCIM"
    incoming.mkdir()
    out = tmp_path / "out"
    opts = LiveOptions(idle_timeout_s=2.0, workers=1, checkpoint_s=1.0)
    run = LiveRun(str(incoming), out, config=PAPER, options=opts)
    run.start()

    def camera():
        for i in range(5):
            ok, png = cv2.imencode(".png", scene(20 + i))
            _write_slowly(incoming / f"GOPR{i:04d}.png", png.tobytes())
            (incoming / "notes.txt").write_text("not an image")
            time.sleep(0.3)

    t = threading.Thread(target=camera)
    t.start()
    run.wait()
    t.join()
    info = run.finish()
    frames = pd.read_csv(out / "frames.csv")
    assert list(frames["file"]) == [f"GOPR{i:04d}.png" for i in range(5)]  # each once, in order
    assert list(frames["frame"]) == [0, 1, 2, 3, 4]
    assert not frames["skipped"].any()
    assert info["live"]["frames_received"] == 5
    # the same numbers as analysing each image on its own
    from icemap.core.frame import analyze_frame

    one = analyze_frame(scene(22), config=PAPER).as_record()
    assert frames.loc[2, "n_gftt"] == one["n_gftt"]
    assert frames.loc[2, "texture_pct"] == pytest.approx(one["texture_pct"], abs=1e-6)


@pytest.mark.slow
def test_udp_mpegts_stream_with_a_drop(tmp_path):
    """A stream sent at real-time pace over UDP, silent for 5 s in the middle: the run goes on,
    the gap is recorded, the frames after it are analysed."""
    port = free_udp_port()
    out = tmp_path / "out"
    opts = LiveOptions(idle_timeout_s=4.0, stall_s=1.0, checkpoint_s=1.0)
    run = LiveRun(f"udp://127.0.0.1:{port}", out, config=PAPER, options=opts)
    run.start()
    sender = UdpSender(port, 60, pause=(25, 5.0), start_delay=0.2)
    sender.start()
    run.wait()
    sender.join()
    info = run.finish()
    live = info["live"]
    assert len(live["gaps"]) == 1
    assert 4.0 <= live["gaps"][0]["seconds"] <= 8.0
    frames = pd.read_csv(out / "frames.csv")
    t = frames["time_s"].to_numpy()
    assert (np.diff(t) > 4.0).sum() == 1          # one hole of about 5 s in the times
    before, after = (t < t[np.argmax(np.diff(t))] + 1).sum(), (t > t[np.argmax(np.diff(t))] + 1).sum()
    assert before >= 5 and after >= 15
    assert live["frames_received"] == len(frames)
    assert json.loads((out / "run.json").read_text())["live"]["state"] == "finished"
    # the stream is kept, one file across the reconnect: frame i of it is the run's frame i
    # (and it may end with the few frames the decoder still held when the run stopped)
    kept_n = live["recording"]["frames"]
    assert live["recording"]["path"] == "recording.ts" and live["recording"]["stopped"] is None
    assert len(frames) <= kept_n <= len(frames) + 8
    assert info["inputs"]["source"]["recording"] == "recording.ts"
    from icemap.io.sources import open_source

    with open_source(out / "recording.ts") as kept:
        assert kept.frame_count == kept_n
        gap = int(np.argmax(np.diff(t)))
        scored = frames.index[~frames["skipped"]]     # (a busy machine skips some)
        near = [scored[scored <= gap].max(), scored[scored > gap].min()]
        for index, _, image in kept.read_frames(sorted({scored[0], *near, scored[-1]})):
            assert analyze_frame(image, config=PAPER).as_record()["texture_pct"] == \
                pytest.approx(frames.loc[index, "texture_pct"], abs=1e-6)


@pytest.mark.slow
def test_replay_scores_frames_as_analyze_does(tmp_path, clip):
    """Paper methods: every analysed frame's values equal those of ``icemap analyze``."""
    from icemap.pipeline.run import AnalyzeOptions, analyze_mission

    ref = tmp_path / "ref"
    analyze_mission(clip, ref, config=PAPER, options=AnalyzeOptions(workers=1))
    info = run_live(str(clip), tmp_path / "live", config=PAPER,
                    options=LiveOptions(replay=True, max_wait_s=5.0))
    a = pd.read_csv(ref / "frames.csv")
    b = pd.read_csv(tmp_path / "live" / "frames.csv")
    assert info["live"]["frames_skipped"] == 0 and len(b) == len(a) == 40
    shared = [c for c in a.columns if c != "utc"]
    pd.testing.assert_frame_equal(a[shared], b[shared])
    da = pd.read_csv(ref / "detections.csv")
    db = pd.read_csv(tmp_path / "live" / "detections.csv")
    pd.testing.assert_frame_equal(da.drop(columns="anomaly_id"), db.drop(columns="anomaly_id"))
    assert len(pd.read_csv(ref / "anomalies.csv")) == len(pd.read_csv(tmp_path / "live"
                                                                      / "anomalies.csv"))


def _live_process(args, log: Path):
    """``icemap live ARGS`` in its own process group, its messages into ``log``."""
    with open(log, "w") as f:
        return subprocess.Popen([*ICEMAP, "live", *args], stdout=f, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)


def _wait_for(predicate, timeout: float):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.2)
    return False


def _rows(path: Path) -> int:
    try:
        return len(pd.read_csv(path))
    except (FileNotFoundError, pd.errors.EmptyDataError):
        return 0


@pytest.mark.slow
def test_kill_9_leaves_readable_tables_and_a_report(tmp_path):
    # (write_video is imported at the top: inside a test, `conftest` may be another folder's)
    clip = write_video(tmp_path / "long.mp4", 300)   # 30 s: killed long before its end
    out = tmp_path / "out"
    log = tmp_path / "live.log"
    proc = _live_process([str(clip), "--replay", "-o", str(out), "--no-report", "-q"], log)
    try:
        assert _wait_for(lambda: _rows(out / "frames.csv") >= 60
                         and (out / "run.json").exists(), 90), log.read_text()
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)
    frames = pd.read_csv(out / "frames.csv")       # whole rows only
    assert len(frames) >= 60 and frames["frame"].is_monotonic_increasing
    assert frames["frame"].tolist() == list(range(len(frames)))
    pd.read_csv(out / "detections.csv")
    done = subprocess.run([*ICEMAP, "report", str(out), "-q"], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert (out / "report.html").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("sig, reason", [(signal.SIGINT, "Ctrl-C"), (signal.SIGTERM, "SIGTERM")])
def test_ctrl_c_or_sigterm_finishes_the_run(tmp_path, sig, reason):
    incoming = tmp_path / "incoming"
    incoming.mkdir()
    out = tmp_path / "out"
    log = tmp_path / "live.log"
    proc = _live_process([str(incoming), "-o", str(out), "--no-report",
                          "--config", str(_paper_toml(tmp_path))], log)
    try:
        for i in range(6):
            cv2.imwrite(str(incoming / f"img{i:03d}.png"), scene(20 + i))
        assert _wait_for(lambda: _rows(out / "frames.csv") >= 6, 90)
        os.killpg(proc.pid, sig)
        proc.wait(timeout=300)   # finishing takes seconds; minutes on a machine under load
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(30)
    assert proc.returncode == 0, log.read_text()
    info = json.loads((out / "run.json").read_text())
    assert info["live"]["state"] == "finished" and info["live"]["stop_reason"] == reason
    assert info["frames"]["analysed"] == 6
    for name in ("anomalies.csv", "frames_of_interest.csv", "frames.parquet"):
        assert (out / name).is_file()
    assert "skipped" in pd.read_csv(out / "frames.csv")


def _paper_toml(tmp_path: Path) -> Path:
    path = tmp_path / "paper.toml"
    path.write_text('[pipeline]\nmethods = ["points", "hue-peaks", "hue-threshold"]\n')
    return path


@pytest.mark.slow
def test_rtp_stream_described_by_an_sdp_file(tmp_path):
    port = free_udp_port()
    while port % 2:  # RTP on an even port, RTCP on the next
        port = free_udp_port()
    sender, sdp = rtp_sender(port, 40)
    (tmp_path / "vehicle.sdp").write_text(sdp)
    run = LiveRun(str(tmp_path / "vehicle.sdp"), tmp_path / "out", config=PAPER,
                  options=LiveOptions(idle_timeout_s=3.0, checkpoint_s=1.0))
    run.start()
    sender.start()
    run.wait()
    sender.join()
    info = run.finish()
    assert info["live"]["frames_received"] >= 20       # all but the first second or so
    assert info["frames"]["analysed"] == info["live"]["frames_analysed"] >= 20


@pytest.mark.slow
def test_tcp_mpegts_stream(tmp_path):
    server, port = tcp_server(mpegts_bytes(40), 4.0)
    server.start()
    run = LiveRun(f"tcp://127.0.0.1:{port}", tmp_path / "out", config=PAPER,
                  options=LiveOptions(idle_timeout_s=3.0, checkpoint_s=1.0))
    run.start()
    run.wait()
    server.join()
    info = run.finish(report=True)
    assert info["live"]["frames_received"] == 40       # TCP loses nothing
    out = tmp_path / "out"
    frames = pd.read_csv(out / "frames.csv")
    assert len(frames) == 40 and frames["time_s"].is_monotonic_increasing
    # the report draws the frames of interest from the stream's recording
    foi = pd.read_csv(out / "frames_of_interest.csv")["frame"]
    assert len(foi) and all((out / "assets" / "foi" / f"frame_{f:07d}.jpg").is_file() for f in foi)
    assert "missing from the report" not in (out / "report.html").read_text()


@pytest.mark.slow
def test_http_mpegts_stream(tmp_path):
    """An MPEG-TS stream over HTTP (as VLC or a topside encoder serves one): every frame, once;
    after the response ends, the source waits for it again and the run ends at the idle
    timeout."""
    server, port = http_server(mpegts_bytes(40), 3.0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        run = LiveRun(f"http://127.0.0.1:{port}/live.ts", tmp_path / "out", config=PAPER,
                      options=LiveOptions(idle_timeout_s=3.0, checkpoint_s=1.0))
        run.start()
        run.wait()
        info = run.finish()
    finally:
        server.shutdown()
        server.server_close()
    assert info["live"]["frames_received"] == 40
    assert info["live"]["recording"]["frames"] == 40
    frames = pd.read_csv(tmp_path / "out" / "frames.csv")
    assert frames["frame"].tolist() == list(range(40))


@pytest.mark.slow
def test_rtsp_stream_over_tcp(tmp_path):
    """rtsp:// as an IP camera or a topside encoder serves it: the session is set up over TCP
    (interleaved), and every frame arrives (TCP loses nothing)."""
    server = RtspServer(40)
    server.start()
    run = LiveRun(server.url, tmp_path / "out", config=PAPER,
                  options=LiveOptions(idle_timeout_s=3.0, stall_s=1.0, checkpoint_s=1.0))
    run.start()
    run.wait()
    info = run.finish()
    server.join(10)
    assert server.methods[-3:] == ["DESCRIBE", "SETUP", "PLAY"]
    assert info["live"]["frames_received"] >= 39      # all (the last may stay in the decoder)
    frames = pd.read_csv(tmp_path / "out" / "frames.csv")
    assert frames["frame"].tolist() == list(range(len(frames)))
    # RTP's first packet has no timestamp; the recording still holds every frame, in order
    assert info["live"]["recording"]["frames"] == len(frames)
    from icemap.io.sources import open_source

    scored = frames.index[~frames["skipped"]]
    with open_source(tmp_path / "out" / "recording.ts") as kept:
        assert kept.frame_count == len(frames)
        for index, _, image in kept.read_frames([scored[0], scored[-1]]):
            assert analyze_frame(image, config=PAPER).as_record()["texture_pct"] == \
                pytest.approx(frames.loc[index, "texture_pct"], abs=1e-6)


def test_a_protocol_ffmpeg_lacks_is_one_line(tmp_path):
    from click.testing import CliRunner

    from icemap.cli.main import cli

    result = CliRunner().invoke(cli, ["live", "srt://127.0.0.1:9", "-o", str(tmp_path / "o"),
                                      "--idle-timeout", "5", "-q"])
    assert result.exit_code == 2
    assert result.output.strip().count("\n") == 0
    assert "cannot read srt:// streams" in result.output


@pytest.mark.slow
def test_replay_with_the_runs_model_scores_adaptive_as_analyze_does(tmp_path, clip):
    """Every default method, adaptive too, once live uses the model analyze fitted."""
    from icemap.pipeline.run import AnalyzeOptions, analyze_mission

    ref = tmp_path / "ref"
    analyze_mission(clip, ref, options=AnalyzeOptions(workers=1))
    info = run_live(str(clip), tmp_path / "live", options=LiveOptions(
        replay=True, max_wait_s=5.0, model=ref / ".icemap" / "adaptive_model.npz"))
    assert info["live"]["frames_skipped"] == 0
    a = pd.read_csv(ref / "frames.csv")
    b = pd.read_csv(tmp_path / "live" / "frames.csv")
    assert (b["model_id"] == "given").all()
    shared = [c for c in a.columns if c != "utc"]
    pd.testing.assert_frame_equal(a[shared], b[shared])
    da = pd.read_csv(ref / "detections.csv")
    db = pd.read_csv(tmp_path / "live" / "detections.csv")
    assert (da["method"] == "adaptive").any()
    pd.testing.assert_frame_equal(da, db)


@pytest.mark.slow
def test_live_fits_its_own_model_and_rows_say_which_scored_them(tmp_path):
    """adaptive: the paper's methods alone until the model fitted on the stream's first
    1.5 s is ready, then adaptive too; every row names the model that scored it."""
    clip = write_video(tmp_path / "dive.mp4", 80)
    out = tmp_path / "live"
    info = run_live(str(clip), out, options=LiveOptions(replay=True, max_wait_s=5.0,
                                                        fit_s=1.5, refit_s=600.0))
    frames = pd.read_csv(out / "frames.csv")
    scored = frames[~frames["skipped"]]
    fitted = scored["model_id"].eq("m1").to_numpy()
    assert 0 < fitted.argmax() and fitted.any()       # none at first, then the model
    assert fitted[fitted.argmax():].all()               # and from then on every row
    assert scored["model_id"][~fitted].isna().all()
    det = pd.read_csv(out / "detections.csv")
    assert set(det.loc[det["method"] == "adaptive", "frame"]) <= set(scored["frame"][fitted])
    assert info["live"]["models"] == 1
    assert (out / ".icemap" / "adaptive_model_m1.npz").is_file()
