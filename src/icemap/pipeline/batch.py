"""Several inputs in one run: one output sub-folder each, one pool or Dask cluster for them all.

Inputs come from the command line or from a manifest CSV that gives each input its own
navigation, mask and time offset (docs/scaling.md). Every input is opened and checked before any
is started, then the chunks of all inputs run through a single engine call.
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from icemap.config import AnalysisConfig
from icemap.errors import InputError, OutputError
from icemap.pipeline.plan import check_dive_name
from icemap.pipeline.run import (AnalyzeOptions, Progress, analyze_mission, finish_mission,
                                 open_mission, plan_mission, run_missions)

logger = logging.getLogger(__name__)

MANIFEST_COLUMNS = ("input", "nav", "mask", "nav_offset", "dive")


@dataclass(frozen=True)
class BatchInput:
    """One input of a batch; ``None`` fields fall back to the command line's options.

    ``dive``: the name of the dive the input is a segment file of; rows of one dive become one
    input whose ``segments`` are their files in order (:func:`dives`).
    """

    source: Path
    nav: Path | None = None
    mask: Path | None = None
    nav_offset_s: float | None = None
    dive: str | None = None
    segments: tuple[Path, ...] = ()


def read_manifest(path: str | Path) -> list[BatchInput]:
    """The inputs listed in a manifest CSV with columns ``input,nav,mask,nav_offset,dive``.

    Only ``input`` is required; empty cells mean "as on the command line". Relative paths are
    relative to the manifest's folder. Every listed file must exist. Rows with the same
    ``dive`` are the segment files of one dive, in the order listed.

    Examples
    --------
    >>> # manifest.csv:  input,nav,mask,nav_offset
    >>> #                dive1.mp4,nav1.csv,vehicle.png,0
    >>> #                dive2.mp4,nav2.csv,,-1.5
    >>> read_manifest("manifest.csv")[1].nav_offset_s  # doctest: +SKIP
    -1.5
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"manifest {path} does not exist: give a CSV with columns "
                         f"{','.join(MANIFEST_COLUMNS)}")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"manifest {path} cannot be read ({exc}): save it as UTF-8 CSV") from None
    reader = csv.DictReader(text.splitlines())
    header = [(name or "").strip() for name in (reader.fieldnames or [])]
    if not any(header):
        raise InputError(f"manifest {path} is empty: write the header "
                         f"{','.join(MANIFEST_COLUMNS)} and one row per input")
    unknown = [name for name in header if name not in MANIFEST_COLUMNS]
    if "input" not in header or unknown:
        what = (f"unknown column {unknown[0]!r}" if unknown else "no 'input' column")
        raise InputError(f"manifest {path} has {what}: its columns are "
                         f"{', '.join(MANIFEST_COLUMNS)} (only input is required)")
    reader.fieldnames = header
    base = path.parent
    items = []
    for row in reader:
        where = f"manifest {path} line {reader.line_num}"
        cells = {k: (v or "").strip() for k, v in row.items() if k is not None}
        if not any(cells.values()):
            continue
        if not cells.get("input"):
            raise InputError(f"{where}: the input cell is empty")
        items.append(BatchInput(source=_existing(base, cells["input"], "input", where),
                                nav=_existing(base, cells.get("nav"), "nav", where),
                                mask=_existing(base, cells.get("mask"), "mask", where),
                                nav_offset_s=_seconds(cells.get("nav_offset"), where),
                                dive=_dive_name(cells.get("dive"), where)))
    if not items:
        raise InputError(f"manifest {path} lists no input: add one row per video or folder")
    return items


def _existing(base: Path, cell: str | None, column: str, where: str) -> Path | None:
    if not cell:
        return None
    path = base / Path(cell).expanduser()
    if not path.exists():
        raise InputError(f"{where}: {column} {path} does not exist (relative paths are relative "
                         f"to the manifest's folder)")
    return path


def _dive_name(cell: str | None, where: str) -> str | None:
    if not cell:
        return None
    try:
        check_dive_name(cell)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    return cell


def dives(inputs: Sequence[BatchInput]) -> list[BatchInput]:
    """The inputs with the rows of each dive (the same ``dive``) as one input: its first row,
    with every row's file in ``segments`` in order. A later row of a dive may leave ``nav``,
    ``mask`` and ``nav_offset`` empty or repeat the first row's."""
    out: list[BatchInput] = []
    at: dict[str, int] = {}
    for item in inputs:
        if item.dive is None:
            out.append(item)
            continue
        if item.dive not in at:
            at[item.dive] = len(out)
            out.append(dataclasses.replace(item, segments=(item.source,)))
            continue
        first = out[at[item.dive]]
        for name in ("nav", "mask", "nav_offset_s"):
            value = getattr(item, name)
            if value is not None and value != getattr(first, name):
                raise InputError(f"dive {item.dive}: {item.source.name} gives another {name} "
                                 f"({value}) than its first segment ({getattr(first, name)}): "
                                 f"give it on the dive's first row only")
        out[at[item.dive]] = dataclasses.replace(first, segments=first.segments + (item.source,))
    return out


def _seconds(cell: str | None, where: str) -> float | None:
    if not cell:
        return None
    try:
        return float(cell)
    except ValueError:
        raise InputError(f"{where}: nav_offset {cell!r} is not a number of seconds") from None


def output_names(sources: Sequence[str | Path]) -> list[str]:
    """One sub-folder name per input: its file stem (folder name), made unique in order.

    >>> output_names(["a/dive.mp4", "b/dive.mp4", "stills/", "Dive.MOV"])
    ['dive', 'dive-2', 'stills', 'Dive-3']
    """
    names: list[str] = []
    taken: set[str] = set()  # lower case: macOS and Windows file systems ignore case
    for source in sources:
        path = Path(source)
        stem = (path.name if path.is_dir() or not path.suffix else path.stem) or \
            path.resolve().name or "input"
        name, n = stem, 1
        while name.lower() in taken:
            n += 1
            name = f"{stem}-{n}"
        taken.add(name.lower())
        names.append(name)
    return names


def analyze_batch(inputs: Sequence[BatchInput], out: str | Path, *,
                  config: AnalysisConfig = AnalysisConfig(),
                  options: AnalyzeOptions | None = None,
                  progress: Progress | None = None,
                  on_finished: Callable[[Path, dict[str, Any]], None] | None = None,
                  pool=None) -> list[dict[str, Any]]:
    """Analyse every input into ``out/<name>`` (see :func:`output_names`), sharing the engine.

    ``options`` apply to every input (``resume``/``overwrite`` per sub-folder); an input's own
    ``nav``, ``mask`` and ``nav_offset_s`` replace them. ``on_finished(folder, run_info)`` is
    called as each input's outputs are written; ``pool`` is a local pool started earlier (see
    :func:`~icemap.pipeline.run.analyze_mission`). Returns the ``run.json`` contents in input
    order; raises :class:`~icemap.pipeline.run.Interrupted` when stopped early.
    """
    opts = options or AnalyzeOptions()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"output {out} is a file: give a folder for -o")
    if not inputs:
        raise InputError("a batch needs at least one input")
    t0 = time.perf_counter()
    inputs = dives(inputs)
    # a dive's folder is named after the dive (a name, not a path: no suffix taken off)
    names = output_names([Path(f"{i.dive}.dive") if i.dive else i.source for i in inputs])
    plans = [open_mission(list(item.segments) if item.dive else item.source, out / name,
                          config=config, options=_options_for(item, opts))
             for item, name in zip(inputs, names)]
    for plan in plans:
        plan_mission(plan, progress=progress)
    run_missions(plans, opts, progress or Progress(), pool=pool)
    # One engine ran every input: each is charged a share of the time by its number of frames,
    # so frames_per_s in every run.json is the batch's throughput.
    elapsed = time.perf_counter() - t0
    total = sum(plan.selected for plan in plans)
    infos = []
    for plan in plans:
        info = finish_mission(plan, t0=t0, t_analysis=elapsed * plan.selected / total)
        logger.info("%s: %d frames analysed, results in %s", plan.source_path.name,
                    info["frames"]["analysed"], plan.out)
        if on_finished is not None:
            on_finished(plan.out, info)
        infos.append(info)
    return infos


def _options_for(item: BatchInput, opts: AnalyzeOptions) -> AnalyzeOptions:
    changes: dict[str, Any] = {}
    if item.nav is not None:
        changes["nav"] = item.nav
    if item.mask is not None:
        changes["mask"] = item.mask
    if item.nav_offset_s is not None:
        changes["nav_offset_s"] = item.nav_offset_s
    if item.dive is not None:
        changes["dive"] = item.dive
    return dataclasses.replace(opts, **changes)


def analyze_inputs(inputs: Sequence[str | Path], out: str | Path, *,
                   manifest: str | Path | None = None,
                   config: AnalysisConfig = AnalysisConfig(),
                   options: AnalyzeOptions | None = None,
                   progress: Progress | None = None,
                   on_finished: Callable[[Path, dict[str, Any]], None] | None = None
                   ) -> list[dict[str, Any]]:
    """What ``icemap analyze`` does: one input into ``out``, several inputs (or the rows of a
    ``manifest``) into one sub-folder of ``out`` each (:func:`analyze_batch`); with
    ``options.dive``, the inputs are the segment files of that dive, in order, into ``out``.

    The local engine's worker processes start first, so that they load what a chunk needs
    while the inputs are opened and checked; on the first run after installing they compile
    the kernels first, announced through ``progress.stage`` and timed apart from the analysis
    (``compile_s``). Returns the ``run.json`` contents.
    """
    opts = options or AnalyzeOptions()
    progress = progress or Progress()
    with _early_pool(opts) as pool:
        opts = dataclasses.replace(opts, compile_s=_first_run(pool, opts, progress))
        if manifest is not None and opts.dive is not None:
            raise InputError("--dive names the dive of the INPUT files; a manifest names its "
                             "dives in its dive column: give one or the other")
        if manifest is None and (len(inputs) == 1 or opts.dive is not None):
            source = list(inputs) if opts.dive is not None else inputs[0]
            info = analyze_mission(source, out, config=config, options=opts,
                                   progress=progress, pool=pool)
            if on_finished is not None:
                on_finished(Path(out), info)
            return [info]
        items = (read_manifest(manifest) if manifest is not None
                 else [BatchInput(source=Path(p)) for p in inputs])
        return analyze_batch(items, out, config=config, options=opts, progress=progress,
                             on_finished=on_finished, pool=pool)


def _early_pool(opts: AnalyzeOptions):
    """The local engine's worker processes, started now (a no-op context for other engines or
    one worker)."""
    from contextlib import nullcontext

    if opts.engine != "local" or opts.workers < 2:
        return nullcontext()
    from icemap.pipeline.local_engine import LocalPool

    return LocalPool(opts.workers)


def _first_run(pool, opts: AnalyzeOptions, progress: Progress) -> float | None:
    """On the first run after installing, compile the kernels now (the local workers compile
    them in parallel as they start) and return the seconds it took; None when they are already
    compiled, or the engine is not local (Dask workers compile their own)."""
    if opts.engine != "local":
        return None
    from icemap.pipeline.warmup import is_warm, timed_warm_up

    if is_warm():
        return None
    progress.stage("icemap: first run after installing: compiling the analysis kernels once "
                   "(about 15 s of one core; `icemap warm-up` does this ahead) ...")
    seconds = timed_warm_up()[1] if pool is None else pool.wait_ready()
    progress.stage(f"icemap: compiled in {seconds:.1f} s")
    return seconds
