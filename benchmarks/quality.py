"""Detection quality of every method on every simulator preset: writes docs/quality.md.

    python benchmarks/quality.py                       # the whole suite (make quality)
    python benchmarks/quality.py --preset hard --frames 200      # one preset, a short mission
    python benchmarks/quality.py --preset lit --preset murky --out /tmp/q.md

Each preset is simulated (``icemap simulate --preset NAME``, fixed seed, 1280x720, 600 frames;
``paper`` also at 1600x900 as ``make reproduce`` does), analysed with every method the pipeline
accepts (``[pipeline] methods``: the paper's, fusion and whatever else is registered),
evaluated against its truth, and summarised: per method the frame accuracy per ice type,
anomalies found / total, false frames per minute, unique anomalies against the truth, the colour
estimate's error, and what the false detections lie on. Renders and runs are kept in ``--work``
and reused when their settings are unchanged (so tuning a detector re-runs only the analysis:
``--reanalyse``). Presets run in parallel, ``--jobs`` at a time (each analysis with one worker).
A full run is kept in ``WORK/last_full_run.json``; ``--rewrite`` writes the page again from it
with the hand-written readings of ``benchmarks/quality_notes.md`` (``## PRESET`` or
``## PRESET-WxH`` sections) under the tables.

Timings measured while other work runs on the machine are noisy; the table says how long each
step took.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, fields
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SEED = 0
FPS = 10.0
PAPER_SIZE = (1600, 900)

# What each preset makes hard, for the paragraph under its table (the numbers are measured).
WHY = {
    "paper": "The paper's mission: evenly lit blue ice, clear water, no text in the picture.",
    "lit": "The vehicle's lamps: a warm hot spot, dark vignetted corners lit only by blue-green "
           "ambient light, auto-exposure that follows the scene.",
    "sediment": "Sediment-laden basal ice (yellow-brown bands and grains) along the right leg: "
                "background that is not blue.",
    "algae": "Green ice algae covering up to 60 % of the background along the bottom leg: a "
             "change of scene, not hundreds of anomalies.",
    "murky": "Turbid water: contrast falls with range, a blue-green haze, marine snow and "
             "bubbles drifting through the view.",
    "overlay": "A burned-in title and timestamp, a caption fading in at 40 %, a tether across "
               "the bottom-right corner.",
    "artefacts": "The camera's own colours: chromatic fringes, a Bayer demosaic on jagged ice, "
                 "sharpening, motion blur, soft focus, blocking at crf 33.",
    "hard": "All of the above at once, with a keyframe every 250 frames.",
}


@dataclass(frozen=True)
class Case:
    """One simulated mission to analyse."""

    preset: str
    size: tuple[int, int]
    frames: int
    seed: int = SEED

    @property
    def name(self) -> str:
        return f"{self.preset}-{self.size[0]}x{self.size[1]}-{self.frames}"


def all_methods() -> list[str]:
    """Every method the pipeline accepts: the choices of ``[pipeline] methods``."""
    from icemap.config import PipelineParams

    meta = {f.name: f.metadata for f in fields(PipelineParams)}["methods"]
    return list(meta["choices"])


def icemap_cli() -> list[str]:
    exe = Path(sys.executable).with_name("icemap")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "icemap.cli.main"]


def simulate_case(case: Case, work: Path) -> dict:
    """Render a case's mission unless the same settings are already rendered in ``work``."""
    from icemap.sim.config import preset_config, sim_config_toml
    from icemap.sim.writer import simulate

    mission = work / case.name / "mission"
    sim = preset_config(case.preset, mission=dict(frames=case.frames, width_px=case.size[0],
                                                  height_px=case.size[1], seed=case.seed,
                                                  fps=FPS))
    stamp = mission / "sim_config.toml"
    # the settings and the simulator's code: a changed renderer renders again
    code = hashlib.sha256()
    for f in sorted((ROOT / "src" / "icemap" / "sim").glob("*.py")):
        code.update(f.read_bytes())
    wanted = f"# simulator code {code.hexdigest()[:16]}\n" + sim_config_toml(sim)
    if stamp.is_file() and stamp.read_text() == wanted and (mission / "truth.json").is_file():
        return dict(case=case, render_s=0.0, reused=True)
    t, cpu = time.perf_counter(), time.process_time()
    simulate(mission, sim=sim, overwrite=True)
    stamp.write_text(wanted)
    return dict(case=case, render_s=time.perf_counter() - t,
                render_cpu_s=time.process_time() - cpu, reused=False)


def analyse_case(case: Case, work: Path, methods: list[str], reanalyse: bool) -> dict:
    """Analyse a rendered case with every method and evaluate it against its truth."""
    from icemap.evaluate import evaluate_run

    base = work / case.name
    mission, run = base / "mission", base / "run"
    config = base / "analysis.toml"
    # the render it analyses is part of the settings: a new render is analysed again
    render = hashlib.sha256((mission / "sim_config.toml").read_bytes()).hexdigest()[:16]
    text = f"# render {render}\n" + (mission / "camera.toml").read_text() + (
        "\n[pipeline]\nmethods = [" + ", ".join(f'"{m}"' for m in methods) + "]\n")
    t, cpu = time.perf_counter(), _children_cpu()
    stale = not (run / "frames.csv").is_file() or not config.is_file() \
        or config.read_text() != text or reanalyse
    if stale:
        config.write_text(text)
        cmd = icemap_cli() + ["analyze", str(mission / "mission.mp4"), "--nav",
                              str(mission / "nav.csv"), "--config", str(config), "-o", str(run),
                              "--overwrite", "--no-report", "--workers", "1", "-q"]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"{case.name}: icemap analyze failed: "
                               f"{(done.stderr or done.stdout).strip().splitlines()[-1:]}")
    analyse_s = time.perf_counter() - t if stale else 0.0
    analyse_cpu_s = _children_cpu() - cpu if stale else 0.0
    t, cpu = time.perf_counter(), time.process_time()
    result = evaluate_run(run, mission / "truth.json")
    truth = json.loads((mission / "truth.json").read_text())
    summary = summarise(result, truth, run, methods)
    for m, where in false_locations(run, mission / "truth.json", truth, methods).items():
        if m in summary:
            summary[m]["false_where"] = where
    return dict(case=case, analyse_s=analyse_s, analyse_cpu_s=analyse_cpu_s, evaluation=result,
                summary=summary, evaluate_s=time.perf_counter() - t,
                evaluate_cpu_s=time.process_time() - cpu)


def _children_cpu() -> float:
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def false_locations(run: Path, truth_path: Path, truth_doc: dict, methods: list[str]) -> dict:
    """Per method, what its false detections lie on: a do-not-flag region of the truth, a dark
    (vignetted) corner where the lamps do not reach, or plain ice of a type; frames counted."""
    import numpy as np
    import pandas as pd

    from icemap.evaluate.scoring import annotate_do_not_flag, match_detections
    from icemap.evaluate.truth import load_truth

    truth = load_truth(truth_path)
    size = tuple(truth.frame_size)
    det = pd.read_csv(run / "detections.csv")
    det = annotate_do_not_flag(det, truth, size)
    lamps = truth_doc["mission"].get("effects", {}).get("lamps", {})
    dark = None
    if lamps.get("enabled"):
        from icemap.sim.config import LampParams
        from icemap.sim.effects import lamp_field

        _, total = lamp_field(size, LampParams(**lamps))
        dark = total / total.max() < 0.3
    ice = truth.frames["ice_type"]
    out = {}
    for m in methods:
        scored, _ = match_detections(det, truth, method=m, frame_area=size[0] * size[1])
        false = scored[scored["outcome"] == "false"]
        if false.empty:
            out[m] = {}
            continue
        cx = np.clip(((false["x0"] + false["x1"]) // 2).to_numpy(), 0, size[0] - 1)
        cy = np.clip(((false["y0"] + false["y1"]) // 2).to_numpy(), 0, size[1] - 1)
        where = false["false_cause"].to_numpy().astype(object)
        plain = np.isin(where, ["other", "lit"])
        if dark is not None:
            corner = plain & dark[cy, cx]
            where[corner] = "dark corner"
            plain &= ~corner
        types = ice.reindex(false["frame"]).to_numpy()
        where[plain] = [f"{t} ice" + (" (lit)" if w == "lit" else "")
                        for t, w in zip(types[plain], where[plain])]
        frames = pd.Series(false["frame"].to_numpy()).groupby(where).nunique()
        out[m] = {str(k): int(v) for k, v in frames.sort_values(ascending=False).items()}
    return out


def run_case(case: Case, work: Path, methods: list[str], reanalyse: bool) -> dict:
    sim = simulate_case(case, work)
    out = analyse_case(case, work, methods, reanalyse)
    out["render_s"] = sim["render_s"]
    out["render_cpu_s"] = sim.get("render_cpu_s", 0.0)
    out["reused"] = sim["reused"]
    return out


# --------------------------------------------------------------------------- figures
def summarise(result: dict, truth: dict, run: Path, methods: list[str]) -> dict:
    """Per method: the figures of the table and what the paragraph needs."""
    import pandas as pd

    n_frames = result["frames"]["evaluated"]
    minutes = n_frames / FPS / 60
    frames = pd.read_csv(run / "frames.csv").set_index("frame")
    t_frames = pd.DataFrame(truth["frames"]).set_index("frame")
    target = 100 * (t_frames["nonice_fraction"] + t_frames.get("algae_coverage", 0.0))
    colour_cols = {"adaptive": "colour_novelty_pct"}
    kinds = {a["id"]: a["kind"] for a in truth["anomalies"]}
    out = {}
    for m in methods:
        s = result["methods"].get(m)
        if s is None:
            continue
        col = colour_cols.get(m, "nonice_pct" if m.startswith("hue") else None)
        colour = None
        if col and col in frames:
            err = (frames[col] - target.reindex(frames.index)).abs()
            colour = dict(mean_pp=float(err.mean()), within_1pp=float((err <= 1.0).mean() * 100))
        uniq = s.get("unique_anomalies") or {}
        out[m] = dict(
            by_ice={t: v["pct"] for t, v in s["frame_accuracy_by_ice_pct"].items()
                    if t not in ("straddling", "not straddling")},
            accuracy=s["frame_accuracy_pct"],
            found=s["anomalies"]["detected"], total=s["anomalies"]["total"],
            missed=[f"{i} {kinds.get(i, '?')}" for i in s["anomalies"]["missed_ids"]],
            false_frames=s["frames"]["with_false_detection"],
            false_per_min=s["frames"]["with_false_detection"] / minutes if minutes else None,
            false_frames_pct=100 * s["frames"]["with_false_detection"] / max(n_frames, 1),
            false_by_cause=s.get("false_by_cause", {}),
            unique=uniq.get("found"), unique_truth=uniq.get("truth"), colour=colour,
            scored_on=s["scored_on"],
        )
    return out


def _fmt(v, digits=1, suffix=""):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.{digits}f}{suffix}"


NOTES = ROOT / "benchmarks" / "quality_notes.md"
MASKS = ROOT / "benchmarks" / "quality_masks.md"  # the masks' table (benchmarks/masks.py)


def read_notes(path: Path = NOTES) -> dict[str, str]:
    """Hand-written readings of the last full run, per case: ``## NAME`` sections of ``path``
    (NAME as ``hard`` or ``paper-1600x900``), each shown under that case's table."""
    if not path.is_file():
        return {}
    notes: dict[str, list[str]] = {}
    current = None
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("## "):
            current = notes.setdefault(line[3:].strip(), [])
        elif current is not None:
            current.append(line)
    return {k: "\n".join(v).strip() for k, v in notes.items() if "".join(v).strip()}


def preset_markdown(case: Case, summary: dict, ice_types: list[str], timing: str,
                    note: str | None = None) -> str:
    lines = [f"### `{case.preset}` at {case.size[0]}x{case.size[1]}, {case.frames} frames", ""]
    lines.append(WHY.get(case.preset, ""))
    lines.append("")
    head = ["method"] + [f"acc. {t}" for t in ice_types] + [
        "anomalies found", "false frames / min", "unique (truth)", "colour error, pp (within 1)"]
    lines += ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for m, s in summary.items():
        colour = s["colour"]
        cells = [f"`{m}`"] + [_fmt(s["by_ice"].get(t), 1, " %") for t in ice_types] + [
            f"{s['found']} / {s['total']}",
            _fmt(s["false_per_min"], 1),
            f"{s['unique'] if s['unique'] is not None else '-'} ({s['unique_truth'] or '-'})",
            f"{colour['mean_pp']:.2f} ({colour['within_1pp']:.0f} %)" if colour else "-",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", paragraph(summary), ""]
    if note:
        lines += [f"**Why** (written from the figures of the run this page shows): {note}", ""]
    lines += [timing, ""]
    return "\n".join(lines)


def paragraph(summary: dict) -> str:
    """What fails and why, from the measured figures."""
    parts = []
    for m, s in summary.items():
        where = s.get("false_where", {})
        cause_txt = ", ".join(f"{c} {n}" for c, n in list(where.items())[:4])
        n = s["false_frames"]
        bits = [f"`{m}` flags {n} frame{'' if n == 1 else 's'} falsely "
                f"({s['false_frames_pct']:.0f} %)"]
        if cause_txt:
            bits.append(f"frames with false detections on {cause_txt}")
        if s["missed"]:
            shown = ", ".join(s["missed"][:6]) + (" ..." if len(s["missed"]) > 6 else "")
            bits.append(f"misses {len(s['missed'])} of {s['total']} ({shown})")
        worst = min(s["by_ice"].items(), key=lambda kv: kv[1] if kv[1] is not None else 101,
                    default=None)
        if worst and worst[1] is not None and worst[1] < 90:
            bits.append(f"worst ice type {worst[0]} ({worst[1]:.0f} % of frames right)")
        parts.append("; ".join(bits) + ".")
    return " ".join(parts)


def provenance() -> str:
    """When and on what code the run started: UTC time, commit, and whether the tree is clean."""
    def git(*a):
        done = subprocess.run(["git", "-C", str(ROOT), *a], capture_output=True, text=True)
        return done.stdout.strip() if done.returncode == 0 else ""

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    dirty = " with uncommitted changes" if git("status", "--porcelain", "--untracked-files=no") \
        else ""
    return f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, commit {commit}{dirty}"


def document(results: list[dict], methods: list[str], wall_s: float, jobs: int, *,
             pending: list[str] = (), notes: dict[str, str] | None = None,
             started: str = "") -> str:
    cpu_s = sum(r.get("render_cpu_s", 0.0) + r.get("analyse_cpu_s", 0.0)
                + r.get("evaluate_cpu_s", 0.0) for r in results)
    lines = ["# Detection quality on the simulator's presets", ""]
    if pending:
        lines += [f"**Partial: still running {', '.join(pending)}.**", ""]
    lines += [
        "Written by `make quality` (`benchmarks/quality.py`); do not edit by hand. Each preset of",
        "`icemap simulate` (docs/simulator.md) is rendered with seed 0, analysed with every",
        f"method the pipeline accepts ({', '.join(f'`{m}`' for m in methods)}) and scored by",
        "`icemap evaluate` (docs/evaluation.md): hue methods on the non-blue anomalies, the",
        "others on all.",
        "",
        "- **acc. TYPE**: frames of that majority ice type where 'any detection' equals 'an "
        "anomaly the method is scored on is visible' (Table IV).",
        "- **anomalies found**: distinct truth anomalies with at least one true detection.",
        "- **false frames / min**: frames with a false detection per minute of video (10 fps).",
        "- **unique (truth)**: anomalies the method's own linking makes of its detections, and "
        "how many truth anomalies it was scored on.",
        "- **colour error**: mean absolute difference, in percentage points, between the frame's "
        "colour score (`nonice_pct` for hue methods, `colour_novelty_pct` for `adaptive`) and the "
        "truth's non-blue share plus algae coverage; in brackets the frames within 1 point.",
        "- The paragraph under each table says, from the same run, how many frames each method "
        "flags falsely and what the false detections lie on (frames counted per place: the "
        "truth's do-not-flag regions overlay, vehicle, particles, algae-background; a dark corner "
        "where the lamps do not reach; else plain ice of a type, '(lit)' in the lamps' hot "
        "spot), what it misses and its worst ice type.",
        "- **Why**, where present: a reading of those figures written by hand after the run "
        "(`benchmarks/quality_notes.md`; `python benchmarks/quality.py --rewrite` puts it under "
        "the tables of the kept run, so the figures it reads are the ones shown).",
        "",
        (f"Started {started}. " if started else "")
        + f"Whole run: {wall_s / 60:.1f} min with {jobs} parallel jobs; "
        f"{cpu_s / 60:.1f} min of CPU in all, i.e. {cpu_s / 60 / max(jobs, 1):.1f} min on "
        f"{jobs} otherwise idle cores (the machine's other work makes wall times noisy).",
        "",
    ]
    notes = notes or {}
    for r in results:
        ice = r["ice_types"]
        timing = (f"Rendered in {r['render_s']:.0f} s ({r['render_cpu_s']:.0f} s of CPU), "
                  f"analysed in {r['analyse_s']:.0f} s ({r['analyse_cpu_s']:.0f} s of CPU), "
                  f"evaluated in {r.get('evaluate_s', 0):.0f} s "
                  f"({r.get('evaluate_cpu_s', 0):.0f} s of CPU)"
                  + (" (render reused)" if r.get("reused") else "") + ".")
        c = r["case"]
        note = notes.get(f"{c.preset}-{c.size[0]}x{c.size[1]}") or (
            notes.get(c.preset) if c.size == (1280, 720) else None)
        lines.append(preset_markdown(c, r["summary"], ice, timing, note))
    if MASKS.exists():  # the masks' own measurement (benchmarks/masks.py), kept beside the notes
        lines += ["", MASKS.read_text().strip(), ""]
    return "\n".join(lines)


# The frame of each preset shown in docs/simulator.md (of 600: where its effect shows best).
DOC_FRAMES = {"paper": 410, "lit": 262, "sediment": 250, "algae": 400, "murky": 52,
              "overlay": 300, "artefacts": 120, "hard": 345}


def write_doc_frames(out_dir: Path, size: tuple[int, int] = (1280, 720)) -> None:
    """One frame of every preset (the camera's render, before H.264) as a 640x360 JPEG."""
    import cv2

    from icemap.sim.config import preset_config
    from icemap.sim.mission import trajectory
    from icemap.sim.world import build_world
    from icemap.sim.writer import frame_views, make_camera

    out_dir.mkdir(parents=True, exist_ok=True)
    for preset, index in DOC_FRAMES.items():
        sim = preset_config(preset, mission=dict(width_px=size[0], height_px=size[1],
                                                 seed=SEED, fps=FPS))
        camera = make_camera(build_world(sim.mission, sim=sim), sim)
        views = frame_views(trajectory(sim.mission), FPS)
        for i in range(max(0, index - 20), index + 1):  # the auto-exposure settles
            img = camera.render(views[i], i)
        img = cv2.resize(img, (640, 360), interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(out_dir / f"sim-{preset}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 80])
        print(f"quality: wrote {out_dir / f'sim-{preset}.jpg'}", flush=True)


LAST_RUN = "last_full_run.json"


def keep_run(path: Path, results: list[dict], methods: list[str], wall_s: float, jobs: int,
             started: str) -> None:
    """Keep a full run's figures and timings, for :func:`rewrite`."""
    keep = [{k: v for k, v in r.items() if k != "evaluation"} | {"case": vars(r["case"])}
            for r in results]
    path.write_text(json.dumps(dict(wall_s=wall_s, jobs=jobs, methods=methods, started=started,
                                    results=keep), indent=1))


def rewrite(kept: Path, out: Path) -> int:
    """The page of the last full run again (its figures and timings), with the notes."""
    if not kept.is_file():
        print(f"quality: {kept} does not exist: run the full suite first (make quality)",
              file=sys.stderr)
        return 2
    last = json.loads(kept.read_text())
    results = []
    for r in last["results"]:
        c = r["case"]
        results.append(r | {"case": Case(c["preset"], tuple(c["size"]), c["frames"], c["seed"])})
    out.write_text(document(results, last["methods"], last["wall_s"], last["jobs"],
                            notes=read_notes(), started=last.get("started", "")))
    print(f"quality: wrote {out} from {kept}")
    return 0


def main(argv=None) -> int:
    from icemap.sim.config import PRESET_NAMES

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", action="append", choices=PRESET_NAMES,
                    help="preset to run (repeat for several; default: all)")
    ap.add_argument("--frames", type=int, default=600, help="frames per mission (default 600)")
    ap.add_argument("--size", default="1280x720", help="frame size (default 1280x720)")
    ap.add_argument("--no-paper-1600", action="store_true",
                    help="skip the paper preset at 1600x900 (make reproduce's size)")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="presets rendered and analysed at once (default 2)")
    ap.add_argument("--work", type=Path, default=ROOT / "bench-quality",
                    help="where renders and runs are kept and reused (default bench-quality/)")
    ap.add_argument("--out", type=Path, default=None,
                    help="Markdown to write (default: docs/quality.md for the full suite, "
                         "WORK/quality.md otherwise)")
    ap.add_argument("--reanalyse", action="store_true",
                    help="analyse again even where the run's settings are unchanged")
    ap.add_argument("--clean", action="store_true", help="delete WORK first")
    ap.add_argument("--rewrite", action="store_true",
                    help="only write the page again from the last full run kept in WORK (its "
                         "figures and timings) with benchmarks/quality_notes.md, and exit")
    ap.add_argument("--doc-frames", type=Path, default=None, metavar="DIR",
                    help="only write one frame of each preset as DIR/sim-PRESET.jpg (640x360; "
                         "docs/simulator.md shows those of docs/img) and exit")
    args = ap.parse_args(argv)
    if args.doc_frames:
        write_doc_frames(args.doc_frames)
        return 0
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        print(f"quality: --size must be WIDTHxHEIGHT, got {args.size!r}", file=sys.stderr)
        return 2
    if args.rewrite:
        return rewrite(args.work / LAST_RUN, args.out or ROOT / "docs" / "quality.md")
    presets = args.preset or list(PRESET_NAMES)
    cases = [Case(p, (width, height), args.frames) for p in presets]
    if "paper" in presets and not args.no_paper_1600 and (width, height) != PAPER_SIZE:
        cases.insert(1, Case("paper", PAPER_SIZE, args.frames))
    full = args.preset is None and args.frames == 600 and (width, height) == (1280, 720)
    out = args.out or (ROOT / "docs" / "quality.md" if full else args.work / "quality.md")
    if args.clean and args.work.exists():
        shutil.rmtree(args.work)
    args.work.mkdir(parents=True, exist_ok=True)
    methods = all_methods()
    started = provenance()
    t0 = time.perf_counter()
    results: dict[str, dict] = {}
    # the largest first, so that the pool ends together
    order = sorted(cases, key=lambda c: -(c.size[0] * c.size[1] * (2 if c.preset == "hard"
                                                                    else 1)))
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = {pool.submit(run_case, c, args.work, methods, args.reanalyse): c
                   for c in order}
        for fut in as_completed(futures):
            c = futures[fut]
            r = fut.result()
            r["ice_types"] = [t for t in r["evaluation"].get("ice_types", {})]
            from icemap.evaluate.truth import ICE_TYPES

            r["ice_types"] = [t for t in ICE_TYPES if t in r["ice_types"]]
            results[c.name] = r
            # the page so far, after every case: a long run shows its results as they come
            done = [results[k.name] for k in cases if k.name in results]
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(document(done, methods, time.perf_counter() - t0, args.jobs,
                                    pending=[k.name for k in cases if k.name not in results],
                                    started=started))
            hp = r["summary"].get("hue-peaks", {})
            print(f"quality: {c.name}: rendered {r['render_s']:.0f} s, analysed "
                  f"{r['analyse_s']:.0f} s; hue-peaks false frames "
                  f"{hp.get('false_frames_pct', float('nan')):.0f} %, found "
                  f"{hp.get('found')} / {hp.get('total')}  "
                  f"[{(time.perf_counter() - t0) / 60:.1f} min]", flush=True)
    wall = time.perf_counter() - t0
    ordered = [results[c.name] for c in cases]
    out.parent.mkdir(parents=True, exist_ok=True)
    # the hand-written readings belong to the full suite's figures only
    out.write_text(document(ordered, methods, wall, args.jobs,
                            notes=read_notes() if full else None, started=started))
    if full:
        keep_run(args.work / LAST_RUN, ordered, methods, wall, args.jobs, started)
    print(f"quality: wrote {out} in {wall / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
