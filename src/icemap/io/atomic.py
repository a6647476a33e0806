"""Files written whole or not at all: a temporary file beside the target, renamed over it.

Every file icemap writes for a reader to find later (chunk tables and markers, the output
tables, run.json, the report, the simulator's files) goes through :func:`atomic_path`, so an
interrupted run never leaves a half-written file under the final name. The temporary name is
``.STEM.PID.tmp.SUFFIX`` in the same folder (the rename must not cross file systems; the process id
keeps two writers of the same file, e.g. a Dask task and its recomputation, apart; the
suffix stays last, so writers that choose a format by it, OpenCV's and GDAL's, still can).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = ["atomic_path", "write_bytes", "write_json", "write_text"]


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path``, on error it is removed.

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> with atomic_path(folder / "table.csv") as tmp:
    ...     _ = tmp.write_text("a,b\\n1,2\\n")
    >>> sorted(p.name for p in folder.iterdir())
    ['table.csv']
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str, *, newline: str | None = None) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (``newline`` as for :func:`open`)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8", newline=newline)


def write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_json(path: str | Path, data: Any, *, indent: int = 2, newline: bool = False) -> None:
    """Write ``data`` as JSON to ``path`` atomically (non-JSON values as their ``str``)."""
    write_text(path, json.dumps(data, indent=indent, default=str) + ("\n" if newline else ""))
