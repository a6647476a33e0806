"""The `adaptive` method on the real footage of ../shared/realdata: prints the goal figures.

    python benchmarks/realdata.py [--realdata PATH] [--pictures DIR] [--only buoys|mbari]

- WARM buoys (a fixed camera under sea ice, one image a day, chlorophyll measured beside it):
  Spearman correlation of `colour_novelty_pct` (and of the paper's `nonice_pct`) with `chl` per
  buoy; ROC AUC of each score for visibly green frames (chl >= 1) against clean ones
  (chl < 0.2) over both buoys; the share of the frame in the static mask (the instrument string
  hanging below the camera should be in it) and in the optics mask.
- MBARI clips: detections per frame; on the two clips with boxes (a detector's output, not
  hand-drawn), the share of detections that meet a box and of boxes met.
`--pictures DIR` writes the static masks and annotated frames as PNGs to look at (static mask
red on the buoys, darkened on the clips; optics mask blue); `--only`
measures one of the two parts (the buoys take about 10 s, the clips about 20 s of one core).
The footage is not part of icemap: without the folder this prints where it is expected and
exits 0.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
from scipy.stats import spearmanr

from icemap.config import AdaptiveParams, ColorParams
from icemap.core.adaptive import adaptive_anomalies, fit_background
from icemap.core.color import nonice_fraction

DEFAULT = Path(__file__).resolve().parents[1] / ".." / "shared" / "realdata"


def spread(n: int, k: int) -> list[int]:
    """``k`` indices spread evenly over ``range(n)`` (the fit's sample)."""
    return sorted(set(np.linspace(0, n - 1, min(n, k)).round().astype(int).tolist()))


def auc(pos: np.ndarray, neg: np.ndarray) -> float:
    """ROC AUC: the probability that a positive scores above a negative (ties count half)."""
    pos, neg = np.asarray(pos, float), np.asarray(neg, float)
    greater = (pos[:, None] > neg[None, :]).sum() + 0.5 * (pos[:, None] == neg[None, :]).sum()
    return float(greater / (len(pos) * len(neg)))


def buoys(root: Path, params: AdaptiveParams, pictures: Path | None) -> None:
    print("WARM buoys: colour_novelty_pct vs measured chlorophyll")
    print(f"{'buoy':<7}{'images':>7}{'Spearman cnov':>15}{'Spearman nonice':>17}"
          f"{'static %':>10}{'optics %':>10}{'fit s':>7}")
    pooled = {"cnov": [], "nonice": [], "chl": []}
    for name in ("buoy3", "buoy8"):
        rows = list(csv.DictReader(open(root / "warm-buoys" / f"{name}.csv")))
        rows.sort(key=lambda r: r["time"])
        images, chl = [], []
        for r in rows:
            img = cv2.imread(str(root / "warm-buoys" / name / r["file"]), cv2.IMREAD_COLOR)
            if img is None:
                continue
            images.append(img)
            chl.append(float(r["chl"]))
        t = time.perf_counter()
        model = fit_background([images[i] for i in spread(len(images), params.sample_frames)],
                               params=params)
        fit_s = time.perf_counter() - t
        cnov = [adaptive_anomalies(img, model=model, params=params).colour_novelty_pct
                for img in images]
        nonice = [nonice_fraction(img, params=ColorParams()) for img in images]
        static = 100.0 * (1.0 - model.static_mask.mean())
        optics = 100.0 * (1.0 - model.optics_mask.mean())
        print(f"{name:<7}{len(images):>7}{spearmanr(cnov, chl).statistic:>15.3f}"
              f"{spearmanr(nonice, chl).statistic:>17.3f}{static:>10.2f}{optics:>10.2f}"
              f"{fit_s:>7.2f}")
        pooled["cnov"] += cnov
        pooled["nonice"] += nonice
        pooled["chl"] += chl
        if pictures:
            cv2.imwrite(str(pictures / f"{name}_static_mask.png"),
                        model.static_mask.astype(np.uint8) * 255)
            mid = images[len(images) // 2].copy()
            mid[~model.static_mask] = (0, 0, 255)
            mid[~model.optics_mask] = (255, 0, 0)
            cv2.imwrite(str(pictures / f"{name}_static_overlay.png"), mid)
    chl = np.array(pooled["chl"])
    green, clean = chl >= 1.0, chl < 0.2
    cnov, nonice = np.array(pooled["cnov"]), np.array(pooled["nonice"])
    print(f"ROC AUC, chl >= 1 ({green.sum()}) vs chl < 0.2 ({clean.sum()}), both buoys: "
          f"colour_novelty_pct {auc(cnov[green], cnov[clean]):.3f}, "
          f"nonice_pct {auc(nonice[green], nonice[clean]):.3f}")


def read_video(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    return frames


def voc_boxes(folder: Path) -> dict[int, list[tuple[int, int, int, int]]]:
    """Boxes of f00000N.xml by frame index N - 1."""
    out = {}
    for xml in sorted(folder.glob("f*.xml")):
        index = int(xml.stem[1:]) - 1
        boxes = []
        for obj in ET.parse(xml).getroot().iter("object"):
            b = obj.find("bndbox")
            boxes.append(tuple(int(float(b.find(k).text))
                               for k in ("xmin", "ymin", "xmax", "ymax")))
        out[index] = boxes
    return out


def meets(d, box, grow=15) -> bool:
    x0, y0, x1, y1 = box
    return d.x0 < x1 + grow and x0 - grow < d.x1 and d.y0 < y1 + grow and y0 - grow < d.y1


def mbari(root: Path, params: AdaptiveParams, pictures: Path | None) -> None:
    print("\nMBARI clips: adaptive detections")
    print(f"{'clip':<34}{'frames':>7}{'det/frame':>10}{'on a box':>10}{'boxes met':>10}"
          f"{'static %':>10}{'optics %':>10}")
    clips = sorted((root / "mbari-deepsea-ai").glob("*.mp4"))
    clips += [root / "mbari-deepsea-track" / n / "video.mp4" for n in ("benthic", "midwater")]
    for clip in clips:
        frames = read_video(clip)
        if not frames:
            continue
        model = fit_background([frames[i] for i in spread(len(frames), params.sample_frames)],
                               params=params)
        results = [adaptive_anomalies(f, model=model, params=params) for f in frames]
        boxes = voc_boxes(clip.parent) if clip.name == "video.mp4" else {}
        on = total = met = n_boxes = 0
        for i, r in enumerate(results):
            total += len(r.detections)
            if i in boxes:
                on += sum(any(meets(d, b) for b in boxes[i]) for d in r.detections)
                met += sum(any(meets(d, b) for d in r.detections) for b in boxes[i])
                n_boxes += len(boxes[i])
        label = clip.parent.name + "/" + clip.name if clip.name == "video.mp4" else clip.name
        share_on = f"{100 * on / total:.0f} %" if boxes and total else "-"
        share_met = f"{met}/{n_boxes}" if boxes else "-"
        static = 100.0 * (1.0 - model.static_mask.mean())
        optics = 100.0 * (1.0 - model.optics_mask.mean())
        print(f"{label[:33]:<34}{len(frames):>7}{total / len(frames):>10.2f}{share_on:>10}"
              f"{share_met:>10}{static:>10.2f}{optics:>10.2f}")
        if pictures:
            i = len(frames) // 2
            img = frames[i].copy()
            img[~model.static_mask] //= 3
            img[~model.optics_mask] = img[~model.optics_mask] // 2 + np.uint8([100, 0, 0])
            for b in boxes.get(i, []):
                cv2.rectangle(img, b[:2], b[2:], (0, 255, 0), 2)
            for d in results[i].detections:
                cv2.rectangle(img, (d.x0, d.y0), (d.x1 - 1, d.y1 - 1), (0, 0, 255), 3)
                cv2.putText(img, d.extra["reason"], (d.x0, max(20, d.y0 - 6)), 0, 0.8,
                            (0, 0, 255), 2)
            name = clip.stem if clip.name != "video.mp4" else clip.parent.name
            cv2.imwrite(str(pictures / f"mbari_{name}.png"), cv2.resize(img, None, fx=0.5,
                                                                        fy=0.5))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--realdata", type=Path, default=DEFAULT)
    parser.add_argument("--pictures", type=Path, default=None)
    parser.add_argument("--only", choices=("buoys", "mbari"), default=None)
    args = parser.parse_args()
    root = args.realdata.resolve()
    if not (root / "warm-buoys").is_dir():
        print(f"realdata: {root} not found (expected ../shared/realdata beside the project, "
              "or pass --realdata PATH); nothing measured")
        return 0
    if args.pictures:
        args.pictures.mkdir(parents=True, exist_ok=True)
    cv2.setNumThreads(1)
    params = AdaptiveParams()
    if args.only != "mbari":
        buoys(root, params, args.pictures)
    if args.only != "buoys":
        mbari(root, params, args.pictures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
