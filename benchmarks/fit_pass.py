"""What the adaptive method's per-run fit pass costs, against the run it prepares.

Renders a simulated 1080p clip (benchmarks/clips.py), loops it to each length asked for, and
for each video times the fit pass alone (sampling the frames, decoding them, fitting the
background model) and, for lengths up to ``--analyse-up-to`` seconds, the whole
``icemap analyze`` run (default methods, ``--workers``). Longer runs are given the analysis time
at the frame rate measured on the longest analysed one (marked ``~``). Prints one table:

    python benchmarks/fit_pass.py                      # 10 s, 60 s, 600 s at 1920x1080
    python benchmarks/fit_pass.py --lengths 9 60 --size 1280x720

The goal (issue 11): the fit costs at most 5 % of the run's time at 1080p.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from clips import loop_clip, render_clip  # noqa: E402


def fit_seconds(video: Path, out: Path) -> tuple[float, int]:
    """Seconds of one fit pass on ``video`` (what ``icemap analyze`` runs first), and the
    number of frames it sampled."""
    from icemap.config import AnalysisConfig
    from icemap.io.sources import open_source
    from icemap.pipeline.background import fit_run_model

    config = AnalysisConfig()
    t0 = time.perf_counter()
    with open_source(video, threads=1) as source:
        desc = source.describe(hash=False)
        model = fit_run_model(source, out, config=config, start=0, stop=source.frame_count,
                              stride=1, source_desc=desc, mask=None, mask_digest=None,
                              resume=False)
    return time.perf_counter() - t0, len(model.sample)


def analysis_seconds(video: Path, out: Path, workers: int) -> tuple[float, float]:
    """(analysis_s, model_fit_s) of a whole ``icemap analyze`` run, from its run.json."""
    icemap = Path(sys.executable).with_name("icemap")
    subprocess.run([str(icemap), "analyze", str(video), "-o", str(out),
                    "--workers", str(workers), "-q", "--no-report", "--overwrite"], check=True)
    timings = json.loads((out / "run.json").read_text())["timings"]
    return float(timings["analysis_s"]), float(timings["model_fit_s"])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="1920x1080", help="WxH of the clip (default 1920x1080)")
    ap.add_argument("--lengths", type=float, nargs="+", default=[10, 60, 600],
                    help="video lengths, s (default 10 60 600)")
    ap.add_argument("--analyse-up-to", type=float, default=60,
                    help="run icemap analyze on videos up to this long, s (default 60)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--fps", type=float, default=30.0)
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory(prefix="icemap-fit-") as tmp:
        tmp = Path(tmp)
        clip = render_clip(tmp / "clip.mp4", size=(w, h), frames=int(10 * args.fps),
                           fps=args.fps)
        rows, rate = [], None
        for length in sorted(args.lengths):
            repeats = max(1, round(length / 10))
            video = clip if repeats == 1 else loop_clip(clip, tmp / f"v{repeats}.mp4",
                                                        repeats=repeats)
            fit_s, n = fit_seconds(video, tmp / f"fit{repeats}")
            frames = int(round(repeats * 10 * args.fps))
            if repeats * 10 <= args.analyse_up_to:
                analysis, in_run = analysis_seconds(video, tmp / f"run{repeats}", args.workers)
                rate, mark = frames / analysis, ""
            else:
                analysis, in_run, mark = (frames / rate if rate else float("nan")), None, "~"
            rows.append((repeats * 10, frames, n, fit_s, in_run, analysis, mark))
    print(f"fit pass vs run, {w}x{h}, {args.workers} workers (timings on a shared machine "
          f"are noisy)")
    print("| video, s | frames | sampled | fit alone, s | fit in run, s | run, s | fit / run |")
    print("|---|---|---|---|---|---|---|")
    for length, frames, n, fit_s, in_run, analysis, mark in rows:
        fit_in = "" if in_run is None else f"{in_run:.2f}"
        print(f"| {length:.0f} | {frames} | {n} | {fit_s:.2f} | {fit_in} | {mark}{analysis:.1f} "
              f"| {mark}{100 * fit_s / analysis:.1f} % |")


if __name__ == "__main__":
    main()
