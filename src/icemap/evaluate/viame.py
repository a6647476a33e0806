"""The rows of a VIAME CSV (DIVE's format), read once for every reader of a truth in icemap.

``icemap evaluate --truth`` reads a VIAME CSV both as the annotations of a real dive
(:mod:`icemap.evaluate.annotations`) and as a truth of tracks (:mod:`icemap.evaluate.truth`);
both take their rows from :func:`viame_rows`, so a file is read by one rule.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import NamedTuple

import pandas as pd

from icemap.errors import InputError

#: What VIAME's first columns hold, for the messages.
COLUMNS = ("track id", "video or image", "frame", "TL-x", "TL-y", "BR-x", "BR-y", "confidence",
           "length")


class ViameRow(NamedTuple):
    """One box of a VIAME CSV: corners ordered (``x0 <= x1``, ``y0 <= y1``), as in the file."""

    lineno: int
    track: int
    image: str | None
    frame: float  # NaN when the file names images and gives no frame number
    x0: float
    y0: float
    x1: float
    y1: float
    label: str    # the first class column ("" when there is none)


def viame_rows(path: str | Path, *, min_columns: int = 7, need_frame: bool = False
               ) -> list[ViameRow]:
    """The box rows of the VIAME CSV at ``path`` (comment lines and blank lines skipped).

    Parameters
    ----------
    min_columns : int
        Columns a row must have (7: up to the box; 9: with confidence and length).
    need_frame : bool
        A row's frame must be a number (a truth of tracks is matched by frame).

    Raises
    ------
    InputError
        A row is too short, a number is not one, or the file has no rows.
    UnicodeDecodeError
        The file is not text (the caller says what else it could have been).
    """
    path = Path(path)
    rows = []
    with open(path, newline="", encoding="utf-8-sig") as fh:
        for lineno, rec in enumerate(csv.reader(fh), 1):
            if not rec or not rec[0].strip() or rec[0].lstrip().startswith("#"):
                continue
            if len(rec) < min_columns:
                raise InputError(f"{path} line {lineno}: a VIAME row has at least {min_columns} "
                                 f"columns ({', '.join(COLUMNS[:min_columns])}), got {len(rec)}")
            try:
                track = int(float(rec[0]))
                tlx, tly, brx, bry = (float(v) for v in rec[3:7])
                frame = float(rec[2]) if need_frame else float(pd.to_numeric(rec[2],
                                                                            errors="coerce"))
                if need_frame and not math.isfinite(frame):
                    raise ValueError(rec[2])
            except ValueError:
                what = "track id, frame and box" if need_frame else "track id and box"
                raise InputError(f"{path} line {lineno}: {what} must be numbers, got "
                                 f"{rec[:7]}") from None
            label = rec[9].strip() if len(rec) > 9 and not rec[9].startswith("(") else ""
            rows.append(ViameRow(lineno, track, rec[1].strip() or None, frame, min(tlx, brx),
                                 min(tly, bry), max(tlx, brx), max(tly, bry), label))
    if not rows:
        raise InputError(f"truth file {path} has no annotation rows: is it a VIAME CSV "
                         "(track id, video or image name, frame, TL-x, TL-y, BR-x, BR-y, ...)?")
    return rows
