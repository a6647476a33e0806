"""`adaptive` on stills analysed one at a time (each image its own run): prints one table.

    python benchmarks/stills.py [--realdata PATH] [--pictures DIR]

Each frame of ../shared/realdata/mbari-deepsea-track (benthic: a flatfish on sediment;
midwater: faint jellies and krill) that has a VOC box file is analysed alone: the background
model is fitted on that one frame, as `icemap analyze IMAGE` does, and `adaptive` and the
paper's `hue-threshold` are run on it. A detection is *on the object* when at least 30 % of
its box's pixels lie inside an object's box; an object is *found* when a detection on it
meets it. The boxes are a detector's output, not hand-drawn. Without the folder this prints
where it is expected and exits 0.
"""

from __future__ import annotations

import argparse
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2

from icemap.config import AdaptiveParams, HueAnomalyParams
from icemap.core.adaptive import adaptive_anomalies, fit_background
from icemap.core.color import hue_anomalies
from realdata import read_video  # benchmarks/realdata.py, beside this script

DEFAULT = Path(__file__).resolve().parents[1] / ".." / "shared" / "realdata"


def voc(xml: Path, width: int) -> list[tuple[int, int, int, int]]:
    """The object boxes of one VOC file, in the frame's pixels (the files give their own
    image width; the benthic clip's frames are narrower than it, and the boxes are scaled)."""
    root = ET.parse(xml).getroot()
    scale = width / float(root.find("size/width").text)
    boxes = []
    for obj in root.iter("object"):
        b = obj.find("bndbox")
        x0, y0, x1, y1 = (float(b.find(k).text) for k in ("xmin", "ymin", "xmax", "ymax"))
        boxes.append((round(x0 * scale), round(y0), round(x1 * scale), round(y1)))
    return boxes


def inside_share(d, box) -> float:
    """Share of the detection's box pixels inside ``box``."""
    x0, y0, x1, y1 = box
    ix = max(0, min(d.x1, x1) - max(d.x0, x0))
    iy = max(0, min(d.y1, y1) - max(d.y0, y0))
    return ix * iy / max(1, (d.x1 - d.x0) * (d.y1 - d.y0))


def score(detections, boxes) -> tuple[int, int, int]:
    """(detections on an object, objects found, detections)."""
    on = [any(inside_share(d, b) >= 0.3 for b in boxes) for d in detections]
    found = sum(any(inside_share(d, b) >= 0.3 for d in detections) for b in boxes)
    return sum(on), found, len(detections)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--realdata", type=Path, default=DEFAULT)
    parser.add_argument("--pictures", type=Path, default=None)
    args = parser.parse_args()
    root = args.realdata.resolve() / "mbari-deepsea-track"
    if not root.is_dir():
        print(f"stills: {root} not found (expected ../shared/realdata beside the project, or "
              "pass --realdata PATH); nothing measured")
        return 0
    if args.pictures:
        args.pictures.mkdir(parents=True, exist_ok=True)
    cv2.setNumThreads(1)
    params, hue = AdaptiveParams(), HueAnomalyParams()
    print(f"{'clip':<10}{'method':<15}{'images':>7}{'found in':>9}{'objects':>9}"
          f"{'precision':>10}{'false/img':>10}")
    for name in ("benthic", "midwater"):
        frames = read_video(root / name / "video.mp4")
        totals = {"adaptive": [0, 0, 0, 0, 0], "hue-threshold": [0, 0, 0, 0, 0]}
        n = 0
        for xml in sorted((root / name).glob("f*.xml")):
            i = int(xml.stem[1:]) - 1
            if i >= len(frames):
                continue
            frame = frames[i]
            boxes = voc(xml, frame.shape[1])
            n += 1
            model = fit_background([frame], params=params)
            results = {"adaptive": adaptive_anomalies(frame, model=model, params=params).detections,
                       "hue-threshold": hue_anomalies(frame, method="hue-threshold", params=hue)}
            for method, dets in results.items():
                on, found, total = score(dets, boxes)
                t = totals[method]
                t[0] += found > 0
                t[1] += found
                t[2] += on
                t[3] += total
                t[4] += len(boxes)
            if args.pictures:
                img = frame.copy()
                for b in boxes:
                    cv2.rectangle(img, b[:2], b[2:], (0, 255, 0), 3)
                for d in results["adaptive"]:
                    cv2.rectangle(img, (d.x0, d.y0), (d.x1 - 1, d.y1 - 1), (0, 0, 255), 3)
                cv2.imwrite(str(args.pictures / f"{name}_{i:02d}.png"),
                            cv2.resize(img, None, fx=0.4, fy=0.4))
        for method, (imgs, found, on, total, objects) in totals.items():
            precision = f"{on / total:.2f}" if total else "-"
            print(f"{name:<10}{method:<15}{n:>7}{imgs:>9}{f'{found}/{objects}':>9}"
                  f"{precision:>10}{(total - on) / max(1, n):>10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
