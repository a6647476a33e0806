"""The kinds of input, one reader entry each: the single list that opening an input reads.

Each :class:`Reader` says whether it takes a path (``can_open``), opens it as a
:class:`~icemap.io.base.FrameSource`, names the options of :func:`icemap.io.sources.open_source`
it takes, and may find navigation of its own (a bag's topic, an image folder's EXIF GPS) when the
run is given none. :func:`~icemap.io.sources.open_source` asks the entries of :data:`READERS` in
order and uses the first that takes the path; the run's plan asks the source's entry for its
navigation and whether a worker needs anything beyond the source's index. Adding an input kind
is one module with its ``FrameSource`` and one entry below (docs/architecture.md).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from icemap.errors import InputError

__all__ = ["READERS", "Reader", "reader_for"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Reader:
    """One kind of input.

    Attributes
    ----------
    name : str
        The sources' ``kind`` (``FrameSource.kind``).
    what : str
        What it reads, for messages and docs.
    can_open : callable
        ``can_open(path) -> bool``: whether this reader takes ``path`` (an existing path).
    open : callable
        ``open(path, *, index, threads, **options) -> FrameSource`` with only its ``options``.
    options : tuple of str
        The options of ``open_source`` it takes (``fps``, ``times``, ``image_topic``,
        ``exif_utc_offset``).
    navigation : callable or None
        ``navigation(source, *, nav_topic, params, video_start, nav_offset_s)``: navigation of
        its own when the run is given no navigation file, or None.
    nav_options : tuple of str
        The run's navigation options only it takes (``nav_topic``).
    index_is_enough : bool
        Whether its ``index_state`` holds all a worker needs to reopen it (else the workers get
        the options too).
    """

    name: str
    what: str
    can_open: Callable[[Path], Any]
    open: Callable[..., Any]
    options: tuple[str, ...] = ()
    navigation: Callable[..., Any] | None = None
    nav_options: tuple[str, ...] = ()
    index_is_enough: bool = False


def _is_bag(path: Path) -> bool:
    from icemap.io.bag import bag_path

    return bag_path(path) is not None


def _open_bag(path: Path, *, index, threads, image_topic=None):
    from icemap.io.bag import BagSource, bag_path

    return BagSource(bag_path(path), image_topic=image_topic, index=index)


def _bag_navigation(source, *, nav_topic, params, video_start, nav_offset_s):
    from icemap.io.bag import load_bag_nav, nav_topics

    if nav_topic is None:
        found = nav_topics(source.path)
        if found:
            logger.warning("bag %s has navigation (%s): add --nav-topic to map the frames",
                           source.path.name, ", ".join(f"{t} {k}" for t, k, _ in found))
        return None
    desc = source.describe(hash=True)
    return load_bag_nav(source.path, nav_topic, params=params, video_start=video_start,
                        nav_offset_s=nav_offset_s, digest=(desc["size_bytes"], desc["sha256"]))


def _open_folder(path: Path, *, index, threads, fps=None, times=None, exif_utc_offset=None):
    from icemap.io.images import ImageSource

    return ImageSource._open_folder(path, fps=fps, times=times, index=index,
                                    exif_utc_offset=exif_utc_offset)


def _exif_navigation(source, *, nav_topic, params, video_start, nav_offset_s):
    from icemap.io.exif import exif_navigation

    return exif_navigation(source, params=params, video_start=video_start,
                           nav_offset_s=nav_offset_s)


def _is_image(path: Path) -> bool:
    from icemap.io.images import IMAGE_SUFFIXES

    return path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES


def _open_image(path: Path, *, index, threads):
    from icemap.io.images import ImageSource

    return ImageSource._open_single(path, index=index)


def _open_video(path: Path, *, index, threads):
    from icemap.io.video import VideoSource

    return VideoSource(path, index=index, threads=threads)


def _open_dive(path: Path, *, index, threads):
    from icemap.io.segments import SegmentsSource

    return SegmentsSource(index=index, threads=threads)


_ENTRIES = (
    # Never guessed from a path: a dive of several segment files is asked for by name
    # (``open_source([...], dive=NAME)``), and its index reopens it in the workers.
    Reader(name="dive", what="the segment files of one dive, in order (--dive)",
           can_open=lambda path: False, open=_open_dive, index_is_enough=True),
    Reader(name="bag", what="a ROS bag (a ROS 1 .bag file or a ROS 2 bag folder)",
           can_open=_is_bag, open=_open_bag, options=("image_topic",),
           navigation=_bag_navigation, nav_options=("nav_topic",), index_is_enough=True),
    Reader(name="images", what="a folder of images (natural sort order)", can_open=Path.is_dir,
           open=_open_folder, options=("fps", "times", "exif_utc_offset"),
           navigation=_exif_navigation),
    Reader(name="image", what="one image", can_open=_is_image, open=_open_image),
    # Last: anything else is for FFmpeg to decode (mp4, mov, mkv, avi, GIF, ...); it says when
    # it cannot.
    Reader(name="video", what="a video file (anything FFmpeg decodes)",
           can_open=lambda path: True, open=_open_video, index_is_enough=True),
)

#: The readers by name, in the order :func:`reader_for` asks them.
READERS: dict[str, Reader] = {r.name: r for r in _ENTRIES}


def reader_for(path: Path) -> Reader:
    """The first reader of :data:`READERS` that takes ``path`` (an existing path)."""
    for reader in READERS.values():
        if reader.can_open(path):
            return reader
    raise InputError(f"no reader takes {path}: it is none of "
                     f"{'; '.join(r.what for r in READERS.values())}")
