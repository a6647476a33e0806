"""Opening an input as a frame source: a video file, a folder of images, one image or a ROS bag.

Each kind of source lives in its own module behind one reader interface
(:class:`~icemap.io.base.FrameSource`): :mod:`icemap.io.video`, :mod:`icemap.io.images` and
:mod:`icemap.io.bag`, each with an entry in :data:`icemap.io.readers.READERS`.
:func:`open_source` opens a path with the first entry that takes it.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

from icemap.errors import InputError
from icemap.io.bag import BagIndex, BagSource
from icemap.io.base import FrameSource
from icemap.io.hashing import sha256_file
from icemap.io.images import IMAGE_SUFFIXES, ImageIndex, ImageSource, list_images
from icemap.io.readers import READERS, reader_for
from icemap.io.video import VideoIndex, VideoSource, build_video_index

logger = logging.getLogger(__name__)


def open_source(path, *, fps: float | None = None, times=None, index=None,
                threads: int = 1, image_topic: str | None = None,
                exif_utc_offset: str | None = None, dive: str | None = None) -> FrameSource:
    """Open a video file, a folder of images, one image or a ROS bag as a :class:`FrameSource`.

    Parameters
    ----------
    path : str or Path
        Video file (anything FFmpeg decodes: mp4, mov, mkv, avi, ...), folder of images
        (jpg, png, tif, bmp; natural sort order), or one image.
    fps : float, optional
        Image folders: frame rate giving ``time_s = index / fps``. Ignored for videos.
    times : str, Path or sequence of float, optional
        Image folders: a CSV of frame times (see ``docs/inputs.md``) or one time per image, s.
    index : VideoIndex, ImageIndex or BagIndex, optional
        A precomputed :meth:`FrameSource.index_state`, so that worker processes do not re-index.
    threads : int
        Decoding threads per process (1 when the pipeline parallelises with processes).
    image_topic : str, optional
        ROS bags (a ROS 1 ``.bag`` file or a ROS 2 bag folder): the image topic to read.
    exif_utc_offset : str, optional
        Image folders timed by their EXIF ``DateTimeOriginal`` (no ``fps``, no ``times``): the
        camera clock's offset from UTC (``"+13:00"``), for images without ``OffsetTimeOriginal``.
    dive : str, optional
        The name of a dive recorded in several video files: ``path`` is then the list of its
        segment files in order, read as one source with one time line
        (:mod:`icemap.io.segments`).

    Returns
    -------
    FrameSource

    Examples
    --------
    >>> src = open_source("dive.mp4")                        # doctest: +SKIP
    >>> for i, t, frame in src.read_range(0, 100, stride=10):  # doctest: +SKIP
    ...     pass
    """
    from icemap.io.segments import SegmentsIndex

    if isinstance(index, SegmentsIndex):
        return READERS["dive"].open(Path(index.files[0]), index=index, threads=threads)
    if dive is not None or isinstance(path, (list, tuple)):
        return _open_dive(path, name=dive, threads=threads)
    path = Path(path)
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise InputError(f"threads must be an integer >= 1, got {threads!r}")
    if fps is not None and not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise InputError(f"--fps must be a positive number of frames per second, got {fps!r}")
    if not path.exists():
        raise InputError(f"input {path} does not exist: check the path (a video file, a folder "
                         f"of images or one image)")
    reader = reader_for(path)
    given = {"fps": fps, "times": times, "image_topic": image_topic,
             "exif_utc_offset": exif_utc_offset}
    taken = {k: v for k, v in given.items() if v is not None and k in reader.options}
    left = [k for k, v in given.items() if v is not None and k not in reader.options]
    if "image_topic" in left:
        raise InputError(f"--image-topic reads a ROS bag, but {path} is not one (a .bag file, or "
                         f"a folder with metadata.yaml)")
    if {"fps", "times"} & set(left):
        logger.warning("--fps and --times apply to image folders only; %s is read with its own "
                       "timestamps", path.name)
    return reader.open(path, index=index, threads=threads, **taken)



def _open_dive(paths, *, name: str | None, threads: int) -> FrameSource:
    from icemap.io.segments import SegmentsSource

    paths = [Path(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)]
    for p in paths:
        if not p.is_file():
            raise InputError(f"segment {p} of dive {name} does not exist: check the path")
        if reader_for(p).name != "video":
            raise InputError(f"segment {p} of dive {name} is not a video file: a dive's "
                             f"segments are the video files it was recorded in")
    return SegmentsSource(paths, name=name, threads=threads)


__all__ = [
    "BagIndex",
    "BagSource",
    "IMAGE_SUFFIXES",
    "FrameSource",
    "ImageIndex",
    "ImageSource",
    "VideoIndex",
    "READERS",
    "VideoSource",
    "build_video_index",
    "list_images",
    "open_source",
    "sha256_file",
]
