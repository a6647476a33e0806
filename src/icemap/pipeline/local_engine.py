"""The local engine: chunk tasks in a pool of this machine's processes, or in this process when
there is one worker."""

from __future__ import annotations

import logging
import multiprocessing
import os
import queue as queue_module
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from icemap.pipeline.chunks import ChunkTask, init_worker, run_chunk, tune_allocator
from icemap.pipeline.engines import OnDone, OnFrames

__all__ = ["LocalEngine", "LocalPool", "one_thread_each", "run_local", "run_serial"]

logger = logging.getLogger(__name__)

# Libraries that would start a thread per core in every worker process.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                "NUMBA_NUM_THREADS")


@contextmanager
def one_thread_each() -> Iterator[None]:
    """Within: processes started get one OpenCV/numba/BLAS thread each (the environment
    variables they inherit); the parent's environment is restored after."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class LocalEngine:
    """Processes of this machine: a :class:`LocalPool`, or this process for one worker."""

    def __init__(self, workers: int, pool: LocalPool | None = None):
        self.workers, self.pool = workers, pool

    @classmethod
    def from_options(cls, options: Any, *, pool: LocalPool | None = None) -> LocalEngine:
        return cls(options.workers, pool=pool)

    def run(self, tasks: Sequence[ChunkTask], on_done: OnDone, on_frames: OnFrames) -> None:
        run_local(tasks, on_done, on_frames, workers=self.workers, pool=self.pool)


def run_serial(tasks: Sequence[ChunkTask], on_done: OnDone, on_frames: OnFrames) -> None:
    """One worker: analyse the chunks here, in order (no process start-up cost)."""
    tune_allocator()
    for task in tasks:
        on_done(run_chunk(task, on_frames))


# Set in a pool's worker process by its initializer: the pool's queue of progress ticks (a
# queue cannot travel with a task, so each worker is given it as it starts). The local
# engine's only process state; chunks themselves take their progress callback as an argument.
_pool_ticks = None


def _init_pool_worker(ticks, parent: int) -> None:
    global _pool_ticks
    _pool_ticks = ticks
    _end_with_parent(parent)
    init_worker()


def _end_with_parent(parent: int, poll_s: float = 0.5) -> None:
    """End this worker soon after ``parent``, the process that started it, is gone. A parent
    that stops normally (or on Ctrl-C) closes its pool; one killed outright (SIGTERM/SIGKILL, a
    crash) cannot, and its workers would go on analysing chunks nobody collects. A daemon thread
    notices the parent's end by this process being handed to another parent. The parent's pid
    comes from the parent itself: one killed while this worker was still starting has already
    handed it on, and ``os.getppid()`` here would name the new parent."""
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="icemap-parent-watch", daemon=True).start()


def _pool_chunk(task: ChunkTask) -> dict[str, Any]:
    """In a pool worker: one chunk, its progress ticks sent to the pool's queue."""
    return run_chunk(task, None if _pool_ticks is None else _pool_ticks.put)


class LocalPool:
    """``workers`` spawned processes with one OpenCV/numba/BLAS thread each, started now.

    Each worker imports and loads what a chunk needs as it starts (``init_worker``, about 1 s),
    so a pool started before the caller reads its inputs is ready when the first chunk comes.
    ``close`` is idempotent; :func:`run_local` closes the pool it was given when it is done.
    """

    def __init__(self, workers: int):
        self.workers = workers
        with one_thread_each():  # inherited by the processes
            ctx = multiprocessing.get_context("spawn")
            # handed to each worker when it starts (a plain queue cannot travel with a task)
            self.ticks = ctx.Queue()
            self.executor = ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                                initializer=_init_pool_worker,
                                                initargs=(self.ticks, os.getpid()))
            self.started = time.perf_counter()
            # each submit starts one more process; each runs once its process is set up
            self._ready = [self.executor.submit(os.getpid) for _ in range(workers)]
        self.closed = False

    def wait_ready(self) -> float:
        """Wait until a worker is set up; return the seconds since the pool started. A worker
        is set up once every kernel is compiled or loaded (:func:`icemap.pipeline.warmup.warm_up`)."""
        wait(self._ready, return_when=FIRST_COMPLETED)
        return time.perf_counter() - self.started

    def close(self, *, kill: bool = False) -> None:
        """Let the workers exit (they finish nothing more), or with ``kill`` end them now."""
        if self.closed:
            return
        self.closed = True
        procs = list((getattr(self.executor, "_processes", None) or {}).values())
        self.executor.shutdown(wait=False, cancel_futures=True)
        if kill:
            for proc in procs:
                proc.terminate()
        self.ticks.close()

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(kill=exc_type is not None)


def run_local(tasks: Sequence[ChunkTask], on_done: OnDone, on_frames: OnFrames, *,
              workers: int, pool: LocalPool | None = None) -> None:
    """Run the tasks on ``pool`` (a :class:`LocalPool`, closed afterwards), or on a new pool of
    ``workers`` processes; in this process when there is one worker or one task and no pool."""
    if pool is None:
        if workers <= 1 or len(tasks) <= 1:
            return run_serial(tasks, on_done, on_frames)
        pool = LocalPool(workers)
    executor = pool.executor
    try:
        # Keep only a few chunks in flight so memory stays bounded on very long videos.
        pending = iter(tasks)
        running = set()
        for task in pending:
            running.add(executor.submit(_pool_chunk, task))
            if len(running) >= 2 * pool.workers:
                break
        while running:
            done, running = wait(running, timeout=0.2, return_when=FIRST_COMPLETED)
            _drain(pool.ticks, on_frames)
            for future in done:
                on_done(future.result())
                task = next(pending, None)
                if task is not None:
                    running.add(executor.submit(_pool_chunk, task))
        _drain(pool.ticks, on_frames)
    except BaseException:
        pool.close(kill=True)
        raise
    # Every chunk is on disk: the workers can exit while the caller merges them.
    pool.close()


def _drain(ticks, on_frames: OnFrames) -> None:
    while True:
        try:
            on_frames(ticks.get_nowait())
        except queue_module.Empty:
            return
        except (EOFError, OSError, BrokenPipeError):
            return

