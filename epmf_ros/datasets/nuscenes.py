"""nuScenes (v1.0-mini, v1.0-trainval) read from its JSON tables with the standard library: scenes, LIDAR_TOP
sweeps, the six cameras with their own timestamps and calibration, ego poses, lidarseg labels.

Layout (the published one):

    <dataroot>/<version>/{scene,sample,sample_data,sensor,calibrated_sensor,ego_pose,...}.json
    <dataroot>/samples/LIDAR_TOP/*.pcd.bin      keyframe sweeps, float32 x, y, z, intensity, ring per point
    <dataroot>/sweeps/LIDAR_TOP/*.pcd.bin       the sweeps between keyframes (no labels)
    <dataroot>/samples/CAM_*/*.jpg, sweeps/CAM_*/*.jpg
    <dataroot>/lidarseg/<version>/<token>_lidarseg.bin   uint8 raw lidarseg id per point of a keyframe sweep
    <dataroot>/<version>/lidarseg.json          keyframe LiDAR sample_data token -> that file

Why not nuscenes-devkit: it pulls in matplotlib, shapely, opencv, scikit-learn, pyquaternion and more at
pinned versions that fight this package's, and loads every table with reverse indices, for the few joins a
converter needs (sample_data -> calibrated_sensor -> sensor, sample_data -> ego_pose, scene -> samples).

Transforms: calibrated_sensor and ego_pose hold a translation and a quaternion [w, x, y, z] (the devkit's
order); `T_ego_sensor` and `pose` (ego to global) are 4 x 4. Timestamps are microseconds.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.image_files import DEFAULT_MAX_PIXELS, read_image
from epmf_ros.core.ego_motion import compensated, pose_matrix
from epmf_ros.core.frame import CameraView, Frame
from epmf_ros.core.geometry import Intrinsics

VERSIONS = ("v1.0-mini", "v1.0-trainval", "v1.0-test")
TABLES = ("scene", "sample", "sample_data", "sensor", "calibrated_sensor", "ego_pose")
LIDAR = "LIDAR_TOP"
CAMERAS = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")
POINT_COLUMNS = 5  # x, y, z, intensity, ring index


def xyzw(wxyz: list[float]) -> np.ndarray:
    """The devkit's [w, x, y, z] quaternion as [x, y, z, w] (ROS's order)."""
    w, x, y, z = (float(v) for v in wxyz)
    return np.array([x, y, z, w])


@dataclass(frozen=True)
class SensorData:
    """One sample_data record joined with its sensor, calibration and ego pose."""

    token: str
    channel: str
    timestamp_us: int
    path: Path
    is_key_frame: bool
    T_ego_sensor: np.ndarray  # 4 x 4, sensor to ego
    pose: np.ndarray  # 4 x 4, ego to global, at this record's timestamp
    translation: np.ndarray  # ego pose translation, global frame
    rotation_xyzw: np.ndarray  # ego pose orientation
    K: np.ndarray | None  # 3 x 3 for cameras
    width: int = 0
    height: int = 0

    @property
    def stamp_ns(self) -> int:
        return self.timestamp_us * 1000

    def intrinsics(self) -> Intrinsics:
        """Undistorted images: P = [K | 0], R = I."""
        return Intrinsics.from_k(self.K, self.width, self.height)


@dataclass(frozen=True)
class Keyframe:
    """A LiDAR sweep, the camera records fused with it and its lidarseg file (None: not labelled)."""

    lidar: SensorData
    cameras: dict[str, SensorData]
    labels: Path | None
    scene: str


class NuScenes:
    """The tables of one version under a dataroot, indexed for the joins the converter and eval make."""

    def __init__(self, dataroot: str | Path, version: str | None = "v1.0-mini"):
        """`version` None: the only one the dataroot holds."""
        self.root = Path(dataroot)
        if version is not None and version not in VERSIONS:
            raise InputError(f"--version must be one of {', '.join(VERSIONS)}, got {version!r}")
        if not self.root.is_dir():
            raise InputError(f"{self.root}: nuScenes dataroot not found")
        self.version = version = version or find_version(self.root)
        folder = self.root / version
        if not folder.is_dir():
            raise InputError(f"{self.root}: no {version}/ folder of tables (is this a nuScenes dataroot?)")
        tables = {name: self._table(folder / f"{name}.json") for name in TABLES}
        self.scenes = {s["name"]: s for s in tables["scene"]}
        self.samples = {s["token"]: s for s in tables["sample"]}
        self.sample_data = {s["token"]: s for s in tables["sample_data"]}
        self.sensors = {s["token"]: s for s in tables["sensor"]}
        self.calibrations = {s["token"]: s for s in tables["calibrated_sensor"]}
        self.ego_poses = {s["token"]: s for s in tables["ego_pose"]}
        lidarseg = folder / "lidarseg.json"
        self.lidarseg = {r["sample_data_token"]: r["filename"] for r in self._table(lidarseg)} \
            if lidarseg.is_file() else {}
        self._by_sample: dict[str, dict[str, str]] = {}  # sample -> channel -> keyframe sample_data token
        for record in tables["sample_data"]:
            if record.get("is_key_frame"):
                channels = self._by_sample.setdefault(record["sample_token"], {})
                channels[self._channel(record)] = record["token"]

    @staticmethod
    def _table(path: Path) -> list[dict]:
        if not path.is_file():
            raise InputError(f"{path}: table missing")
        try:
            table = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise InputError(f"{path}: not valid JSON ({error})") from None
        if not isinstance(table, list):
            raise InputError(f"{path}: expected a list of records")
        return table

    def _channel(self, record: dict) -> str:
        try:
            calibration = self.calibrations[record["calibrated_sensor_token"]]
            return self.sensors[calibration["sensor_token"]]["channel"]
        except KeyError as error:
            raise InputError(f"sample_data {record.get('token')}: dangling token {error}") from None

    def scene(self, name: str) -> dict:
        if name not in self.scenes:
            names = ", ".join(sorted(self.scenes)[:8]) + (" ..." if len(self.scenes) > 8 else "")
            raise InputError(f"{self.root}/{self.version}: no scene {name!r} (scenes: {names})")
        return self.scenes[name]

    def record(self, token: str) -> SensorData:
        """A sample_data record joined with its sensor, calibration and ego pose."""
        try:
            record = self.sample_data[token]
            calibration = self.calibrations[record["calibrated_sensor_token"]]
            ego = self.ego_poses[record["ego_pose_token"]]
        except KeyError as error:
            raise InputError(f"{self.version}: sample_data {token}: dangling token {error}") from None
        K = calibration.get("camera_intrinsic") or None
        translation = np.array(ego["translation"], dtype=np.float64)
        rotation = xyzw(ego["rotation"])
        return SensorData(
            token=token, channel=self._channel(record), timestamp_us=int(record["timestamp"]),
            path=self.root / record["filename"], is_key_frame=bool(record.get("is_key_frame")),
            T_ego_sensor=pose_matrix(calibration["translation"], xyzw(calibration["rotation"])),
            pose=pose_matrix(translation, rotation), translation=translation, rotation_xyzw=rotation,
            K=None if K is None else np.array(K, dtype=np.float64).reshape(3, 3),
            width=int(record.get("width") or 0), height=int(record.get("height") or 0),
        )

    def sample_tokens(self, scene_name: str) -> list[str]:
        """The scene's samples (keyframes) in time order."""
        token, tokens = self.scene(scene_name)["first_sample_token"], []
        while token:
            if token not in self.samples:
                raise InputError(f"{self.version}: scene {scene_name}: sample {token} not in sample.json")
            tokens.append(token)
            token = self.samples[token]["next"]
        return tokens

    def keyframes(self, scene_name: str, cameras: tuple[str, ...] = CAMERAS) -> Iterator[Keyframe]:
        """Each sample's LIDAR_TOP sweep with the sample's keyframe images of `cameras`."""
        for sample in self.sample_tokens(scene_name):
            channels = self._by_sample.get(sample, {})
            if LIDAR not in channels:
                raise InputError(f"{self.version}: sample {sample} of {scene_name} has no {LIDAR} keyframe")
            lidar = self.record(channels[LIDAR])
            views = {name: self.record(channels[name]) for name in cameras if name in channels}
            yield Keyframe(lidar, views, self.labels_path(lidar.token), scene_name)

    def channel_records(self, scene_name: str, channel: str, sweeps: bool) -> list[str]:
        """sample_data tokens of one channel through the scene, in time order: the keyframes, or (sweeps)
        every record from the first keyframe's to the last one's, following `next`."""
        samples = self.sample_tokens(scene_name)
        first = self._by_sample.get(samples[0], {}).get(channel)
        last = self._by_sample.get(samples[-1], {}).get(channel)
        if first is None:
            return []
        if not sweeps:
            return [t for s in samples if (t := self._by_sample.get(s, {}).get(channel))]
        tokens, token = [], first
        while token:
            tokens.append(token)
            if token == last:
                break
            token = self.sample_data[token]["next"]
        return tokens

    def labels_path(self, lidar_token: str) -> Path | None:
        filename = self.lidarseg.get(lidar_token)
        return self.root / filename if filename else None


def read_points(path: Path) -> np.ndarray:
    """A .pcd.bin sweep: N x 5 float32 (x, y, z, intensity 0..255, ring index)."""
    if not path.is_file():
        raise InputError(f"{path}: sweep file missing")
    data = np.fromfile(path, dtype=np.float32)
    if data.size % POINT_COLUMNS:
        raise InputError(f"{path}: {data.size} float32 values are not rows of 5 "
                         "(x, y, z, intensity, ring): truncated?")
    return data.reshape(-1, POINT_COLUMNS)


def read_labels(path: Path, n_points: int) -> np.ndarray:
    """A lidarseg .bin: one uint8 raw category index per point of the sweep."""
    if not path.is_file():
        raise InputError(f"{path}: lidarseg file missing")
    labels = np.fromfile(path, dtype=np.uint8)
    if len(labels) != n_points:
        raise InputError(f"{path}: {len(labels)} labels for a sweep of {n_points} points")
    return labels


def static_extrinsic(lidar: SensorData, camera: SensorData) -> np.ndarray:
    """T_cam_lidar without ego motion: camera <- ego <- LiDAR through the calibration alone."""
    return np.linalg.inv(camera.T_ego_sensor) @ lidar.T_ego_sensor


def camera_extrinsic(lidar: SensorData, camera: SensorData) -> np.ndarray:
    """T_cam_lidar at the camera's timestamp: the devkit's chain through the global frame with the ego pose
    at each sensor's time (AUTHORS-CHECKPOINTS.md section 3), by the same function the bag path uses."""
    return compensated(static_extrinsic(lidar, camera), lidar.T_ego_sensor, lidar.pose, camera.pose)




def load_frame(keyframe: Keyframe, cameras: tuple[str, ...], max_pixels: int = DEFAULT_MAX_PIXELS) -> Frame:
    """The keyframe as the pipeline's Frame: x, y, z, intensity, and each camera's view with its own stamp
    and its ego-motion-compensated extrinsic; images over `max_pixels` (the rig's input.max_image_pixels)
    are refused before they are decoded."""
    points = read_points(keyframe.lidar.path)[:, :4]
    views = {}
    for name in cameras:
        record = keyframe.cameras.get(name)
        if record is None:
            continue
        image = read_image(record.path, max_pixels)
        intrinsics = Intrinsics.from_k(record.K, image.shape[1], image.shape[0])
        views[name] = CameraView(name, image, intrinsics, camera_extrinsic(keyframe.lidar, record), True,
                                 record.stamp_ns)
    return Frame(points=np.ascontiguousarray(points), views=views, stamp_ns=keyframe.lidar.stamp_ns)


def is_dataroot(path: str | Path) -> bool:
    """A folder holding a nuScenes version's tables (what `epmf eval --dataset` tells apart from KITTI)."""
    return any((Path(path) / version / "sample_data.json").is_file() for version in VERSIONS)


def find_version(path: str | Path) -> str:
    """The version a dataroot holds, when there is only one."""
    found = [v for v in VERSIONS if (Path(path) / v / "sample_data.json").is_file()]
    if len(found) != 1:
        raise InputError(f"{path}: holds nuScenes versions {', '.join(found) or 'none'}; give --version")
    return found[0]
