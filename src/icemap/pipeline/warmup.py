"""Compiling icemap's numba kernels once, ahead of the first analysis, and knowing that it is done.

The kernels (SURF's fast-Hessian, GFTT, the colour masks and histogram, the point cover) are
compiled by numba the first time they run and cached on disk (``cache=True``): next to the
package's sources in ``__pycache__``, or under ``NUMBA_CACHE_DIR`` when it is set. Compiling
takes about 15 s of one core's time; loading the cache about 1 s. ``make install`` and
``icemap warm-up`` compile them ahead; otherwise the first ``icemap analyze`` does, says so
once, and reports the compile time apart from the analysis speed.

The kernels fall into groups that compile independently. Several processes warming up at once
(a run's workers) each take a group nobody has taken yet, under a file lock in the cache
folder, and load the others' groups from the cache when their owners are done: two workers
compile in about half the time one needs.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from icemap import __version__
from icemap.io.atomic import write_json
from icemap.methods import METHODS, hue_methods, kernel_modules, model_methods

# The modules whose kernels are cached; their sources are part of the "compiled" stamp, with
# the anomaly methods' own (each entry's ``kernels``, read from the registry).
KERNEL_MODULES = ("icemap.core.fasthessian", "icemap.core.gftt", "icemap.core.color",
                  "icemap.core.texture", "icemap.pipeline._linking_kernels")
_STAMP = "icemap-warm.json"


def sample_frame() -> np.ndarray:
    """A small synthetic BGR frame that runs every kernel: blue ice, texture, a yellow patch."""
    rng = np.random.default_rng(0)
    frame = np.empty((240, 320, 3), np.uint8)
    frame[:] = (200, 110, 30)
    frame[:120, :160] = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)  # texture
    frame[150:190, 200:240] = (20, 210, 230)  # a yellow patch
    return frame


def _surf_search_group(frame: np.ndarray) -> None:
    # SURF's search of one octave (_find_maxima and what it calls, the layer kernel included),
    # called as fast_hessian calls it, without the steps of the other SURF group
    from icemap.core import fasthessian as fh
    from icemap.core.features import to_gray

    gray = to_gray(frame)
    phased = fh._integral(gray)[None]
    sizes = fh.layer_sizes(4, 3)[0]
    dets = fh._octave_dets(phased, gray.shape, sizes[1:-1], 1)
    geo = fh._layer_geometry(int(sizes[0])) + fh._layer_geometry(int(sizes[-1]))
    mid_geo = fh._mid_geometry(tuple(int(v) for v in sizes[1:-1]))
    found = np.empty((256, fh._N_COLS), np.float64)
    fh._find_maxima(dets, fh._NO_LAYER_TILES, phased, sizes, 1, 0, gray.shape[0],
                    gray.shape[1], np.float32(400.0), geo, mid_geo, found, 0)


def _surf_tiles_group(frame: np.ndarray) -> None:
    # the rest of SURF: grey ranges, quiet tiles, the phase split of the next octave
    from icemap.core import fasthessian as fh
    from icemap.core.features import to_gray

    gray = to_gray(frame)
    blocks = fh._block_ranges(gray)
    fh._quiet_tiles(*blocks, gray.shape[0], gray.shape[1], 1, 15, np.float32(400.0))
    fh._halved_phases(fh._integral(gray)[None])


def _gftt_group(frame: np.ndarray) -> None:
    from icemap.core.gftt import good_features
    from icemap.core.features import to_gray

    gray = to_gray(frame)
    mask = np.ones(gray.shape, np.uint8)
    for m in (None, mask):
        good_features(gray, max_corners=2000, quality_level=0.01, min_distance=1.0, mask=m)


def _colour_group(frame: np.ndarray) -> None:
    from icemap.core.color import hue_anomalies
    from icemap.core.texture import cover_mask

    for method in hue_methods():
        hue_anomalies(frame, method=method)
    cover_mask(np.array([[10.0, 10.0]], np.float32), frame.shape[:2], 5)


def _method_group(name: str):
    """The warm-up group of a method that declares its own (its entry's ``warm_up``)."""
    def run(frame: np.ndarray) -> None:
        METHODS[name].warm_up_function(frame, full=True)
    return run


def _whole_frame(frame: np.ndarray) -> None:
    # Everything a chunk runs, with and without a mask. A method with a run model is handed the
    # run's model in a chunk; its own warm-up (full=False) loads what scoring needs cheaply.
    from icemap.config import AnalysisConfig
    from icemap.core.frame import analyze_frame
    from icemap.methods import default_methods

    with_model = model_methods(default_methods())
    config = AnalysisConfig().with_values(
        pipeline__methods=tuple(m for m in default_methods() if m not in with_model))
    for mask in (None, np.ones(frame.shape[:2], np.uint8)):
        analyze_frame(frame, mask=mask, config=config)
    for name in with_model:
        if METHODS[name].warm_up:
            METHODS[name].warm_up_function(frame, full=False)


def _linking_group(frame: np.ndarray) -> None:
    # the joins of linking detections into anomalies (run once per run, after the chunks)
    from icemap.pipeline._linking_kernels import join_latest_sightings, join_pairs, roots

    one = np.zeros(1, np.int64)
    join_pairs(np.arange(1), np.ones(1, np.int64), np.arange(1), np.zeros(1, np.int64), one,
               one, one, one + 1, one, np.zeros((1, 4), np.int64))
    join_latest_sightings(np.arange(1), np.ones(1, np.int64), np.arange(1),
                          np.zeros(1, np.int64), one, np.zeros(1), np.zeros(1), np.zeros(1),
                          10.0, one, one, one + 1, one, np.zeros((1, 4), np.int64))
    roots(np.arange(1))


# Kernels that compile independently, the largest first (seconds of one core to compile, on
# the 2-core benchmark machine: SURF's search 7, GFTT 3, SURF's tiles 1.6, colour 0.8): two
# processes warming up at once take the first and the others.
_CORE_GROUPS = {"surf-search": _surf_search_group, "gftt": _gftt_group,
                "surf-tiles": _surf_tiles_group, "colour": _colour_group,
                "linking": _linking_group}


def groups() -> dict:
    """Every warm-up group by name: the core's and the linking's, then each method's own (its
    entry's ``warm_up``), as the registry holds them now."""
    return {**_CORE_GROUPS,
            **{m.name: _method_group(m.name) for m in METHODS.values() if m.warm_up}}


def cache_dir() -> Path:
    """The folder where numba caches icemap's kernels (created when the first is saved)."""
    from icemap.core import fasthessian

    return Path(fasthessian._find_maxima._cache._cache_path)


def _stamp() -> dict:
    """What the cache was compiled for: versions, this CPU, and the kernels' sources."""
    import importlib.util

    import numba
    from numba.core import config

    digest = hashlib.sha256()
    for name in KERNEL_MODULES + kernel_modules():
        spec = importlib.util.find_spec(name)
        if spec.submodule_search_locations:  # a package: every module of it
            for folder in spec.submodule_search_locations:
                for path in sorted(Path(folder).glob("*.py")):
                    digest.update(path.read_bytes())
        else:
            digest.update(Path(spec.origin).read_bytes())
    cpu = config.CPU_NAME or _host_cpu()
    return {"icemap": __version__, "numba": numba.__version__,
            "python": sys.version.split()[0], "cpu": cpu, "sources": digest.hexdigest()}


def _host_cpu() -> str:
    import llvmlite.binding as llvm

    return f"{llvm.get_host_cpu_name()} {llvm.get_host_cpu_features().flatten()}"


def is_warm() -> bool:
    """Whether the kernels of this icemap were compiled into the cache on this machine."""
    try:
        stamp = json.loads((cache_dir() / _STAMP).read_text())
    except (OSError, ValueError):
        return False
    return stamp == _stamp()


@contextlib.contextmanager
def _group_lock(folder: Path, group: str, *, blocking: bool):
    """An exclusive lock on the group's lock file; yields whether it was taken (always True
    where there are no such locks: Windows, where each process compiles what it needs)."""
    try:
        import fcntl
    except ImportError:
        yield True
        return
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / f"icemap-warm-{group}.lock", "a") as handle:
        flags = fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB)
        try:
            fcntl.flock(handle, flags)
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def warm_up() -> bool:
    """Compile the kernels into the cache, or load them from it; return whether it compiled.

    Safe to run in several processes at once (see the module text); the last step writes the
    stamp that :func:`is_warm` checks. Either way it ends by analysing a small frame, with and
    without a mask, so everything a chunk needs is loaded.
    """
    frame = sample_frame()
    if is_warm():
        _whole_frame(frame)
        return False
    folder = cache_dir()
    pending = []
    for name, run in groups().items():
        with _group_lock(folder, name, blocking=False) as mine:
            if mine:
                run(frame)
            else:
                pending.append((name, run))
    for name, run in pending:  # wait for whoever compiles it, then load it from the cache
        with _group_lock(folder, name, blocking=True):
            run(frame)
    _whole_frame(frame)
    _write_stamp(folder)
    return True


def _write_stamp(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / _STAMP, _stamp(), indent=1)


def timed_warm_up() -> tuple[bool, float]:
    """:func:`warm_up` and the seconds it took."""
    t = time.perf_counter()
    compiled = warm_up()
    return compiled, time.perf_counter() - t
