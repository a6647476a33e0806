"""EXIF tags of still images: when each was taken, and where (GPS), read with Pillow.

EXIF ``DateTimeOriginal`` is the camera's local time; ``OffsetTimeOriginal`` (EXIF 2.31), or
the offset the user gives (``--exif-utc-offset``), turns it into UTC. ``SubSecTimeOriginal``
adds the fraction of a second. GPS latitude and longitude (and ``GPSImgDirection`` against
true north, as a heading) become a navigation log with one fix per image.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pandas as pd

from icemap.errors import InputError

logger = logging.getLogger(__name__)

_EXIF_IFD, _GPS_IFD = 0x8769, 0x8825
_DATETIME_ORIGINAL, _SUBSEC_ORIGINAL, _OFFSET_ORIGINAL = 36867, 37521, 36881
_LAT_REF, _LAT, _LON_REF, _LON, _DIR_REF, _DIR = 1, 2, 3, 4, 16, 17
_OFFSET = re.compile(r"^(?:UTC|Z)?([+-])(\d{1,2})(?::?(\d{2}))?$|^(?:UTC|Z)$")


def parse_utc_offset(text: str) -> timezone:
    """``"+13:00"``, ``"-0330"``, ``"+5"``, ``"Z"`` as a timezone; InputError otherwise."""
    m = _OFFSET.match(str(text).strip())
    if m is None:
        raise InputError(f"UTC offset {text!r} is not one: write e.g. +13:00, -03:30 or Z")
    if m.group(1) is None:
        return UTC
    minutes = int(m.group(2)) * 60 + int(m.group(3) or 0)
    if minutes > 14 * 60:
        raise InputError(f"UTC offset {text!r} is beyond +-14:00")
    return timezone(timedelta(minutes=minutes if m.group(1) == "+" else -minutes))


def read_exif(path) -> dict:
    """``taken`` (naive local datetime), ``offset`` (timezone or None), ``lat``, ``lon``,
    ``heading`` (NaN when absent) of one image; empty values when it has no EXIF."""
    from PIL import Image, UnidentifiedImageError

    out = {"taken": None, "offset": None, "lat": np.nan, "lon": np.nan, "heading": np.nan}
    try:
        with Image.open(path) as image:
            exif = image.getexif()
            tags, gps = exif.get_ifd(_EXIF_IFD), exif.get_ifd(_GPS_IFD)
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError):
        return out
    out["taken"] = _taken(tags.get(_DATETIME_ORIGINAL), tags.get(_SUBSEC_ORIGINAL))
    if tags.get(_OFFSET_ORIGINAL):
        try:
            out["offset"] = parse_utc_offset(tags[_OFFSET_ORIGINAL])
        except InputError:
            pass
    out["lat"] = _degrees(gps.get(_LAT), gps.get(_LAT_REF), "S")
    out["lon"] = _degrees(gps.get(_LON), gps.get(_LON_REF), "W")
    if str(gps.get(_DIR_REF, "")).strip().upper() == "T" and gps.get(_DIR) is not None:
        out["heading"] = float(gps[_DIR]) % 360.0
    return out


def _taken(text, subsec) -> datetime | None:
    try:
        taken = datetime.strptime(str(text).strip(), "%Y:%m:%d %H:%M:%S")
    except (TypeError, ValueError):
        return None
    digits = re.sub(r"\D", "", str(subsec or ""))
    return taken + timedelta(seconds=float(f"0.{digits}")) if digits else taken


def _degrees(dms, ref, negative: str) -> float:
    try:
        d, m, s = (float(v) for v in dms)
    except (TypeError, ValueError):
        return np.nan
    value = d + m / 60.0 + s / 3600.0
    return -value if str(ref or "").strip().upper() == negative else value


def folder_exif(files: Sequence[Path]) -> pd.DataFrame:
    """One row of :func:`read_exif` per file, in the given order."""
    return pd.DataFrame([read_exif(f) for f in files])


def exif_times(files: Sequence[Path], utc_offset: str | None = None
               ) -> tuple[np.ndarray, datetime | None] | None:
    """Frame times from EXIF ``DateTimeOriginal``: ``(time_s, UTC start or None)``, or None.

    None (with a warning when some images have times) unless every image has one and they
    increase in file order. The start is UTC when each image has ``OffsetTimeOriginal`` or
    ``utc_offset`` is given (it wins); else only the times relative to the first are known.
    """
    tags = folder_exif(files)
    taken = tags["taken"]
    if taken.isna().all():
        return None
    if taken.isna().any():
        logger.warning("%d of %d images have no EXIF DateTimeOriginal: EXIF times not used "
                       "(give --times or --fps)", int(taken.isna().sum()), len(files))
        return None
    fixed = parse_utc_offset(utc_offset) if utc_offset is not None else None
    offsets = [fixed or o for o in tags["offset"]]
    if all(o is not None for o in offsets):
        stamps = [t.replace(tzinfo=o).astimezone(UTC) for t, o in zip(taken, offsets,
                                                                       strict=True)]
    else:
        logger.warning("the images' EXIF times are local and %d have no OffsetTimeOriginal: "
                       "frame times count from the first image, and UTC is unknown (give "
                       "--exif-utc-offset, e.g. +13:00)", sum(o is None for o in offsets))
        stamps = [t.replace(tzinfo=UTC) for t in taken]
    t = np.array([(s - stamps[0]).total_seconds() for s in stamps], np.float64)
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        logger.warning("EXIF times do not increase in file order (or repeat within a second "
                       "without sub-seconds): not used (give --times or --fps)")
        return None
    start = stamps[0] if all(o is not None for o in offsets) else None
    logger.info("frame times from the images' EXIF DateTimeOriginal%s",
                "" if start is None else f" (start {start.isoformat()})")
    return t, start


def exif_navigation(source, *, params=None, video_start=None, nav_offset_s: float = 0.0):
    """A :class:`~icemap.io.nav.Navigation` from the EXIF GPS tags of an image folder's files,
    one fix per image at its frame time; None when no image has GPS tags."""
    from icemap.io.nav import Navigation

    tags = folder_exif(source.files)
    has_fix = tags["lat"].notna() & tags["lon"].notna()
    if not has_fix.any():
        return None
    logger.info("navigation from the EXIF GPS tags of %d of %d images", int(has_fix.sum()),
                len(tags))
    table = pd.DataFrame({"time": source.frame_times(), "file": [f.name for f in source.files],
                          "lat": tags["lat"], "lon": tags["lon"]})
    if tags["heading"].notna().any():
        table["heading_deg"] = tags["heading"]
    return Navigation.from_fixes(source.path, table, params=params, video_start=video_start,
                                 nav_offset_s=nav_offset_s,
                                 digest=source.describe(hash=True)["sha256"],
                                 source_info={"from": "exif-gps", "fixes": int(has_fix.sum())})
