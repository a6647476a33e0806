"""How long `icemap report SEASON` takes over a batch folder of dives whose reports exist.

    python benchmarks/season.py DIVE_OUT [--dives 10] [--work DIR]

DIVE_OUT is the output folder of one simulated dive with its report (e.g. the simulator's
``hard`` preset at 640x360, 3000 frames, ``icemap analyze`` with its report). The season is
``--dives`` copies of it (hard links: same tables, same pictures, a folder name each, as
``icemap analyze a.mp4 b.mp4 ... -o SEASON`` lays them out), then one more. Prints the wall time
and peak RSS of ``icemap report SEASON -q`` (its own process) for: the first build (every dive
read), a re-run with nothing changed (every dive from ``SEASON/.season/``), and the re-run
after one more dive was added (that one read).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _copy(dive: Path, dest: Path) -> None:
    shutil.copytree(dive, dest, copy_function=os.link,
                    ignore=shutil.ignore_patterns(".icemap", ".report-build"))


def _report(season: Path) -> tuple[float, float]:
    icemap = Path(sys.executable).with_name("icemap")
    t = time.perf_counter()
    proc = subprocess.Popen([str(icemap), "report", str(season), "-q"])
    _pid, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status):
        raise SystemExit(f"icemap report {season} failed")
    return time.perf_counter() - t, usage.ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dive", type=Path, help="output folder of one dive, with its report.html")
    ap.add_argument("--dives", type=int, default=10)
    ap.add_argument("--work", type=Path, default=None)
    args = ap.parse_args()
    if not (args.dive / "report.html").is_file():
        raise SystemExit(f"{args.dive} has no report.html: run icemap report {args.dive} first")
    work = Path(tempfile.mkdtemp(prefix="icemap-season-", dir=args.work))
    season = work / "season-out"
    try:
        for k in range(args.dives):
            _copy(args.dive, season / f"dive-{k + 1:02d}")
        rows = [(f"first build, {args.dives} dives", *_report(season))]
        rows.append(("again, nothing changed", *_report(season)))
        _copy(args.dive, season / f"dive-{args.dives + 1:02d}")
        rows.append((f"one more dive ({args.dives + 1})", *_report(season)))
        print("\n| icemap report SEASON | wall s | peak RSS MB |\n|---|---:|---:|")
        for name, wall, rss in rows:
            print(f"| {name} | {wall:.1f} | {rss:.0f} |")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
