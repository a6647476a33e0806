"""A Dask cluster started the way users start one - ``dask scheduler`` and two ``dask worker``
processes on the loopback, the output folder shared by path - gives the tables of the local
engine with 2 workers, also when one worker process is killed mid-run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from helpers import assert_same_tables, run

pytest.importorskip("distributed")
pytestmark = pytest.mark.slow  # a cluster of three processes starts in seconds

START_TIMEOUT = 60  # s for the scheduler and both workers to be up
RUN_TIMEOUT = 300  # s for one analysis of the tiny mission


def _dask() -> str:
    found = Path(sys.executable).parent / "dask"
    return str(found) if found.exists() else shutil.which("dask")


def _stop(procs: list[subprocess.Popen]) -> None:
    """SIGTERM each process group, then SIGKILL what is left; wait for all."""
    for proc in procs:
        if proc.poll() is None:
            with _gone():
                os.killpg(proc.pid, signal.SIGTERM)
    deadline = time.monotonic() + 15
    for proc in procs:
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            with _gone():
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


class _gone:
    """Ignore a process (group) that has already exited."""

    def __enter__(self):
        return self

    def __exit__(self, kind, value, tb):
        return kind is ProcessLookupError


@pytest.fixture
def dask_cluster(tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes (one thread each), each in its own
    process group, as a user would start them in three terminals; stopped at the end."""
    from distributed import Client

    info = tmp_path / "scheduler.json"
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    logs = tmp_path / "cluster-logs"
    logs.mkdir()

    def start(name, *args):
        with open(logs / f"{name}.log", "w") as handle:
            return subprocess.Popen([_dask(), *args], env=env, stdout=handle,
                                    stderr=subprocess.STDOUT, start_new_session=True)

    procs = [start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", "0",
                   "--no-dashboard", "--scheduler-file", str(info))]
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert info.exists(), (logs / "scheduler.log").read_text()
        for i in range(2):
            procs.append(start(f"worker{i}", "worker", "--scheduler-file", str(info),
                               "--nthreads", "1", "--nworkers", "1", "--host", "127.0.0.1",
                               "--no-dashboard", "--death-timeout", "60"))
        address = json.loads(info.read_text())["address"]
        with Client(address, timeout=START_TIMEOUT) as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT)
            yield dict(address=address, workers=procs[1:], client=client)
    finally:
        _stop(procs)


@pytest.fixture(scope="module")
def local_two(mission, tmp_path_factory):
    """The local engine's tables with 2 workers, navigation and mask."""
    config = tmp_path_factory.mktemp("cluster-config") / "chunks.toml"
    config.write_text("[pipeline]\nchunk_frames = 4\n")
    out = tmp_path_factory.mktemp("cluster-reference") / "local"
    result = run([mission["video"], "--nav", mission["nav"], "--mask", mission["mask"], "-o", out,
                  "--config", config, "--workers", 2, "-q", "--no-report"])
    assert result.exit_code == 0, result.output
    return out, config


def _analyse(mission, config, out, address) -> subprocess.Popen:
    cmd = [sys.executable, "-c", "from icemap.cli.main import cli; cli()", "analyze",
           *map(str, [mission["video"], "--nav", mission["nav"], "--mask", mission["mask"],
                      "-o", out, "--config", config, "--engine", "dask", "--scheduler",
                      address, "-q", "--no-report"])]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_a_cluster_of_dask_processes_gives_the_local_tables(mission, local_two, dask_cluster,
                                                            tmp_path):
    reference, config = local_two
    out = tmp_path / "cluster"
    proc = _analyse(mission, config, out, dask_cluster["address"])
    _, stderr = proc.communicate(timeout=RUN_TIMEOUT)
    assert proc.returncode == 0, stderr
    assert_same_tables(reference, out)
    run_json = json.loads((out / "run.json").read_text())
    assert run_json["timings"]["engine"] == "dask"


def test_a_worker_process_killed_mid_run_leaves_the_same_tables(mission, local_two, dask_cluster,
                                                                tmp_path):
    reference, config = local_two
    tiny = tmp_path / "tiny-chunks.toml"
    tiny.write_text("[pipeline]\nchunk_frames = 2\n")  # many chunks left after the first
    out = tmp_path / "killed"
    proc = _analyse(mission, tiny, out, dask_cluster["address"])
    try:
        deadline = time.monotonic() + RUN_TIMEOUT
        while (proc.poll() is None and time.monotonic() < deadline
               and not list((out / ".icemap" / "chunks").glob("*.done.json"))):
            time.sleep(0.002)
        assert proc.poll() is None, "the run ended before a worker could be killed"
        # the whole `dask worker` process group, as the OOM killer or a lost node would
        victim = dask_cluster["workers"][0]
        os.killpg(victim.pid, signal.SIGKILL)
        victim.wait(timeout=30)
        _, stderr = proc.communicate(timeout=RUN_TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr
    assert_same_tables(reference, out)
