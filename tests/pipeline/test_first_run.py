"""The first run after installing: an empty kernel cache is compiled once, announced once, and
timed apart from the analysis; `icemap warm-up` does it ahead."""

import json
import os
import subprocess
import sys

import pytest

CLI = [sys.executable, "-c", "from icemap.cli.main import cli; cli()"]
MESSAGE = "first run after installing"


def icemap(args, cache):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    return subprocess.run([*CLI, *map(str, args)], env=env, capture_output=True, text=True,
                          timeout=900)


@pytest.mark.slow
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

    # what the warm-up compiled is everything a chunk needs: analysing the video's frames,
    # with and without a mask, compiles nothing more
    check = subprocess.run([sys.executable, "-c", NOTHING_MORE, str(mission["video"])],
                           env={**os.environ, "NUMBA_CACHE_DIR": str(cache)},
                           capture_output=True, text=True, timeout=600)
    assert check.returncode == 0, check.stderr
    assert check.stdout.split() == ["compiled:"], check.stdout


NOTHING_MORE = """
import sys
import numpy as np
from numba.core import event
from icemap.pipeline.warmup import warm_up
from icemap.core.frame import analyze_frame
from icemap.io.sources import open_source
warm_up()
with event.install_recorder("numba:compile") as rec:
    with open_source(sys.argv[1]) as src:
        for _, _, frame in src.read_range(0, 48, 6):
            mask = np.ones(frame.shape[:2], np.uint8)
            mask[-20:, :40] = 0
            analyze_frame(frame)
            analyze_frame(frame, mask=mask)
print("compiled:", *[ev.data["dispatcher"].py_func.__qualname__ for _, ev in rec.buffer
                     if ev.is_start])
"""


@pytest.mark.slow
def test_one_worker_first_run_and_warm_up_ahead(mission, tmp_path):
    cache = tmp_path / "numba-cache"
    ahead = icemap(["warm-up"], cache)
    assert ahead.returncode == 0 and "compiled in" in ahead.stderr, ahead.stderr
    out = tmp_path / "out"
    run = icemap(["analyze", mission["video"], "-o", out, "--workers", "1", "--no-report"],
                 cache)
    assert run.returncode == 0, run.stderr
    assert MESSAGE not in run.stderr
