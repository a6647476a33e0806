"""The `adaptive` method's masks on simulated missions: prints one table.

    python benchmarks/masks.py [--preset overlay --caption-start 0.67] [--preset hard] ...
                               [--frames 300] [--size 1280x720] [--seed 0] [--work DIR]

For each preset (a mission simulated once into ``--work`` and reused), `adaptive` alone is run
(``[pipeline] methods = ["adaptive"]``, one worker) and evaluated against the truth; the table
gives its false frames (all, and those whose cause is an overlay or a vehicle part), the
anomalies found, the share of the truth's overlay pixels that the static or optics mask leaves
out in the frames they are in view (every 5th frame), the static mask's share of the frame and
its share outside the truth's overlay and vehicle regions grown by 4 px, and the optics mask's
share, and from the same evaluation the worst ice type's frame accuracy (Table IV's measure)
and the false frames per minute (10 fps). ``--caption-start`` sets the overlay caption's start
(share of the video) with the
timestamp on: the variant whose caption is in view only for the last third.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from icemap.evaluate.truth import load_truth

ROOT = Path(__file__).resolve().parents[1]


def icemap() -> list[str]:
    return [sys.executable, "-c",
            "import sys; from icemap.cli.main import cli; sys.argv[0] = 'icemap'; cli()"]


def mission(work: Path, preset: str, frames: int, seed: int, caption_start: float | None,
            size: str = "1280x720") -> Path:
    name = (f"{preset}-{frames}-s{seed}" + ("" if size == "1280x720" else f"-{size}")
            + ("" if caption_start is None else f"-c{caption_start}"))
    sim = work / name
    if (sim / "truth.json").exists():
        return sim
    args = ["simulate", str(sim), "--preset", preset, "--frames", str(frames), "--seed",
            str(seed), "--size", size, "-q", "--overwrite"]
    if caption_start is not None:
        sim.parent.mkdir(parents=True, exist_ok=True)
        toml = work / f"{name}.toml"
        toml.write_text(f"[overlay]\ncaption_start = {caption_start}\ntimestamp = true\n")
        args += ["--config", str(toml)]
    subprocess.run(icemap() + args, check=True)
    return sim


def measure(sim: Path, run: Path) -> dict:
    cfg = run.parent / (run.name + ".toml")
    cfg.parent.mkdir(parents=True, exist_ok=True)
    cfg.write_text((sim / "camera.toml").read_text() + '\n[pipeline]\nmethods = ["adaptive"]\n')
    subprocess.run(icemap() + ["analyze", str(sim / "mission.mp4"), "--nav", str(sim / "nav.csv"),
                               "--config", str(cfg), "-o", str(run), "--overwrite", "-q",
                               "--no-report", "--workers", "1"], check=True)
    subprocess.run(icemap() + ["evaluate", str(run), "--truth", str(sim / "truth.json"), "-q"],
                   check=True)
    s = json.loads((run / "evaluation.json").read_text())["methods"]["adaptive"]
    by_cause = s.get("false_by_cause", {})
    truth = load_truth(sim / "truth.json")

    def read(name):
        png = run / name
        return (cv2.imread(str(png), cv2.IMREAD_GRAYSCALE) == 0) if png.exists() else None

    static, optics = read("static_mask.png"), read("optics_mask.png")
    h, w = (static if static is not None else optics).shape
    static = np.zeros((h, w), bool) if static is None else static
    hidden = static if optics is None else static | optics
    covered = total = 0
    regions = np.zeros((h, w), bool)
    for f in sorted(truth.frames.index.tolist())[::5]:
        masks = truth.do_not_flag_masks(f, (w, h))
        for cause in ("overlay", "vehicle"):
            regions |= masks.get(cause, False)
        if "overlay" in masks:
            covered += np.count_nonzero(masks["overlay"] & hidden)
            total += np.count_nonzero(masks["overlay"])
    grown = cv2.dilate(regions.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    by_ice = {k: v for k, v in s["frame_accuracy_by_ice_pct"].items()
              if k not in ("straddling", "not straddling") and v["frames"]}
    worst = min(by_ice, key=lambda k: by_ice[k]["pct"])
    return dict(
        worst=f"{worst} {by_ice[worst]['pct']:.1f}",
        per_min=s["frames"]["with_false_detection"] / (s["frames"]["total"] / 10.0 / 60.0),
        false_frames=s["frames"]["with_false_detection"],
        overlay_false=sum(by_cause.get(c, {}).get("frames", 0) for c in ("overlay", "vehicle")),
        found=f"{s['anomalies']['detected']}/{s['anomalies']['total']}",
        overlay_masked=None if total == 0 else 100.0 * covered / total,
        static_pct=100.0 * static.mean(), static_outside_pct=100.0 * (static & ~grown).mean(),
        optics_pct=0.0 if optics is None else 100.0 * optics.mean())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", action="append", default=None)
    ap.add_argument("--caption-start", type=float, default=None,
                    help="the overlay preset's caption start (timestamp on)")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, action="append", default=None)
    ap.add_argument("--size", default="1280x720", help="frame size (default 1280x720)")
    ap.add_argument("--work", type=Path, default=ROOT / "bench-masks")
    args = ap.parse_args(argv)
    print("| preset | seed | worst ice type, acc. % | false frames | per min | of them "
          "overlay/vehicle | anomalies | overlay px masked % | static % | static outside "
          "regions % | optics % |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for preset in args.preset or ["overlay", "hard", "paper"]:
        for seed in args.seed or [0]:
            start = args.caption_start if preset == "overlay" else None
            sim = mission(args.work, preset, args.frames, seed, start, args.size)
            r = measure(sim, args.work / "runs" / sim.name)
            label = preset + ("" if start is None else f" (caption_start {start})") + (
                "" if args.size == "1280x720" else f" {args.size}")
            masked = "-" if r["overlay_masked"] is None else f"{r['overlay_masked']:.1f}"
            print(f"| {label} | {seed} | {r['worst']} | {r['false_frames']} | "
                  f"{r['per_min']:.1f} | {r['overlay_false']} | "
                  f"{r['found']} | {masked} | {r['static_pct']:.2f} | "
                  f"{r['static_outside_pct']:.2f} | {r['optics_pct']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
