"""rosbag2 (sqlite3 and mcap) reading and writing with rosbags, as Frames and label arrays.

Reading replays a bag's messages in recorded order through the node's own synchroniser and frame assembly
(epmf_ros.core.sync, epmf_ros.ros.frames), so the evaluator sees exactly the frames the node would have fused:

    for item in read_frames(["run1/"], rig, gt_topic="/points_gt"):
        seg = pipeline(item.frame)          # item.labels: ground truth, index-aligned with item.frame.points

Writing (`BagWriter`) takes message objects built with a rosbags typestore (see `jazzy_typestore` and the
`make_*` builders in ros/msgs with `typestore=`), and is what the simulator's bag writer uses.
"""

from __future__ import annotations

import logging
import shutil
import sqlite3
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.frame import Frame
from epmf_ros.core.rig import Rig
from epmf_ros.core.sync import MatchedSet
from epmf_ros.ros.frames import assemble, make_sync
from epmf_ros.ros.msgs.odometry import ODOMETRY, from_odometry
from epmf_ros.ros.msgs.pointcloud import from_pointcloud2, stamp_ns

log = logging.getLogger(__name__)

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
GT_WINDOW = 64  # frames held back waiting for their ground truth, at most


@cache
def jazzy_typestore() -> Any:
    """The ROS 2 Jazzy message types, for bags without embedded definitions and for building messages."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@dataclass(frozen=True)
class BagFrame:
    """One synchronised frame of a bag, with what the bag recorded about it.

    labels: the ground-truth cloud's `label` field (dtype as recorded; raw or training ids, as the bag's
      writer chose), index-aligned with frame.points; None without a gt_topic or when no GT cloud shares
      the frame's stamp.
    predictions, confidence: a recorded labelled cloud's `label` and `confidence` (e.g. the node's
      ~/labels), index-aligned likewise; None without a predictions_topic or without a match.
    missing: cameras fused with a blank image (silent past the timeout, or no image within the slop).
    """

    frame: Frame
    bag: str
    missing: tuple[str, ...]
    labels: np.ndarray | None = None
    predictions: np.ndarray | None = None
    confidence: np.ndarray | None = None

    @property
    def degraded(self) -> bool:
        return bool(self.missing)


@dataclass
class ReadStats:
    """What `read_frames` saw, for the evaluator's report: skipped frames carry their one-line reason."""

    frames: int = 0
    degraded: int = 0
    skipped: list[str] = field(default_factory=list)
    skipped_stamps: list[int] = field(default_factory=list)  # ns, one per `skipped`
    without_gt: int = 0


def read_frames(
    bag_paths: Sequence[str | Path] | str | Path,
    rig: Rig,
    gt_topic: str | None = None,
    predictions_topic: str | None = None,
    stats: ReadStats | None = None,
    on_skip: Callable[[str], None] | None = None,
) -> Iterator[BagFrame]:
    """Yield the frames of each bag in turn (a fresh synchroniser per bag), in stamp order.

    The bag must hold the rig's LiDAR topic and every camera's image topic; CameraInfo topics are optional
    when the rig gives intrinsics. gt_topic (a PointCloud2 with a `label` field, may be the LiDAR topic
    itself) and predictions_topic (`label` and `confidence` fields) are matched to clouds by header stamp.
    When the rig names an ego_motion.topic and the bag has it, its nav_msgs/Odometry poses go to the
    synchroniser, and each camera's T_cam_lidar is formed at the camera's stamp (epmf_ros.core.ego_motion).
    A frame that cannot be decoded is skipped with one line to `on_skip` (default: a logged warning) and
    in `stats.skipped`. A missing, unreadable or truncated bag, or one without the topics, is an InputError.
    """
    paths = [Path(bag_paths)] if isinstance(bag_paths, (str, Path)) else [Path(p) for p in bag_paths]
    if not paths:
        raise InputError("no bag given")
    stats = stats if stats is not None else ReadStats()
    for path in paths:
        yield from _read_bag(path, rig, gt_topic, predictions_topic, stats, on_skip or log.warning)


def open_bag(path: Path) -> Any:
    """An open rosbags AnyReader, or an InputError naming the bag and the problem."""
    from rosbags.highlevel import AnyReader, AnyReaderError

    if not path.exists():
        raise InputError(f"{path}: bag not found")
    storage = sorted(p.name for p in path.glob("*") if p.suffix in (".db3", ".mcap")) if path.is_dir() else []
    if storage and not (path / "metadata.yaml").is_file():
        raise InputError(f"{path}: no metadata.yaml beside {', '.join(storage)} (an interrupted recording?); "
                         f"`ros2 bag reindex {path}` rebuilds it")
    try:
        reader = AnyReader([path], default_typestore=jazzy_typestore())
        reader.open()
    except (AnyReaderError, sqlite3.DatabaseError, OSError, ValueError, KeyError) as error:
        raise InputError(f"{path}: not a readable rosbag2 ({_one_line(error)})") from None
    return reader


def _read_bag(
    path: Path, rig: Rig, gt_topic: str | None, predictions_topic: str | None, stats: ReadStats,
    on_skip: Callable[[str], None],
) -> Iterator[BagFrame]:
    reader = open_bag(path)
    try:
        roles = _roles(path, reader.topics, rig, gt_topic, predictions_topic)
        wanted = set(roles) | {t for t in (gt_topic, predictions_topic) if t}
        sync = make_sync(rig, ego_motion=rig.ego_topic in roles)
        gt = _StampJoin(gt_topic, rig.lidar_topic == gt_topic)
        predictions = _StampJoin(predictions_topic, False)
        held: deque[MatchedSet] = deque()  # emitted sets waiting for their ground truth or predictions

        def release(final: bool = False) -> Iterator[BagFrame]:
            while held and (final or len(held) > GT_WINDOW or (gt.settled(held[0]) and predictions.settled(held[0]))):
                item = _frame(path, held.popleft(), rig, gt, predictions, stats, on_skip)
                if item is not None:
                    yield item

        for topic, msg in _messages(path, reader, [c for c in reader.connections if c.topic in wanted]):
            if topic == gt_topic:
                gt.add(msg)
            if topic == predictions_topic:
                predictions.add(msg)
            kind, camera = roles.get(topic, (None, None))
            if kind == "cloud":
                held.extend(sync.add_cloud(stamp_ns(msg.header), msg))
            elif kind == "image":
                held.extend(sync.add_image(camera, stamp_ns(msg.header), msg))
            elif kind == "info":
                sync.add_info(camera, msg)
            elif kind == "pose":
                held.extend(sync.add_pose(stamp_ns(msg.header), from_odometry(msg, rig.ego_topic)))
            yield from release()
        held.extend(sync.flush())
        yield from release(final=True)
    finally:
        reader.close()


def _roles(path: Path, topics: dict[str, Any], rig: Rig, gt_topic: str | None,
           predictions_topic: str | None) -> dict[str, tuple[str, str | None]]:
    """topic -> (role, camera) of the rig's topics in the bag: cloud, image, info, and pose when the rig's
    ego-motion topic is there. An InputError when a topic the rig (or the caller) needs is absent or mistyped."""
    roles: dict[str, tuple[str, str | None]] = {rig.lidar_topic: ("cloud", None)}
    for camera in rig.cameras:
        roles[camera.image_topic] = ("image", camera.name)
        roles[camera.info_topic] = ("info", camera.name)
    needed = [rig.lidar_topic] + [camera.image_topic for camera in rig.cameras]
    needed += [t for t in (gt_topic, predictions_topic) if t]
    absent = [t for t in needed if t not in topics]
    if absent:
        raise InputError(f"{path}: bag has no topic {', '.join(absent)} (topics: {', '.join(sorted(topics))})")
    _check_types(path, topics, rig)
    if rig.ego_topic and rig.ego_topic in topics:
        if topics[rig.ego_topic].msgtype != ODOMETRY:
            raise InputError(f"{path}: topic {rig.ego_topic} carries {topics[rig.ego_topic].msgtype}, "
                             f"expected {ODOMETRY}")
        roles[rig.ego_topic] = ("pose", None)
    return roles


def _messages(path: Path, reader: Any, connections: list[Any]) -> Iterator[tuple[str, Any]]:
    """(topic, deserialised message) in bag order; storage that breaks off is an InputError naming the bag."""
    messages = reader.messages(connections=connections)
    while True:
        try:
            connection, _, raw = next(messages)
            msg = reader.deserialize(raw, connection.msgtype)
        except StopIteration:
            return
        except Exception as error:  # truncated or corrupt storage: sqlite3, mcap and CDR errors alike
            raise InputError(f"{path}: bag is truncated or corrupt ({_one_line(error)})") from None
        yield connection.topic, msg


def _frame(
    path: Path, matched: MatchedSet, rig: Rig, gt: _StampJoin, predictions: _StampJoin, stats: ReadStats,
    on_skip: Callable[[str], None],
) -> BagFrame | None:
    try:
        assembled = assemble(matched, rig, extras=("label",) if gt.same_as_cloud else ())
        n = len(assembled.frame.points)
        if gt.same_as_cloud:
            labels = assembled.cloud.extras["label"]
        else:
            found = gt.take(matched.stamp_ns, ("label",), n)
            labels = found[0] if found else None
        recorded = predictions.take(matched.stamp_ns, ("label", "confidence"), n)
    except InputError as error:
        reason = f"{path}: frame at {matched.stamp_ns / NS_PER_S:.6f} s skipped: {error}"
        stats.skipped.append(reason)
        stats.skipped_stamps.append(matched.stamp_ns)
        on_skip(reason)
        return None
    stats.frames += 1
    stats.degraded += bool(assembled.missing)
    if gt.topic and labels is None:
        stats.without_gt += 1
    return BagFrame(
        frame=assembled.frame, bag=str(path), missing=assembled.missing, labels=labels,
        predictions=recorded[0] if recorded else None, confidence=recorded[1] if recorded else None,
    )


class _StampJoin:
    """Clouds of a second topic (ground truth, recorded predictions) keyed by header stamp, bounded."""

    def __init__(self, topic: str | None, same_as_cloud: bool):
        self.topic = topic
        self.same_as_cloud = same_as_cloud
        self.by_stamp: dict[int, Any] = {}
        self.newest: int | None = None

    def add(self, msg: Any) -> None:
        if self.same_as_cloud:
            return
        stamp = stamp_ns(msg.header)
        self.by_stamp[stamp] = msg
        self.newest = stamp if self.newest is None else max(self.newest, stamp)
        while len(self.by_stamp) > 2 * GT_WINDOW:
            del self.by_stamp[min(self.by_stamp)]

    def settled(self, matched: MatchedSet) -> bool:
        """Nothing more to wait for: no topic, or this stream has reached the frame's stamp."""
        return self.topic is None or self.same_as_cloud or (self.newest is not None and self.newest >= matched.stamp_ns)

    def take(self, stamp: int, fields: tuple[str, ...], n: int) -> tuple[np.ndarray, ...] | None:
        msg = self.by_stamp.pop(stamp, None) if self.topic and not self.same_as_cloud else None
        if msg is None:
            return None
        for old in [s for s in self.by_stamp if s < stamp]:
            del self.by_stamp[old]
        cloud = from_pointcloud2(msg, fields)
        if len(cloud.points) != n:
            raise InputError(f"{self.topic} has {len(cloud.points)} points but the LiDAR cloud {n}")
        return tuple(cloud.extras[name] for name in fields)


def _check_types(path: Path, topics: dict[str, Any], rig: Rig) -> None:
    expected = {rig.lidar_topic: POINTCLOUD2}
    for camera in rig.cameras:
        expected[camera.image_topic] = COMPRESSED_IMAGE if camera.compressed else IMAGE
        expected[camera.info_topic] = CAMERA_INFO
    for topic, msgtype in expected.items():
        if topic in topics and topics[topic].msgtype != msgtype:
            raise InputError(f"{path}: topic {topic} carries {topics[topic].msgtype}, expected {msgtype}")


def _one_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return (text[0] if text else type(error).__name__)[:200]


class BagWriter:
    """Write rosbags messages to a new rosbag2 (storage "sqlite3" or "mcap"); topics are added on first use.

        with BagWriter("out/bag", "mcap") as bag:
            bag.write("/points", make_pointcloud2(buffer, header, typestore=bag.typestore), stamp_ns)
    """

    def __init__(self, path: str | Path, storage: str = "sqlite3", typestore: Any = None):
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugins = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
        if storage not in plugins:
            raise InputError(f"bag storage must be sqlite3 or mcap, not {storage!r}")
        path = Path(path)
        if path.exists():
            raise InputError(f"{path}: exists already; a bag is written to a new folder")
        self.path = path
        self.typestore = typestore or jazzy_typestore()
        self._writer = Writer(path, version=Writer.VERSION_LATEST, storage_plugin=plugins[storage])
        self._writer.open()
        self._connections: dict[str, Any] = {}

    def write(self, topic: str, msg: Any, timestamp_ns: int) -> None:
        """Record `msg` (a typestore message object) on `topic` at receive time `timestamp_ns`."""
        msgtype = msg.__msgtype__
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
            self._connections[topic] = connection
        elif connection.msgtype != msgtype:
            raise InputError(f"topic {topic} carries {connection.msgtype}, not {msgtype}")
        self._writer.write(connection, int(timestamp_ns), self.typestore.serialize_cdr(msg, msgtype))

    def write_all(self, messages: Iterable[tuple[str, Any, int]]) -> None:
        for topic, msg, timestamp in messages:
            self.write(topic, msg, timestamp)

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, kind: Any, *_: Any) -> None:
        if kind is None:
            self.close()
        else:
            # leave no half-written bag: rosbags' abort keeps the storage file without metadata.yaml, a folder
            # that neither opens nor lets a re-run write there
            self._writer.abort()
            shutil.rmtree(self.path, ignore_errors=True)
