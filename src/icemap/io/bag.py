"""ROS 1 and ROS 2 bags: an image topic as a frame source, a navigation topic as a log.

A bag is a ROS 1 ``.bag`` file or a ROS 2 bag folder (its ``metadata.yaml`` with ``.db3`` or
``.mcap`` files), read with the pure-Python ``rosbags`` library. Frames are the messages of one
``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage`` topic in the bag's order, timed by their
header stamps; navigation comes from a ``nav_msgs/Odometry``, ``sensor_msgs/NavSatFix`` or
``geometry_msgs/PoseStamped`` topic and is read like a navigation CSV (:mod:`icemap.io.nav`).

ROS poses are ENU (REP 103): x east, y north, yaw counter-clockwise from east. icemap's heading
is clockwise from north, so ``heading = 90 - yaw`` (degrees).
"""

from __future__ import annotations

import hashlib
import logging
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from icemap.errors import InputError
from icemap.io.base import FrameSource
from icemap.io.hashing import sha256_file

logger = logging.getLogger(__name__)

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
NAV_TYPES = ("nav_msgs/msg/Odometry", "sensor_msgs/msg/NavSatFix",
             "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped")
_ROS2_FILES = (".db3", ".mcap")
# Indices this far apart are read in separate passes over the bag, not one.
_MAX_READ_GAP = 64


def bag_path(path) -> Path | None:
    """The bag ``path`` names (a ROS 1 ``.bag`` file or a ROS 2 bag folder), or None.

    A ROS 2 storage file (``.db3``, ``.mcap``) next to its ``metadata.yaml`` names its folder.
    """
    path = Path(path)
    if path.is_file() and path.suffix.lower() == ".bag":
        return path
    if path.is_dir() and (path / "metadata.yaml").is_file():
        return path
    if path.is_file() and path.suffix.lower() in _ROS2_FILES and \
            (path.parent / "metadata.yaml").is_file():
        return path.parent
    return None


def _reader(path: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    # the default types serve ROS 2 bags recorded without their message definitions
    return AnyReader([path], default_typestore=get_typestore(Stores.LATEST))


def _open(path: Path):
    from rosbags.highlevel import AnyReaderError

    reader = _reader(path)
    try:
        reader.open()
    except AnyReaderError as exc:
        raise InputError(f"bag {path} cannot be read ({exc}): check that it is a complete ROS 1 "
                         f".bag file or ROS 2 bag folder") from None
    return reader


def list_topics(path) -> list[tuple[str, str, int]]:
    """``(topic, message type, count)`` of every topic in the bag, sorted by topic."""
    reader = _open(Path(path))
    try:
        return [(name, info.msgtype or "?", info.msgcount)
                for name, info in sorted(reader.topics.items())]
    finally:
        reader.close()


def topics_message(path: Path, topics: Sequence[tuple[str, str, int]], what: str) -> str:
    """``what``, then one line per image or navigation topic of the bag."""
    useful = [t for t in topics if t[1] in IMAGE_TYPES + NAV_TYPES]
    if not useful:
        kinds = ", ".join(sorted({t[1] for t in topics})) or "no topics"
        return (f"bag {path.name} has no image or navigation topic (it holds {kinds}): icemap "
                f"reads {', '.join(IMAGE_TYPES + NAV_TYPES)}")
    width = max(len(t[0]) for t in useful)
    lines = [f"  {name:<{width}}  {kind}, {count} messages "
             f"({'images: --image-topic' if kind in IMAGE_TYPES else 'navigation: --nav-topic'})"
             for name, kind, count in useful]
    return "\n".join([f"{what}; bag {path.name} has:", *lines])


def _topic(reader, path: Path, topic: str | None, kinds: tuple[str, ...], option: str):
    """The connections of ``topic``, checked to carry one of ``kinds``."""
    topics = [(n, i.msgtype or "?", i.msgcount) for n, i in sorted(reader.topics.items())]
    if topic is None:
        raise InputError(topics_message(path, topics, f"choose the topic with {option}"))
    info = reader.topics.get(topic)
    if info is None:
        raise InputError(topics_message(path, topics, f"{option} {topic} is not in the bag"))
    if info.msgtype not in kinds:
        raise InputError(topics_message(
            path, topics, f"{option} {topic} carries {info.msgtype}, not {' or '.join(kinds)}"))
    if info.msgcount == 0:
        raise InputError(f"bag {path.name}: topic {topic} has no messages: choose another with "
                         f"{option}")
    return info.connections, info.msgtype


def _stamp_ns(msg) -> int:
    stamp = msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _times_ns(stamps: np.ndarray, records: np.ndarray, path: Path, topic: str):
    """Header stamps when every message has one and they never step back, else record times."""
    if len(stamps) and (stamps > 0).all() and (np.diff(stamps) >= 0).all():
        return stamps, "header"
    logger.warning("bag %s: topic %s has missing or unordered header stamps: the bag's record "
                   "times are used", path.name, topic)
    return records, "record"


# ---------------------------------------------------------------------------- images
@dataclass(frozen=True)
class BagIndex:
    """One image topic of a bag: its messages' record times (bag order) and frame times."""

    path: str
    topic: str
    msgtype: str
    record_ns: np.ndarray
    time_ns: np.ndarray
    time_source: str
    width: int
    height: int


class BagSource(FrameSource):
    """The images of one topic of a ROS bag, by index in the bag's order.

    ``time_s`` counts from the first frame's stamp, which is the recording's UTC start
    (``creation_time``). Chunks read exactly their frames: each pass over the bag starts at the
    record time of its first frame.
    """

    kind = "bag"

    def __init__(self, path, *, image_topic: str | None = None, index: BagIndex | None = None):
        super().__init__()
        self.path = Path(path)
        if index is None:
            index = self._build_index(image_topic)
        elif not isinstance(index, BagIndex) or Path(index.path) != self.path or (
                image_topic is not None and image_topic != index.topic):
            raise InputError(f"index does not belong to {self.path}: pass the index_state() of "
                             f"the same source")
        self._index = index
        self.width, self.height = index.width, index.height
        self.frame_count = len(index.record_ns)
        t = index.time_ns
        self._times = (t - t[0]).astype(np.float64) / 1e9
        steps = np.diff(self._times)
        steps = steps[steps > 0]
        self.fps = float(1.0 / np.median(steps)) if len(steps) else None
        self.creation_time = datetime(1970, 1, 1, tzinfo=UTC) + timedelta(
            microseconds=int(t[0]) // 1000)
        self.start_time, self.start_time_from = self.creation_time, "bag"

    def _build_index(self, image_topic: str | None) -> BagIndex:
        reader = _open(self.path)
        try:
            connections, msgtype = _topic(reader, self.path, image_topic, IMAGE_TYPES,
                                          "--image-topic")
            records, stamps, size = [], [], None
            for conn, record_ns, raw in reader.messages(connections=connections):
                msg = reader.deserialize(raw, conn.msgtype)
                records.append(record_ns)
                stamps.append(_stamp_ns(msg))
                if size is None:
                    try:
                        size = _decode(msg, msgtype).shape[:2]
                    except InputError as exc:
                        logger.info("bag %s: %s", self.path.name, exc)
        finally:
            reader.close()
        if size is None:
            raise InputError(f"bag {self.path.name}: no image of topic {image_topic} can be "
                             f"decoded: check its encoding")
        times, source = _times_ns(np.array(stamps, np.int64), np.array(records, np.int64),
                                  self.path, image_topic)
        return BagIndex(path=str(self.path), topic=image_topic, msgtype=msgtype,
                        record_ns=np.array(records, np.int64), time_ns=times,
                        time_source=source, width=size[1], height=size[0])

    def index_state(self) -> BagIndex:
        return self._index

    def frame_times(self) -> np.ndarray:
        return self._times.copy()

    def describe(self, *, hash: bool = True) -> dict:
        out = super().describe(hash=hash)
        out.update(image_topic=self._index.topic, msgtype=self._index.msgtype,
                   time_source=self._index.time_source)
        return out

    def _read(self, indices: Sequence[int]) -> Iterator[tuple[int, float, np.ndarray]]:
        reader = _open(self.path)  # open for this pass only: no file stays open between reads
        try:
            connections = reader.topics[self._index.topic].connections
            records = self._index.record_ns
            for run in _runs(list(indices)):
                wanted = set(run)
                # messages sharing a record time come in the same order on every pass
                i = int(np.searchsorted(records, records[run[0]], "left"))
                for conn, _, raw in reader.messages(connections=connections,
                                                    start=int(records[run[0]]),
                                                    stop=int(records[run[-1]]) + 1):
                    if i in wanted:
                        frame = self._frame(i, reader.deserialize(raw, conn.msgtype))
                        if frame is not None:
                            yield i, float(self._times[i]), frame
                    i += 1
                    if i > run[-1]:
                        break
        finally:
            reader.close()

    def _frame(self, i: int, msg) -> np.ndarray | None:
        try:
            frame = _decode(msg, self._index.msgtype)
        except InputError as exc:
            self._skip(i, str(exc))
            return None
        if frame.shape[:2] != (self.height, self.width):
            self._skip(i, f"image is {frame.shape[1]}x{frame.shape[0]}, not "
                          f"{self.width}x{self.height} like the first")
            return None
        return frame

    def _size_bytes(self) -> int:
        return sum(f.stat().st_size for f in _files(self.path))

    def _content_digest(self) -> tuple[int, str]:
        if self._digest is None:
            self._digest = bag_digest(self.path)
        return self._digest


def _files(path: Path) -> list[Path]:
    return [path] if path.is_file() else sorted(p for p in path.iterdir() if p.is_file())


def bag_digest(path: Path) -> tuple[int, str]:
    """``(size, sha256)`` of a bag: of the file, or of the ``name sha256`` lines of a folder."""
    files = _files(Path(path))
    size = sum(f.stat().st_size for f in files)
    if Path(path).is_file():
        return size, sha256_file(path)
    digest = hashlib.sha256()
    for f in files:
        digest.update(f"{f.name} {sha256_file(f)}\n".encode())
    return size, digest.hexdigest()


def _runs(indices: list[int]) -> list[list[int]]:
    """Sorted indices cut where they are more than ``_MAX_READ_GAP`` apart."""
    runs: list[list[int]] = []
    for i in sorted(indices):
        if runs and i - runs[-1][-1] <= _MAX_READ_GAP:
            runs[-1].append(i)
        else:
            runs.append([i])
    return runs


# sensor_msgs/Image encodings: (channels, dtype, OpenCV conversion to BGR or None)
_ENCODINGS = {
    "bgr8": (3, "u1", None), "8uc3": (3, "u1", None), "rgb8": (3, "u1", "COLOR_RGB2BGR"),
    "bgra8": (4, "u1", "COLOR_BGRA2BGR"), "rgba8": (4, "u1", "COLOR_RGBA2BGR"),
    "mono8": (1, "u1", "COLOR_GRAY2BGR"), "8uc1": (1, "u1", "COLOR_GRAY2BGR"),
    "bgr16": (3, "u2", None), "16uc3": (3, "u2", None), "rgb16": (3, "u2", "COLOR_RGB2BGR"),
    "bgra16": (4, "u2", "COLOR_BGRA2BGR"), "rgba16": (4, "u2", "COLOR_RGBA2BGR"),
    "mono16": (1, "u2", "COLOR_GRAY2BGR"), "16uc1": (1, "u2", "COLOR_GRAY2BGR"),
}


def _decode(msg, msgtype: str) -> np.ndarray:
    """An image message as an (H, W, 3) uint8 BGR frame (16-bit scaled as image files are)."""
    import cv2

    from icemap.io.images import to_uint8

    if msgtype.endswith("CompressedImage"):
        image = cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_COLOR |
                             cv2.IMREAD_ANYDEPTH)
        if image is None:
            raise InputError(f"compressed image ({msg.format or 'no format'}) could not be "
                             f"decoded")
        return to_uint8(image)
    encoding = str(msg.encoding).lower()
    if encoding not in _ENCODINGS:
        raise InputError(f"image encoding {msg.encoding!r} is not read: icemap reads "
                         f"{', '.join(sorted(_ENCODINGS))}")
    channels, kind, conversion = _ENCODINGS[encoding]
    dtype = np.dtype(kind).newbyteorder(">" if msg.is_bigendian else "<")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, np.uint8)
    row = w * channels * dtype.itemsize
    if h == 0 or w == 0 or step < row or data.size < h * step:
        raise InputError(f"image message holds {data.size} bytes, too few for {w}x{h} "
                         f"{msg.encoding}: damaged data")
    pixels = data[:h * step].reshape(h, step)[:, :row].copy().view(dtype)
    image = pixels.astype(dtype.newbyteorder("=")).reshape(h, w, channels)
    if channels == 1:
        image = image[..., 0]
    image = to_uint8(image)
    if conversion is not None:
        image = cv2.cvtColor(image, getattr(cv2, conversion))
    return np.ascontiguousarray(image)


# ---------------------------------------------------------------------------- navigation
def nav_topics(path) -> list[tuple[str, str, int]]:
    """The navigation topics of a bag: ``(topic, message type, count)``."""
    return [t for t in list_topics(path) if t[1] in NAV_TYPES]


def load_bag_nav(path, topic: str, *, params=None, video_start=None, nav_offset_s: float = 0.0,
                 video_times=None, digest: tuple[int, str] | None = None):
    """Read a bag's navigation topic as a :class:`~icemap.io.nav.Navigation`.

    Odometry and poses give local x/y (ENU metres) and a heading from the orientation;
    NavSatFix gives latitude and longitude (fixes with status -1, no fix, are dropped) and no
    heading. Times are the header stamps (UTC), put on the video's clock with ``video_start``.
    The config's ``nav`` settings apply except its column names.
    """
    import pandas as pd

    from icemap.io.nav import Navigation

    path = Path(path)
    reader = _open(path)
    try:
        connections, msgtype = _topic(reader, path, topic, NAV_TYPES, "--nav-topic")
        rows = [_nav_row(reader.deserialize(raw, conn.msgtype), msgtype, record_ns)
                for conn, record_ns, raw in reader.messages(connections=connections)]
    finally:
        reader.close()
    table = pd.DataFrame(rows)
    stamps, source = _times_ns(table.pop("stamp").to_numpy(np.int64),
                               table.pop("record").to_numpy(np.int64), path, topic)
    table.insert(0, "time", stamps)
    if "heading_deg" in table and not np.isfinite(table["heading_deg"]).any():
        table = table.drop(columns="heading_deg")  # no orientation recorded
    nav = Navigation.from_fixes(path, table, params=params, video_start=video_start,
                                nav_offset_s=nav_offset_s,
                                digest=(digest or bag_digest(path))[1],
                                source_info={"topic": topic, "msgtype": msgtype,
                                             "time_source": source})
    if video_times is not None:
        nav.check_overlap(video_times)
    return nav


def _nav_row(msg, msgtype: str, record_ns: int) -> dict:
    row = {"stamp": _stamp_ns(msg), "record": record_ns}
    if msgtype.endswith("NavSatFix"):
        fixed = int(msg.status.status) >= 0
        row["lat"] = float(msg.latitude) if fixed else math.nan
        row["lon"] = float(msg.longitude) if fixed else math.nan
        return row
    pose = msg.pose.pose if msgtype.endswith(("Odometry", "WithCovarianceStamped")) else msg.pose
    row["x"], row["y"] = float(pose.position.x), float(pose.position.y)
    row["heading_deg"] = enu_heading(pose.orientation)
    return row


def enu_heading(q) -> float:
    """Compass heading, degrees clockwise from north, of an ENU orientation quaternion.

    The yaw about the up axis is counter-clockwise from east; NaN for an unset (zero)
    quaternion.
    """
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    if x == y == z == w == 0.0:
        return math.nan
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (90.0 - math.degrees(yaw)) % 360.0
