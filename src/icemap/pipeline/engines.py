"""Execution engines: run chunk tasks in this process, in a local process pool, or on Dask.

Every engine is an :class:`Engine`: ``run(tasks, on_done, on_frames)`` calls
``on_done(summary)`` once per finished chunk and ``on_frames(n)`` as frames finish (where it can
see them); results are the chunk files on disk, so engines are interchangeable and give
identical tables. :data:`ENGINES` names them (``--engine``); adding one is a module with a class
that has ``from_options`` and ``run`` (:mod:`~icemap.pipeline.local_engine`,
:mod:`~icemap.pipeline.dask_engine`), plus one entry there. This module imports neither.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol

from icemap.errors import InputError

if TYPE_CHECKING:
    from icemap.pipeline.chunks import ChunkTask

__all__ = ["ENGINES", "Engine", "OnDone", "OnFrames", "get_engine"]

OnDone = Callable[[dict[str, Any]], None]
OnFrames = Callable[[int], None]


class Engine(Protocol):
    """What runs a list of chunk tasks (see the module's docstring)."""

    @classmethod
    def from_options(cls, options: Any, *, pool: Any = None) -> Engine:
        """The engine for an ``AnalyzeOptions`` (``workers``, ``scheduler``); ``pool``: a
        :class:`~icemap.pipeline.local_engine.LocalPool` started earlier, for the engines
        that use one."""

    def run(self, tasks: Sequence[ChunkTask], on_done: OnDone, on_frames: OnFrames) -> None:
        """Run every task; return when all are done, or raise the first error."""


# name -> "module:class"; a module is imported only when its engine is used.
ENGINES = {
    "local": "icemap.pipeline.local_engine:LocalEngine",
    "dask": "icemap.pipeline.dask_engine:DaskEngine",
}


def get_engine(name: str) -> type[Engine]:
    """The engine class called ``name``; the error names the valid ones."""
    if name not in ENGINES:
        raise InputError(f"engine {name!r} is unknown: choose one of {', '.join(ENGINES)}")
    module, _, attr = ENGINES[name].partition(":")
    return getattr(importlib.import_module(module), attr)
