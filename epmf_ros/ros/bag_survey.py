"""What a recorded bag says about the rig that recorded it: its sensor topics, each camera's CameraInfo, the
TF tree (/tf_static and /tf) and the LiDAR's statistics in the cameras' views. `epmf rig from-bag` writes a
rig YAML from it (ros/rig_from_bag.py).

A camera is an Image or CompressedImage topic; its CameraInfo is the camera_info topic of the same namespace
(`/ns/image_raw`, `/ns/image_rect_compressed`, `/ns/image_raw/compressed` -> `/ns/camera_info`), its frame is
the CameraInfo's header.frame_id and its name that frame. Messages are decoded with rosbags only where read.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.geometry import Intrinsics, project_points
from epmf_ros.core.tf_tree import TFTree
from epmf_ros.core.topics import ground_truth_topic
from epmf_ros.ros.bags import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, POINTCLOUD2, open_bag
from epmf_ros.ros.msgs.camera_info import from_camera_info
from epmf_ros.ros.msgs.odometry import ODOMETRY
from epmf_ros.ros.msgs.pointcloud import from_pointcloud2, stamp_ns
from epmf_ros.ros.tf_messages import TF_STATIC_TOPIC, TF_TOPICS, TFMESSAGE, feed

IMAGE_SUFFIXES = ("/image_rect_compressed", "/image_raw_compressed", "/compressed", "/image_raw",
                  "/image_rect", "/image_rect_color", "/image_color", "/image")


@dataclass
class CameraSurvey:
    """One camera topic of the bag and what was found for it (None where it was not)."""

    image_topic: str
    info_topic: str
    compressed: bool
    frame: str | None = None  # the CameraInfo's header.frame_id: where TF is asked
    intrinsics: Intrinsics | None = None
    given_name: str | None = None  # --camera NAME=TOPIC

    @property
    def name(self) -> str:
        """The rig's name of the camera: as given, else its frame, else its topic's namespace; a character
        that a parameter name cannot hold (camera.<name>.image_topic) becomes '_'."""
        name = self.given_name or self.frame or self.info_topic.strip("/").split("/")[0]
        return re.sub(r"[^A-Za-z0-9_]", "_", name.strip("/"))


@dataclass
class BagSurvey:
    """The bag's sensor topics, TF tree and first cloud, as found."""

    path: Path
    lidar_topic: str
    cameras: list[CameraSurvey]
    tree: TFTree = field(default_factory=TFTree)
    lidar_frame: str = ""
    first_cloud_ns: int = 0
    clouds: int = 0
    ego_topic: str = ""
    ego_frame: str = ""  # the Odometry's child frame (the vehicle's), when the bag has one


def info_topic_of(image_topic: str) -> str:
    """The camera_info topic beside an image topic (the image_transport convention)."""
    for suffix in IMAGE_SUFFIXES:
        if image_topic.endswith(suffix):
            image_topic = image_topic[: -len(suffix)]
            if suffix == "/compressed":
                continue  # /ns/image_raw/compressed: the image_raw part goes next
            break
    return f"{image_topic}/camera_info"


def choose_lidar(topics: dict[str, str], wanted: str | None, where: Path) -> str:
    """The LiDAR topic: `wanted`, or the bag's one PointCloud2 topic that is not a ground-truth cloud."""
    clouds = sorted(t for t, kind in topics.items() if kind == POINTCLOUD2)
    if wanted is not None:
        if wanted not in clouds:
            listed = ", ".join(clouds) or "none"
            raise InputError(f"{where}: no PointCloud2 topic {wanted} (clouds: {listed})")
        return wanted
    candidates = [t for t in clouds if not any(ground_truth_topic(other) == t for other in clouds)]
    if len(candidates) != 1:
        listed = ", ".join(candidates) or "none"
        raise InputError(f"{where}: {len(candidates)} LiDAR topics ({listed}): choose one with --lidar-topic")
    return candidates[0]


def choose_cameras(topics: dict[str, str], wanted: dict[str, str] | None, where: Path) -> list[CameraSurvey]:
    """The cameras: `wanted` (name -> image topic, in that order), or every image topic of the bag."""
    images = {t: kind for t, kind in topics.items() if kind in (IMAGE, COMPRESSED_IMAGE)}
    chosen = list(images) if not wanted else list(wanted.values())
    for topic in chosen:
        if topic not in images:
            raise InputError(f"{where}: no Image or CompressedImage topic {topic} "
                             f"(images: {', '.join(sorted(images)) or 'none'})")
    cameras = [CameraSurvey(t, info_topic_of(t), images[t] == COMPRESSED_IMAGE) for t in chosen]
    for camera, name in zip(cameras, wanted or {}, strict=False):
        camera.given_name = name
    return cameras


def survey(path: Path, lidar_topic: str | None = None, cameras: dict[str, str] | None = None) -> BagSurvey:
    """Read the bag's topic list, each camera's first CameraInfo, the TF messages, the first cloud's frame and
    the first Odometry's frames. A bag that does not open, or has no LiDAR or no image topic, is an
    InputError."""
    reader = open_bag(path)
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        found = BagSurvey(path, choose_lidar(topics, lidar_topic, path),
                          choose_cameras(topics, cameras, path))
        by_info = {c.info_topic: c for c in found.cameras}
        wanted = [c for c in reader.connections if c.topic in by_info or c.topic == found.lidar_topic
                  or (c.topic in TF_TOPICS and c.msgtype == TFMESSAGE) or c.msgtype == ODOMETRY]
        found.clouds = sum(c.msgcount for c in reader.connections if c.topic == found.lidar_topic)
        for connection, _, raw in reader.messages(connections=wanted):
            _take(found, connection, reader.deserialize(raw, connection.msgtype), by_info)
        return found
    finally:
        reader.close()


def _take(found: BagSurvey, connection: Any, msg: Any, by_info: dict[str, CameraSurvey]) -> None:
    topic, where = connection.topic, f"{found.path}: {connection.topic}"
    if topic in TF_TOPICS and connection.msgtype == TFMESSAGE:
        feed(found.tree, msg, static=topic == TF_STATIC_TOPIC, where=where)
    elif topic == found.lidar_topic and not found.lidar_frame:
        found.lidar_frame, found.first_cloud_ns = str(msg.header.frame_id), stamp_ns(msg.header)
    elif connection.msgtype == ODOMETRY and not found.ego_topic:
        found.ego_topic, found.ego_frame = topic, str(msg.child_frame_id)
    elif topic in by_info and by_info[topic].intrinsics is None and connection.msgtype == CAMERA_INFO:
        camera = by_info[topic]
        camera.intrinsics = from_camera_info(msg, where)
        camera.frame = str(msg.header.frame_id) or None


@dataclass
class Moments:
    """Running sums of the five LiDAR features (range, x, y, z, intensity), float64."""

    count: int = 0
    total: np.ndarray = field(default_factory=lambda: np.zeros(5))
    squares: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def add(self, features: np.ndarray) -> None:
        self.count += len(features)
        self.total += features.sum(axis=0)
        self.squares += np.square(features).sum(axis=0)

    def mean_std(self) -> tuple[np.ndarray, np.ndarray]:
        mean = self.total / self.count
        return mean, np.sqrt(np.maximum(self.squares / self.count - np.square(mean), 0.0))


def view_features(points: np.ndarray, views: Iterable[tuple[np.ndarray, Intrinsics, bool]],
                  camera_frame: bool, min_depth: float) -> np.ndarray:
    """(range, x, y, z, intensity) of the points inside each camera's image (positive depth), M x 5 float64.

    points: N x 4 (x, y, z, intensity), LiDAR frame, metres. With `camera_frame` the x, y, z of a point are
    in the frame of the camera that sees it (a point seen by two cameras counts once per camera), as the
    contract's camera-frame features are; else the LiDAR's, each point once. Range is from the LiDAR."""
    xyz = points[:, :3].astype(np.float64)
    seen = np.zeros(len(points), dtype=bool)
    rows = []
    for T_cam_lidar, intrinsics, rectified in views:
        p = project_points(xyz, T_cam_lidar, intrinsics, rectified, min_depth)
        inside = p.in_front & (p.u >= 0) & (p.u < intrinsics.width) & (p.v >= 0) & (p.v < intrinsics.height)
        if camera_frame:
            cam = xyz[inside] @ T_cam_lidar[:3, :3].T + T_cam_lidar[:3, 3]
            rows.append(np.column_stack([np.linalg.norm(xyz[inside], axis=1), cam, points[inside, 3]]))
        seen |= inside
    if not camera_frame:
        rows.append(np.column_stack([np.linalg.norm(xyz[seen], axis=1), xyz[seen], points[seen, 3]]))
    return np.concatenate(rows).astype(np.float64) if rows else np.zeros((0, 5))


def lidar_moments(path: Path, topic: str, views: list[tuple[np.ndarray, Intrinsics, bool]],
                  camera_frame: bool, min_depth: float, max_clouds: int | None = None,
                  on_cloud: Callable[[], None] | None = None) -> Moments:
    """The features' running sums over the bag's clouds on `topic` (the first `max_clouds` of them)."""
    moments = Moments()
    reader = open_bag(path)
    try:
        connections = [c for c in reader.connections if c.topic == topic]
        for n, (connection, _, raw) in enumerate(reader.messages(connections=connections)):
            if max_clouds is not None and n >= max_clouds:
                break
            cloud = from_pointcloud2(reader.deserialize(raw, connection.msgtype))
            moments.add(view_features(cloud.points[:, :4], views, camera_frame, min_depth))
            if on_cloud is not None:
                on_cloud()
    finally:
        reader.close()
    return moments
