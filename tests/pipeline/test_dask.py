"""The Dask engine on a tiny mission: same tables as the local engine, a worker killed mid-chunk,
an existing cluster given by address, errors from tasks and from the connection."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from helpers import assert_same_tables, run

pytest.importorskip("distributed")
pytestmark = pytest.mark.slow  # Dask clusters start in seconds


def listening_ports() -> set[int]:
    return {c.laddr.port for c in psutil.Process().net_connections(kind="tcp")
            if c.status == psutil.CONN_LISTEN}


def assert_no_workers_left() -> None:
    workers = [p for p in psutil.Process().children(recursive=True)
               if "spawn_main" in " ".join(_cmdline(p))]
    _, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive, alive


def _cmdline(process) -> list[str]:
    try:
        return process.cmdline()
    except psutil.Error:
        return []


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    path = tmp_path_factory.mktemp("dask-config") / "chunks.toml"
    path.write_text("[pipeline]\nchunk_frames = 10\n")
    return path


@pytest.fixture(scope="module")
def reference(mission, config, tmp_path_factory):
    """The local engine's tables, with navigation and mask."""
    out = tmp_path_factory.mktemp("dask-reference") / "local"
    result = run([mission["video"], "--nav", mission["nav"], "--mask", mission["mask"], "-o", out,
                  "--config", config, "--workers", 1, "-q", "--no-report"])
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="module")
def cluster():
    """An already running cluster, as ``--scheduler`` expects: 2 processes of 1 thread.

    Its scheduler lives in this process and logs from a thread at any time: only errors, so
    that nothing lands in another test's captured output.
    """
    from distributed import LocalCluster

    log = logging.getLogger("distributed")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False},
                          silence_logs=logging.ERROR) as running:
            yield running
    finally:
        log.setLevel(level)
    assert_no_workers_left()


def test_dask_local_cluster_gives_the_local_tables(mission, config, reference, tmp_path):
    ports = listening_ports()
    out = tmp_path / "dask"
    result = run([mission["video"], "--nav", mission["nav"], "--mask", mission["mask"], "-o", out,
                  "--config", config, "--engine", "dask", "--workers", 2, "-q", "--no-report"])
    assert result.exit_code == 0, result.output
    assert_same_tables(reference, out)
    assert json.loads((out / "run.json").read_text())["timings"]["engine"] == "dask"
    assert_no_workers_left()
    assert listening_ports() <= ports  # the LocalCluster's scheduler port is closed again


def test_worker_killed_mid_chunk_is_recomputed(mission, reference, tmp_path):
    from distributed import Client, LocalCluster

    tiny = tmp_path / "tiny-chunks.toml"
    tiny.write_text("[pipeline]\nchunk_frames = 2\n")  # 24 chunks: many left after the first
    out = tmp_path / "killed"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False},
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        cmd = [sys.executable, "-c", "from icemap.cli.main import cli; cli()", "analyze",
               *map(str, [mission["video"], "--nav", mission["nav"], "--mask", mission["mask"],
                          "-o", out, "--config", tiny, "--engine", "dask", "--scheduler",
                          cluster.scheduler_address, "-q", "--no-report"])]
        proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
        victim = None
        while proc.poll() is None and victim is None:
            if list((out / ".icemap" / "chunks").glob("*.done.json")):
                busy = [addr for addr, keys in client.processing().items()
                        if any(str(k).startswith("icemap-chunk") for k in keys)]
                if busy:
                    victim = busy[0]
            time.sleep(0.002)
        assert victim is not None, "the run ended before a worker could be stopped"
        # the worker dies as if the machine's OOM killer had taken it, mid-chunk
        nanny = next(w for w in cluster.workers.values() if w.worker_address == victim)
        os.kill(nanny.pid, signal.SIGKILL)
        _, stderr = proc.communicate(timeout=300)
        assert proc.returncode == 0, stderr
    assert_same_tables(reference, out)


def test_existing_cluster_by_address_runs_a_batch(mission, config, reference, cluster, tmp_path):
    second = tmp_path / "copy"
    second.mkdir()
    (second / "dive.mp4").write_bytes(mission["video"].read_bytes())
    out = tmp_path / "batch"
    result = run([mission["video"], second / "dive.mp4", "--nav", mission["nav"],
                  "--mask", mission["mask"], "-o", out, "--config", config, "--engine", "dask",
                  "--scheduler", cluster.scheduler_address, "-q", "--no-report"])
    assert result.exit_code == 0, result.output
    for name in ("dive", "dive-2"):
        assert_same_tables(reference, out / name)
    assert len(cluster.scheduler_info["workers"]) == 2  # the cluster is left running


def test_error_in_a_task_reaches_the_caller(cluster, tmp_path):
    from icemap.config import AnalysisConfig
    from icemap.errors import VideoError
    from icemap.pipeline.chunks import Chunk, ChunkTask
    from icemap.pipeline.dask_engine import run_dask

    bad = tmp_path / "notes.mp4"
    bad.write_text("not a video")
    task = ChunkTask(chunk=Chunk(0, 0, 10), source=str(bad), source_options={}, index=None,
                     stride=1, config=AnalysisConfig(), mask=None, work_dir=str(tmp_path))
    with pytest.raises(VideoError, match="is not a readable video"):
        run_dask([task], lambda s: None, lambda n: None, scheduler=cluster.scheduler_address)


def test_unreachable_scheduler_is_one_line(mission, tmp_path, monkeypatch):
    from icemap.pipeline import dask_engine

    monkeypatch.setattr(dask_engine, "CONNECT_TIMEOUT", "0.5s")
    result = run([mission["video"], "-o", tmp_path / "out", "--engine", "dask",
                  "--scheduler", "tcp://127.0.0.1:9", "--workers", 1, "-q", "--no-report"])
    assert result.exit_code == 2
    text = result.output.strip()
    assert "\n" not in text and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in text


def test_scheduler_needs_the_dask_engine(mission, tmp_path):
    result = run([mission["video"], "-o", tmp_path / "out", "--scheduler", "tcp://x:8786"])
    assert result.exit_code == 2 and "--engine dask" in result.output


def test_worker_without_the_shared_files_is_one_line(tmp_path):
    from icemap.config import AnalysisConfig
    from icemap.errors import InputError
    from icemap.pipeline.chunks import Chunk, ChunkTask
    from icemap.pipeline.dask_engine import _can_see, _check_paths

    assert _can_see([str(tmp_path / "dive.mp4")], [str(tmp_path)]) == [str(tmp_path / "dive.mp4")]

    class Cluster:  # one worker sees the files, the other one does not
        def run(self, function, *args):
            return {"tcp://a:1": [], "tcp://b:2": [str(tmp_path / "dive.mp4")]}

    task = ChunkTask(chunk=Chunk(0, 0, 10), source=str(tmp_path / "dive.mp4"), source_options={},
                     index=None, stride=1, config=AnalysisConfig(), mask=None,
                     work_dir=str(tmp_path))
    with pytest.raises(InputError, match="worker tcp://b:2 cannot see or write .*dive.mp4"):
        _check_paths(Cluster(), [task])
