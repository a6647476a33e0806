"""The first run after installing: an empty kernel cache is compiled once, announced once, and
timed apart from the analysis; `icemap warm-up` does it ahead."""

import json
import os
import subprocess
import sys

CLI = [sys.executable, "-c", "from icemap.cli.main import cli; cli()"]
MESSAGE = "first run after installing"


def icemap(args, cache):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    return subprocess.run([*CLI, *map(str, args)], env=env, capture_output=True, text=True,
                          timeout=900)


def test_first_run_compiles_once_and_says_so(mission, tmp_path):
    cache = tmp_path / "numba-cache"  # as after a fresh install: nothing compiled yet
    out = tmp_path / "out"
    args = ["analyze", mission["video"], "-o", out, "--workers", "2", "--no-report"]
    first = icemap(args, cache)
    assert first.returncode == 0, first.stderr
    assert first.stderr.count(MESSAGE) == 1, first.stderr
    assert first.stderr.count("compiled in") == 1
    timings = json.loads((out / "run.json").read_text())["timings"]
    assert timings["compile_s"] > 0

    second = icemap([*args, "--overwrite"], cache)
    assert second.returncode == 0, second.stderr
    assert MESSAGE not in second.stderr
    assert json.loads((out / "run.json").read_text())["timings"]["compile_s"] is None

    ahead = icemap(["warm-up"], cache)
    assert ahead.returncode == 0 and "already compiled" in ahead.stderr, ahead.stderr


def test_one_worker_first_run_and_warm_up_ahead(mission, tmp_path):
    cache = tmp_path / "numba-cache"
    ahead = icemap(["warm-up"], cache)
    assert ahead.returncode == 0 and "compiled in" in ahead.stderr, ahead.stderr
    out = tmp_path / "out"
    run = icemap(["analyze", mission["video"], "-o", out, "--workers", "1", "--no-report"],
                 cache)
    assert run.returncode == 0, run.stderr
    assert MESSAGE not in run.stderr
