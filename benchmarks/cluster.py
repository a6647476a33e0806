"""Frames per second of ``icemap analyze`` on a Dask cluster started as users start one, with 1
and 2 worker processes, beside the local engine; prints one table.

    python benchmarks/cluster.py MISSION [--workers 1 2] [--work DIR]

MISSION is a folder of ``icemap simulate`` (mission.mp4, nav.csv, camera.toml). For each count
of workers the script starts ``dask scheduler`` and that many ``dask worker --nthreads 1``
processes on 127.0.0.1 (the commands of docs/scaling.md), runs ``icemap analyze --engine dask
--scheduler ADDRESS --no-report`` and reads ``run.json``'s analysis time (the chunks, without
the model fit, the merge and linking), then stops the cluster; the same with ``--engine local
--workers N``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent


def start_cluster(work: Path, workers: int) -> tuple[str, list[subprocess.Popen]]:
    info = work / "scheduler.json"
    info.unlink(missing_ok=True)
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                 env=env)
    procs = [subprocess.Popen([BIN / "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", info], **quiet)]
    while not info.exists():
        time.sleep(0.1)
    for _ in range(workers):
        procs.append(subprocess.Popen([BIN / "dask", "worker", "--scheduler-file", info,
                                       "--nthreads", "1", "--host", "127.0.0.1",
                                       "--no-dashboard"], **quiet))
    from distributed import Client

    address = json.loads(info.read_text())["address"]
    with Client(address, timeout=60) as client:
        client.wait_for_workers(workers, timeout=60)
    return address, procs


def stop(procs: list[subprocess.Popen]) -> None:
    for proc in procs:
        os.killpg(proc.pid, signal.SIGTERM)
    for proc in procs:
        proc.wait(timeout=30)


def analyse(mission: Path, out: Path, *engine: str) -> dict:
    subprocess.run([BIN / "icemap", "analyze", mission / "mission.mp4", "--nav",
                    mission / "nav.csv", "--config", mission / "camera.toml", "-o", out,
                    "--overwrite", "-q", "--no-report", *engine], check=True)
    return json.loads((out / "run.json").read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", type=Path)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--work", type=Path, default=Path("cluster-bench"))
    args = ap.parse_args()
    work = args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    mission = args.mission.resolve()
    rows = []
    for n in args.workers:
        address, procs = start_cluster(work, n)
        try:
            run = analyse(mission, work / f"dask-{n}", "--engine", "dask", "--scheduler",
                          address)
        finally:
            stop(procs)
        rows.append(("dask scheduler + workers", n, run))
        run = analyse(mission, work / f"local-{n}", "--engine", "local", "--workers", str(n))
        rows.append(("local", n, run))
    frames = rows[0][2]["frames"]["analysed"]
    size = rows[0][2]["inputs"]["source"]
    print(f"{mission.name}: {frames} frames, {size['width']}x{size['height']}, load "
          f"{os.getloadavg()[0]:.1f} at the end\n")
    print("| engine | worker processes | analysis s | frames/s |")
    print("|---|---|---|---|")
    for engine, n, run in rows:
        t = run["timings"]["analysis_s"]
        print(f"| {engine} | {n} | {t:.1f} | {frames / t:.1f} |")


if __name__ == "__main__":
    main()
