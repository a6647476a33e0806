"""Still images: the one image reader, image folders and single images as frame sources.

Every image, whether analysed alone (``icemap analyze-frame``) or as a frame of a folder, is read by
:func:`read_image` into the 8-bit BGR frame the core expects, with one rule for 16-bit images.
"""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np

from icemap.errors import InputError
from icemap.io.base import FrameSource
from icemap.io.exif import exif_times
from icemap.io.hashing import sha256_file

logger = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")


def read_image(path: str | Path) -> np.ndarray:
    """Read ``path`` as an (H, W, 3) uint8 BGR array.

    Grey images are expanded to three channels, an alpha channel is dropped, and an EXIF
    orientation is applied (OpenCV's ``IMREAD_COLOR``). A 16-bit image is scaled to the nearest
    8-bit value, ``round(v * 255 / 65535)``: 0 and 65535 stay black and white, and an 8-bit image
    saved as 16 bits (``v * 257``) gives back exactly its 8-bit values (icemap's choice: OpenCV's
    own conversion, ``v >> 8``, is up to one level darker).

    Raises
    ------
    InputError
        The file is missing, empty, not a decodable image, or has pixels other than 8 or 16 bits.

    Examples
    --------
    >>> frame = read_image("ice.png")  # doctest: +SKIP
    >>> frame.dtype, frame.ndim  # doctest: +SKIP
    (dtype('uint8'), 3)
    """
    import cv2

    path = Path(path)
    if not path.exists():
        raise InputError(f"image {path} does not exist: check the path")
    if path.is_dir():
        raise InputError(f"{path} is a folder, not an image")
    try:
        data = np.fromfile(path, np.uint8)
    except OSError as exc:
        raise InputError(f"image {path} cannot be read ({exc.strerror}): check the file") from None
    if data.size == 0:
        raise InputError(f"image {path} is empty (0 bytes): use the original file")
    image = cv2.imdecode(data, cv2.IMREAD_COLOR | cv2.IMREAD_ANYDEPTH)
    if image is None:
        raise InputError(f"{path} is not a readable image: check that it is a complete "
                         f"jpg/png/tif/bmp file")
    if image.dtype not in (np.uint8, np.uint16):
        raise InputError(f"{path} has {image.dtype} pixels: icemap reads 8- or 16-bit images")
    return np.ascontiguousarray(to_uint8(image))


def to_uint8(image: np.ndarray) -> np.ndarray:
    """8-bit pixels of an 8- or 16-bit image: 16-bit values ``v`` become ``round(v * 255 / 65535)``.

    The one 16-bit rule of :func:`read_image`, also used for images stored in ROS bags.
    """
    if image.dtype == np.uint16:
        return ((image.astype(np.uint32) + 128) // 257).astype(np.uint8)
    return image


def list_images(folder) -> list[Path]:
    """Image files directly in ``folder`` in natural order (img2 before img10), hidden ones out."""
    from natsort import natsorted, ns

    folder = Path(folder)
    files = [p for p in folder.iterdir()
             if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")
             and p.is_file()]
    return natsorted(files, key=lambda p: p.name, alg=ns.IGNORECASE)


@dataclass(frozen=True, eq=False)
class ImageIndex:
    """The files of an image source in frame order, their times and the frame size."""

    path: str
    kind: str
    files: tuple[str, ...]
    times: np.ndarray
    fps: float | None
    creation_time: datetime | None
    width: int
    height: int
    start_time_from: str | None = None  # "times" or "exif", when creation_time is known


class ImageSource(FrameSource):
    """Frames of a folder of images (natural sort order) or of a single image."""

    def __init__(self, index: ImageIndex):
        super().__init__()
        self._index = index
        self.path = Path(index.path)
        self.kind = index.kind
        self.width, self.height = index.width, index.height
        self.fps = index.fps
        self.frame_count = len(index.files)
        self.creation_time = index.creation_time
        self.start_time = index.creation_time
        self.start_time_from = None if index.creation_time is None else (
            index.start_time_from or "times")

    @classmethod
    def _open_folder(cls, folder: Path, *, fps, times, index,
                     exif_utc_offset: str | None = None) -> ImageSource:
        if index is not None:
            return cls._from_index(index, folder)
        files = list_images(folder)
        if not files:
            raise InputError(f"folder {folder} holds no images ({', '.join(IMAGE_SUFFIXES)}): "
                             f"give a video file, an image or a folder of images")
        creation_time, start_from = None, "times"
        if times is not None:
            t, creation_time = _image_times(times, files)
            if fps is not None:
                logger.warning("both --times and --fps given: frame times come from --times")
            fps_out = _median_rate(t) if fps is None else float(fps)
        elif fps is not None:
            t = np.arange(len(files), dtype=np.float64) / fps
            fps_out = float(fps)
        elif (exif := exif_times(files, exif_utc_offset)) is not None:
            t, creation_time = exif
            fps_out = _median_rate(t)
            start_from = "exif"
        else:
            logger.warning("%s: no --fps or --times given: frame times are the image indices "
                           "(1 frame/s)", folder.name)
            t = np.arange(len(files), dtype=np.float64)
            fps_out = 1.0
        width = height = None
        for f in files:
            try:
                height, width = read_image(f).shape[:2]
            except InputError:
                continue
            break
        if width is None:
            raise InputError(f"none of the {len(files)} images in {folder} can be read: check "
                             f"that they are complete jpg/png/tif files")
        return cls(ImageIndex(path=str(folder), kind="images",
                              files=tuple(str(f) for f in files), times=t, fps=fps_out,
                              creation_time=creation_time, width=width, height=height,
                              start_time_from=start_from))

    @classmethod
    def _open_single(cls, path: Path, *, index) -> ImageSource:
        if index is not None:
            return cls._from_index(index, path)
        image = read_image(path)
        return cls(ImageIndex(path=str(path), kind="image", files=(str(path),),
                              times=np.zeros(1), fps=None, creation_time=None,
                              width=image.shape[1], height=image.shape[0]))

    @classmethod
    def _from_index(cls, index, path: Path) -> ImageSource:
        if not isinstance(index, ImageIndex) or Path(index.path) != path:
            raise InputError(f"index does not belong to {path}: pass the index_state() of the "
                             f"same source")
        return cls(index)

    def index_state(self) -> ImageIndex:
        return self._index

    @property
    def files(self) -> list[Path]:
        return [Path(f) for f in self._index.files]

    def frame_times(self) -> np.ndarray:
        return self._index.times.astype(np.float64, copy=True)

    def describe(self, *, hash: bool = True) -> dict:
        out = super().describe(hash=hash)
        if self.kind == "images":
            out["files"] = self.frame_count
        return out

    def _read(self, indices):
        times = self._index.times
        for i in indices:
            path = Path(self._index.files[i])
            try:
                image = read_image(path)
            except InputError:
                self._skip(i, f"unreadable image {path.name}")
                continue
            if image.shape[:2] != (self.height, self.width):
                self._skip(i, f"image {path.name} is {image.shape[1]}x{image.shape[0]}, not "
                              f"{self.width}x{self.height} like the first image")
                continue
            yield i, float(times[i]), image

    def _size_bytes(self) -> int:
        return sum(os.path.getsize(f) for f in self._index.files)

    def _content_digest(self) -> tuple[int, str]:
        if self._digest is None:
            if self.kind == "image":
                self._digest = (self._size_bytes(), sha256_file(self.path))
            else:
                # a folder: hash of the "name sha256" lines of its images in frame order
                digest = hashlib.sha256()
                for f in self._index.files:
                    digest.update(f"{Path(f).name} {sha256_file(f)}\n".encode())
                self._digest = (self._size_bytes(), digest.hexdigest())
        return self._digest



_TIME_COLUMNS = ("time_s", "time", "timestamp", "taken_at", "utc")
_FILE_COLUMNS = ("file", "filename", "image", "name", "path")


def _image_times(times, files: list[Path]) -> tuple[np.ndarray, datetime | None]:
    """Per-image times from a CSV (or a sequence), in seconds, and the UTC start if ISO."""
    if not isinstance(times, (str, os.PathLike)):
        t = np.asarray(times, dtype=np.float64)
        if t.shape != (len(files),):
            raise InputError(f"times must hold one value per image ({len(files)}), got "
                             f"{t.shape[0] if t.ndim else 1}")
        return _check_times(t, "times"), None
    import pandas as pd

    path = Path(times)
    if not path.is_file():
        raise InputError(f"--times file {path} does not exist: check the path")
    try:
        table = pd.read_csv(path, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise InputError(f"--times file {path} is not a readable CSV: {exc}") from None
    table.columns = [str(c).strip() for c in table.columns]
    lower = {c.lower(): c for c in table.columns}
    time_col = next((lower[c] for c in _TIME_COLUMNS if c in lower), None)
    if time_col is None:
        raise InputError(f"--times file {path} has no time column: expected one of "
                         f"{', '.join(_TIME_COLUMNS)}, found {', '.join(table.columns)}")
    file_col = next((lower[c] for c in _FILE_COLUMNS if c in lower), None)
    values = table[time_col]
    if file_col is not None:
        by_name = dict(zip(table[file_col].astype(str).map(lambda s: Path(s.strip()).name),
                           values))
        missing = [f.name for f in files if f.name not in by_name]
        if missing:
            raise InputError(f"--times file {path} has no time for {len(missing)} image(s), e.g. "
                             f"{missing[0]}: add a row per image in column {file_col}")
        values = pd.Series([by_name[f.name] for f in files])
    elif len(values) != len(files):
        raise InputError(f"--times file {path} has {len(values)} rows but the folder holds "
                         f"{len(files)} images: give one row per image, or a {_FILE_COLUMNS[0]} "
                         f"column naming each")
    numeric = pd.to_numeric(values, errors="coerce")
    if numeric.notna().all():
        return _check_times(numeric.to_numpy(np.float64), f"--times file {path}"), None
    try:
        stamps = pd.to_datetime(values, utc=True, format="ISO8601")
    except (ValueError, TypeError):
        raise InputError(f"--times file {path}: column {time_col} must hold seconds or ISO 8601 "
                         f"times") from None
    if stamps.isna().any():
        raise InputError(f"--times file {path}: column {time_col} has empty times")
    start = stamps.min()
    seconds = (stamps - start).dt.total_seconds().to_numpy(np.float64)
    return _check_times(seconds, f"--times file {path}"), start.to_pydatetime()


def _check_times(t: np.ndarray, what: str) -> np.ndarray:
    if not np.isfinite(t).all():
        raise InputError(f"{what} has missing or non-finite times: give a time for every image")
    if np.any(np.diff(t) < 0):
        logger.warning("%s: image times are not increasing in file-name order", what)
    return t


def _median_rate(t: np.ndarray) -> float | None:
    steps = np.diff(t)
    steps = steps[steps > 0]
    return float(1.0 / np.median(steps)) if len(steps) else None



__all__ = ["IMAGE_SUFFIXES", "ImageIndex", "ImageSource", "list_images", "read_image"]
