"""Compare the tables of two sets of icemap runs byte for byte; prints one table.

    python benchmarks/compare_outputs.py REF NEW [--make REF_OR_NEW --source TREE]

REF and NEW each hold ``demo/`` (what ``icemap demo REF/demo`` writes) and ``repro/`` (the steps
of ``make reproduce``, written under ``REF/repro``). For each run, every table
(``frames.csv``, ``detections.csv``, ``anomalies.csv``, ``frames_of_interest.csv``) is compared
byte for byte, and ``evaluation.json`` (when both have one) as JSON without the paths it
records. Exit status 1 when any differs. A refactoring that means to keep the outputs identical
must show 'identical' on every row.

``--make DIR --source TREE`` first produces DIR from the icemap source tree TREE (a checkout,
e.g. ``git archive`` of a commit), run with this interpreter and its packages; with
``--mission REF/repro/mission`` it analyses that simulated mission instead of simulating it
again (the simulator is not what is compared, and at 1600x900 it is the slow part).
"""

from __future__ import annotations

import argparse
import filecmp
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

RUNS = ("demo/run", "repro/run")
TABLES = ("frames.csv", "detections.csv", "anomalies.csv", "frames_of_interest.csv")
OPTIONAL = ("evaluation.json",)


def make(dest: Path, source: Path, mission: Path | None = None) -> float:
    """Write ``dest/demo`` and ``dest/repro`` with the icemap of ``source``; return seconds."""
    env = dict(os.environ, PYTHONPATH=str(source / "src"))
    icemap = [sys.executable, "-c",
              "import sys; from icemap.cli.main import cli; sys.argv[0] = 'icemap'; cli()"]
    shutil.rmtree(dest / "demo", ignore_errors=True)
    repro = dest / "repro"
    repro.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    subprocess.run(icemap + ["demo", str(dest / "demo"), "-q"], env=env, check=True)
    if mission is None:
        mission = repro / "mission"
        subprocess.run(icemap + ["simulate", str(mission), "--frames", "600", "--size",
                                 "1600x900", "--seed", "0", "--overwrite", "-q"],
                       env=env, check=True)
    (repro / "config.toml").write_text((mission / "camera.toml").read_text()
                                       + (source / "benchmarks" / "reproduce.toml").read_text())
    subprocess.run(icemap + ["analyze", str(mission / "mission.mp4"), "--nav",
                             str(mission / "nav.csv"), "--config", str(repro / "config.toml"),
                             "-o", str(repro / "run"), "--overwrite", "-q", "--no-report"],
                   env=env, check=True)
    subprocess.run(icemap + ["evaluate", str(repro / "run"), "--truth",
                             str(mission / "truth.json"), "-q"], env=env, check=True)
    return time.perf_counter() - t0


def compare(ref: Path, new: Path) -> list[tuple[str, str, int, str]]:
    rows = []
    for run in RUNS:
        for name in TABLES + OPTIONAL:
            a, b = ref / run / name, new / run / name
            if name in OPTIONAL and not (a.is_file() and b.is_file()):
                continue
            if not a.is_file() or not b.is_file():
                rows.append((run, name, 0, "missing in " + (str(ref) if not a.is_file()
                                                             else str(new))))
                continue
            same = (filecmp.cmp(a, b, shallow=False) if name in TABLES
                    else _scores(a) == _scores(b))
            rows.append((run, name, a.stat().st_size, "identical" if same else "DIFFERENT"))
    return rows


def _scores(path: Path) -> dict:
    """evaluation.json without the folders and the command it names (they differ between REF
    and NEW)."""
    data = json.loads(path.read_text())
    for key in ("run", "truth"):
        data.get(key, {}).pop("path", None)
    data.get("run", {}).pop("command", None)
    return data


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ref", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--make", type=Path, help="produce this folder (REF or NEW) first")
    ap.add_argument("--source", type=Path, help="icemap source tree for --make")
    ap.add_argument("--mission", type=Path, help="--make: analyse this simulated mission")
    args = ap.parse_args(argv)
    if args.make is not None:
        if args.source is None:
            ap.error("--make needs --source")
        seconds = make(args.make, args.source.resolve(), args.mission)
        print(f"made {args.make} from {args.source} in {seconds:.0f} s")
    rows = compare(args.ref, args.new)
    print(f"| run | table | bytes | {args.ref} vs {args.new} |")
    print("|---|---|---|---|")
    for run, name, size, verdict in rows:
        print(f"| {run} | {name} | {size} | {verdict} |")
    return 0 if rows and all(r[3] == "identical" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
