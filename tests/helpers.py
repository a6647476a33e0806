"""Helpers of the pipeline and CLI tests: run ``icemap analyze``, read and compare its tables."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import psutil
from click.testing import CliRunner

from icemap.cli.main import cli

TABLES = ("frames.csv", "detections.csv", "anomalies.csv", "frames_of_interest.csv")


def run(args, env=None):
    """``icemap analyze ARGS`` through click's runner."""
    return CliRunner().invoke(cli, ["analyze", *map(str, args)], env=env,
                              catch_exceptions=False)


def tables(out):
    return {name: pd.read_csv(out / name) for name in TABLES}


def assert_same_tables(a, b):
    ta, tb = tables(a), tables(b)
    for name in TABLES:
        pd.testing.assert_frame_equal(ta[name], tb[name], obj=name)


def one_line_error(result, *needles):
    """The run failed with exit status 2 and one line that names each of ``needles``."""
    assert result.exit_code == 2, result.output
    text = result.output.strip()
    assert "\n" not in text and "Traceback" not in text, text
    for needle in needles:
        assert needle in text, text



def run_until_chunks(args, out, *, sig, chunks=1, marker="chunk-*.done.json", timeout=300):
    """Start ``icemap analyze ARGS`` as its own process group, as a user's shell would, and send
    ``sig`` to the whole group (the run and its workers) as soon as ``chunks`` chunk markers
    matching ``marker`` exist under ``out`` or its sub-folders (SIGINT: a user's Ctrl-C;
    SIGKILL: a crash).

    Returns the exit status and stderr. Fails the test when the run ended before the signal
    could be sent (it would have proved nothing).
    """
    cmd = [sys.executable, "-c", "from icemap.cli.main import cli; cli()", "analyze",
           *map(str, args)]
    # SIGINT back to its default in the run: a shell that started these tests in the
    # background (a CI script's `cmd &`) passes SIGINT down ignored, and Python then never
    # raises KeyboardInterrupt
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    out = Path(out)
    deadline = time.monotonic() + timeout
    sent = False
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            if len(list(out.glob(f".icemap/chunks/{marker}"))
                   + list(out.glob(f"*/.icemap/chunks/{marker}"))) >= chunks:
                os.killpg(proc.pid, sig)
                sent = True
                break
            time.sleep(0.002)
        _, stderr = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert sent, f"the run ended (status {proc.returncode}) before it could be stopped"
    wait_group_gone(proc.pid)
    return proc.returncode, stderr


def wait_group_gone(pgid, timeout=20.0):
    """Wait until every process of group ``pgid`` has ended (workers included)."""
    deadline = time.monotonic() + timeout
    while True:
        alive = []
        for p in psutil.process_iter():
            try:
                if os.getpgid(p.pid) == pgid and p.status() != psutil.STATUS_ZOMBIE:
                    alive.append(p)
            except (psutil.Error, ProcessLookupError):
                continue
        if not alive:
            return
        if time.monotonic() > deadline:
            raise AssertionError(f"processes of group {pgid} still alive: {alive}")
        time.sleep(0.05)
