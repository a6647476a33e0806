"""The Dask engine: chunks become tasks on a ``dask.distributed`` cluster (docs/scaling.md).

Dask is imported only inside :func:`run_dask`, so icemap works without it. Workers open the
source themselves and write the chunk files, so every worker must see the input and the output
folder at the same absolute paths; a task whose worker dies is recomputed elsewhere by the
scheduler and writes the same files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import importlib
import logging
import os
import pickle
import signal
import threading
import uuid
from collections.abc import Sequence
from typing import Any

from icemap.errors import IcemapError, InputError
from icemap.io.atomic import write_bytes
from icemap.pipeline.chunks import ChunkTask, run_chunk, tune_allocator
from icemap.pipeline.engines import OnDone, OnFrames

logger = logging.getLogger(__name__)

# A task may lose this many workers before the scheduler gives up on it (KilledWorker): dask's
# default, set on our LocalCluster so that the error message below states it truly.
ALLOWED_FAILURES = 3
CONNECT_TIMEOUT = "20s"
INDEX_FILE = "dask-index.pickle"  # in OUT/.icemap: the source index the workers read

# One thread per library in the LocalCluster's worker processes, as in the local engine.
_WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
               "MKL_NUM_THREADS": "1"}

_ERROR = "icemap_error"  # key of the summary a task returns instead of raising an IcemapError


class DaskEngine:
    """A ``dask.distributed`` cluster: the one at ``scheduler``, or a new ``LocalCluster``."""

    def __init__(self, workers: int = 1, scheduler: str | None = None):
        self.workers, self.scheduler = workers, scheduler

    @classmethod
    def from_options(cls, options: Any, *, pool: Any = None) -> DaskEngine:
        return cls(options.workers, options.scheduler)

    def run(self, tasks: Sequence[ChunkTask], on_done: OnDone, on_frames: OnFrames) -> None:
        run_dask(tasks, on_done, on_frames, scheduler=self.scheduler, workers=self.workers)


def run_dask(tasks: Sequence[ChunkTask], on_done: OnDone, on_frames: OnFrames, *,
             scheduler: str | None = None, workers: int = 1) -> None:
    """Run ``tasks`` on the Dask cluster at ``scheduler``, or on a new ``LocalCluster``.

    Parameters
    ----------
    tasks : sequence of ChunkTask
        Chunks to analyse; each one writes its own files under its ``work_dir``.
    on_done, on_frames : callable
        Called in this process with each finished chunk's summary, and with its frame count.
    scheduler : str, optional
        Address of a running scheduler (``tcp://HOST:8786``). Without one, a ``LocalCluster`` of
        ``workers`` processes with one thread each runs here and is closed at the end.
    workers : int
        Size of the ``LocalCluster``; ignored with ``scheduler`` (the cluster decides).
    """
    if not tasks:
        return
    try:
        import dask
        from distributed import Client, LocalCluster, as_completed
        from distributed.scheduler import KilledWorker
    except ImportError:
        raise InputError("the dask engine needs dask.distributed: install it with "
                         "pip install 'dask[distributed]', or use the local engine") from None

    cluster = client = None
    futures: list = []
    settings = {"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}
    with dask.config.set(settings), _quiet_distributed():
        try:
            if scheduler is None:
                # No dashboard, and its HTTP server on a free port of localhost (a fixed
                # port would collide with, and warn about, any other cluster on this machine).
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                       scheduler_kwargs={"dashboard": False},
                                       env=dict(_WORKER_ENV))
                client = Client(cluster)
                # Ctrl-C reaches the whole process group: this process stops the run and closes
                # the cluster; its workers should not each print a KeyboardInterrupt.
                client.register_worker_callbacks(setup=_ignore_sigint)
            else:
                logger.info("--workers is ignored with --scheduler: the cluster has its own")
                client = _connect(Client, scheduler)
            tasks = [_absolute(task) for task in tasks]
            _check_paths(client, tasks)
            futures = _submit(client, tasks)
            _collect(futures, tasks, on_done, on_frames, as_completed, KilledWorker)
        except BaseException:
            if futures:  # Ctrl-C or an error: stop the cluster working for this run
                client.cancel(futures)
            raise
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()


def _collect(futures, tasks, on_done, on_frames, as_completed, killed_worker) -> None:
    """Report chunks as they finish, in any order; raise the first chunk's error."""
    by_key = {f.key: task for f, task in zip(futures, tasks)}
    for future in as_completed(futures):
        try:
            summary = future.result()
        except killed_worker:
            task = by_key[future.key]
            raise IcemapError(
                f"chunk {task.chunk.id} of {task.source} (frames {task.chunk.start}.."
                f"{task.chunk.stop - 1}) was on {ALLOWED_FAILURES + 1} Dask workers that all "
                f"died: look for memory errors in the worker logs") from None
        # forget the result on the cluster: a worker lost later must not recompute it
        future.release()
        if _ERROR in summary:
            raise _rebuild(*summary[_ERROR])
        on_done(summary)
        on_frames(summary["frames"])


@contextlib.contextmanager
def _quiet_distributed():
    """Dask's own log at WARNING (lost workers, recomputed tasks) unless -vv asks for more;
    its INFO lines (every connection opened and closed) would bury the progress bar."""
    log = logging.getLogger("distributed")
    before = log.level
    root = logging.getLogger().getEffectiveLevel()
    log.setLevel(logging.INFO if root <= logging.DEBUG else max(root, logging.WARNING))
    try:
        yield
    finally:
        log.setLevel(before)


def _connect(client_class, address: str):
    try:
        return client_class(address, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"cannot reach the Dask scheduler at {address} ({reason}): check the "
                         f"address and that the scheduler is running") from None


def _absolute(task: ChunkTask) -> ChunkTask:
    """The task with absolute paths, so that workers in another directory find the files."""
    return dataclasses.replace(
        task, source=os.path.abspath(task.source),
        mask=None if task.mask is None else os.path.abspath(task.mask),
        model=None if task.model is None else os.path.abspath(task.model),
        work_dir=os.path.abspath(task.work_dir))


def _absolute_index(index):
    """A source index whose paths are absolute, to match :func:`_absolute`'s source path."""
    moved = {}
    if isinstance(getattr(index, "path", None), str):
        moved["path"] = os.path.abspath(index.path)
    if isinstance(getattr(index, "files", None), tuple):
        moved["files"] = tuple(os.path.abspath(f) for f in index.files)
    if moved and dataclasses.is_dataclass(index):
        return dataclasses.replace(index, **moved)
    return index


def _submit(client, tasks: Sequence[ChunkTask]) -> list:
    """One future per chunk, each independent of the others.

    A source's index (every frame's timestamp: megabytes for a long dive) is written once to
    the output folder, which every worker sees, rather than sent inside each of thousands of
    tasks, or as data that workers would fetch from one another (and lose with a worker).
    """
    run = uuid.uuid4().hex[:12]
    index_files: dict[str, str] = {}
    futures = []
    for i, task in enumerate(tasks):
        if task.work_dir not in index_files:
            index_files[task.work_dir] = _write_index(task)
        futures.append(client.submit(_run_task, dataclasses.replace(task, index=None),
                                     index_files[task.work_dir], pure=False,
                                     key=f"icemap-chunk-{run}-{i:06d}"))
    return futures


def _write_index(task: ChunkTask) -> str:
    path = os.path.join(os.path.dirname(task.work_dir), INDEX_FILE)
    write_bytes(path, pickle.dumps(_absolute_index(task.index), protocol=pickle.HIGHEST_PROTOCOL))
    return path


@functools.lru_cache(maxsize=8)
def _read_index(path: str, mtime_ns: int, size: int):
    # keyed by mtime and size too: workers of a long-lived cluster outlive a run
    with open(path, "rb") as f:
        return pickle.load(f)


def _run_task(task: ChunkTask, index_file: str) -> dict[str, Any]:
    """On a worker: set the process up once (one OpenCV thread, allocator), run the chunk."""
    _set_up_worker()
    try:
        st = os.stat(index_file)
        index = _read_index(index_file, st.st_mtime_ns, st.st_size)
        return run_chunk(dataclasses.replace(task, index=index))
    except IcemapError as exc:
        # Dask ships exceptions with tblib, which cannot rebuild icemap's errors (they derive
        # from two builtins, e.g. ValueError and OSError): send class and message instead.
        return {_ERROR: (type(exc).__module__, type(exc).__qualname__, str(exc))}


@functools.cache
def _set_up_worker() -> None:
    """Once per worker process (init_worker's signal handling is for pool processes; a Dask
    worker keeps its own)."""
    import cv2

    cv2.setNumThreads(1)
    tune_allocator()


def _rebuild(module: str, name: str, message: str) -> IcemapError:
    """The error a task returned, as its own class where that is an icemap error."""
    cls = getattr(importlib.import_module(module), name, None)
    if isinstance(cls, type) and issubclass(cls, IcemapError):
        try:
            return cls(message)
        except TypeError:
            pass
    return IcemapError(message)


def _ignore_sigint() -> None:
    """On a LocalCluster's worker (whose event loop runs in the main thread)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _can_see(paths: list[str], writable: list[str]) -> list[str]:
    """On a worker: the paths it cannot see (or cannot write, for the output folders)."""
    missing = [p for p in [*paths, *writable] if not os.path.exists(p)]
    return missing + [p for p in writable if os.path.isdir(p) and not os.access(p, os.W_OK)]


def _check_paths(client, tasks: Sequence[ChunkTask]) -> None:
    """Fail early, in one line, when a worker does not share the file system."""
    inputs = sorted({t.source for t in tasks} | {t.mask for t in tasks if t.mask is not None}
                    | {t.model for t in tasks if t.model is not None})
    outputs = sorted({t.work_dir for t in tasks})
    for worker, missing in sorted(client.run(_can_see, inputs, outputs).items()):
        if missing:
            raise InputError(f"Dask worker {worker} cannot see or write {missing[0]}: every "
                             f"worker must see the input and the output folder at the same "
                             f"path (docs/scaling.md)")
