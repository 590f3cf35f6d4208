"""Small datasets written in each format's real on-disk layout, for the converter and evaluator tests:
SemanticKITTI's binary scans, labels, calib.txt and times.txt; nuScenes' JSON tables, .pcd.bin sweeps with
five float32 columns, lidarseg uint8 files and JPEG images."""

from __future__ import annotations

import json
import shutil
import uuid
from pathlib import Path

import cv2
import numpy as np

from epmf_ros.core.ego_motion import matrix_quaternion, pose_matrix
from epmf_ros.core.labels import LEARNING_MAP, NUSCENES_RAW_LABELS
from epmf_ros.datasets.nuscenes import CAMERAS

# camera frame (x right, y down, z forward) from LiDAR / ego frame (x forward, y left, z up)
LIDAR_TO_CAMERA = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def _line(key: str, matrix: np.ndarray) -> str:
    return f"{key}: " + " ".join(f"{v:.12e}" for v in np.asarray(matrix).ravel())


def kitti_calib(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(P2 3x4, Tr 3x4) of a small camera looking along the LiDAR's x axis, 0.3 m behind it."""
    f = width * 0.6
    P2 = np.array([[f, 0, width / 2, 4.5], [0, f, height / 2, 0.2], [0, 0, 1, 0.003]])
    Tr = np.hstack([LIDAR_TO_CAMERA, [[0.02], [-0.08], [-0.3]]])
    return P2, Tr


def write_kitti_sequence(folder: Path, frames: int = 3, points: int = 500, width: int = 96, height: int = 48,
                         seed: int = 0, labels: bool = True) -> Path:
    """velodyne/, labels/, image_2/ and image_3/ (PNG), calib.txt (P0-P3, Tr) and times.txt."""
    rng = np.random.default_rng(seed)
    for sub in ("velodyne", "labels", "image_2", "image_3"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    P2, Tr = kitti_calib(width, height)
    P3 = P2.copy()
    P3[0, 3] = -P2[0, 0] * 0.54
    lines = [_line("P0", P2), _line("P1", P2), _line("P2", P2), _line("P3", P3), _line("Tr", Tr)]
    (folder / "calib.txt").write_text("\n".join(lines) + "\n")
    raw_ids = np.array(sorted(LEARNING_MAP))
    times = []
    for i in range(frames):
        n = points + 37 * i
        cloud = np.column_stack([rng.uniform(2, 40, n), rng.uniform(-15, 15, n), rng.uniform(-2, 2, n),
                                 rng.uniform(0, 1, n)]).astype("<f4")
        cloud.tofile(folder / "velodyne" / f"{i:06d}.bin")
        if labels:
            label = rng.choice(raw_ids, n).astype("<u4") | (rng.integers(0, 5, n).astype("<u4") << 16)
            label.tofile(folder / "labels" / f"{i:06d}.label")
        for camera in ("image_2", "image_3"):
            image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
            cv2.imwrite(str(folder / camera / f"{i:06d}.png"), image)
        times.append(f"{i * 0.1036 + 0.0004 * i * i:.6e}")
    (folder / "times.txt").write_text("\n".join(times) + "\n")
    return folder


def _token() -> str:
    return uuid.uuid4().hex


def _wxyz(R: np.ndarray) -> list[float]:
    x, y, z, w = matrix_quaternion(R)
    return [float(w), float(x), float(y), float(z)]


def camera_to_ego(yaw_deg: float, height: float = 1.5) -> np.ndarray:
    """A camera at the car's centre looking at `yaw_deg` (0 forward, 90 left)."""
    yaw = np.radians(yaw_deg)
    forward = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([right, [0, 0, -1], forward])
    T[:3, 3] = [0.5 * np.cos(yaw), 0.5 * np.sin(yaw), height]
    return T


CAMERA_YAWS = {"CAM_FRONT": 0, "CAM_FRONT_RIGHT": -55, "CAM_FRONT_LEFT": 55, "CAM_BACK": 180,
               "CAM_BACK_LEFT": 110, "CAM_BACK_RIGHT": -110}
CAMERA_DELAYS_US = {"CAM_FRONT": -35_500, "CAM_FRONT_RIGHT": -27_600, "CAM_FRONT_LEFT": -43_100,
                    "CAM_BACK": -10_400, "CAM_BACK_LEFT": -500, "CAM_BACK_RIGHT": -20_100}


class NuScenesWriter:
    """Builds a dataroot table by table; `finish()` writes the JSON files."""

    def __init__(self, root: Path, version: str = "v1.0-mini", seed: int = 0, width: int = 80, height: int = 45):
        self.root, self.version = root, version
        self.rng = np.random.default_rng(seed)
        self.width, self.height = width, height
        self.tables: dict[str, list[dict]] = {name: [] for name in (
            "scene", "sample", "sample_data", "sensor", "calibrated_sensor", "ego_pose", "log", "lidarseg",
            "category")}
        self.tables["category"] = [{"token": _token(), "name": name, "description": "", "index": index}
                                   for index, name in NUSCENES_RAW_LABELS.items()]
        self.lidar_to_ego = pose_matrix([0.94, 0.0, 1.84], [0.0, 0.0, -0.7071068, 0.7071068])
        self.calibration: dict[str, str] = {}
        for channel in ("LIDAR_TOP", *CAMERAS):
            modality = "lidar" if channel == "LIDAR_TOP" else "camera"
            sensor = {"token": _token(), "channel": channel, "modality": modality}
            self.tables["sensor"].append(sensor)
            if channel == "LIDAR_TOP":
                T, K = self.lidar_to_ego, []
            else:
                T = camera_to_ego(CAMERA_YAWS[channel])
                f = width * 0.8
                K = [[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]]
            record = {"token": _token(), "sensor_token": sensor["token"], "translation": T[:3, 3].tolist(),
                      "rotation": _wxyz(T[:3, :3]), "camera_intrinsic": K}
            self.tables["calibrated_sensor"].append(record)
            self.calibration[channel] = record["token"]
        self.last: dict[str, str] = {}  # channel -> previous sample_data token (prev/next chains)

    def ego(self, timestamp_us: int, speed: float) -> str:
        seconds = (timestamp_us - 1_532_402_927_000_000) / 1e6
        yaw = 0.02 * seconds
        T = pose_matrix([speed * seconds + 400.0, 1100.0 + 0.3 * seconds, 0.0],
                        [0, 0, np.sin(yaw / 2), np.cos(yaw / 2)])
        record = {"token": _token(), "timestamp": timestamp_us, "translation": T[:3, 3].tolist(),
                  "rotation": _wxyz(T[:3, :3])}
        self.tables["ego_pose"].append(record)
        return record["token"]

    def sample_data(self, channel: str, sample: str, timestamp_us: int, key: bool, speed: float,
                    payload: bytes | None = None, labels: bool = True, points: np.ndarray | None = None) -> str:
        token = _token()
        folder = "samples" if key else "sweeps"
        if channel == "LIDAR_TOP":
            name = f"{folder}/LIDAR_TOP/n015-{timestamp_us}__LIDAR_TOP__{timestamp_us}.pcd.bin"
            if points is None:
                n = int(self.rng.integers(300, 400))
                points = np.column_stack([self.rng.uniform(-30, 30, (n, 3)) * [1, 1, 0.1],
                                          self.rng.uniform(0, 255, n), self.rng.integers(0, 32, n)])
            data = np.asarray(points, dtype="<f4").tobytes()
            if key and labels:
                label_name = f"lidarseg/{self.version}/{token}_lidarseg.bin"
                raw = self.rng.choice(np.array(sorted(NUSCENES_RAW_LABELS), dtype=np.uint8), len(points))
                (self.root / label_name).parent.mkdir(parents=True, exist_ok=True)
                raw.astype(np.uint8).tofile(self.root / label_name)
                self.tables["lidarseg"].append({"token": token, "sample_data_token": token, "filename": label_name})
            width = height = 0
            fileformat = "pcd"
        else:
            name = f"{folder}/{channel}/n015-{timestamp_us}__{channel}__{timestamp_us}.jpg"
            if payload is None:
                image = self.rng.integers(0, 256, (self.height, self.width, 3), dtype=np.uint8)
                payload = cv2.imencode(".jpg", image)[1].tobytes()
            data = payload
            height, width = cv2.imdecode(np.frombuffer(payload, np.uint8), cv2.IMREAD_COLOR).shape[:2]
            fileformat = "jpg"
        path = self.root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        prev = self.last.get(channel, "")
        record = {"token": token, "sample_token": sample, "ego_pose_token": self.ego(timestamp_us, speed),
                  "calibrated_sensor_token": self.calibration[channel], "timestamp": timestamp_us,
                  "fileformat": fileformat, "is_key_frame": key, "height": height, "width": width,
                  "filename": name, "prev": prev, "next": ""}
        if prev:
            next(r for r in self.tables["sample_data"] if r["token"] == prev)["next"] = token
        self.last[channel] = token
        self.tables["sample_data"].append(record)
        return token

    def scene(self, name: str, samples: int = 3, sweeps: int = 1, speed: float = 10.0, start_us: int | None = None,
              labels: bool = True) -> None:
        """`samples` keyframes 0.5 s apart, `sweeps` LiDAR and camera sweeps between two keyframes."""
        log = {"token": _token(), "logfile": "n015-2018-07-24-11-22-45+0800", "vehicle": "n015",
               "date_captured": "2018-07-24", "location": "singapore-onenorth"}
        self.tables["log"].append(log)
        start = start_us if start_us is not None else 1_532_402_927_647_951 + 100_000_000 * len(self.tables["scene"])
        self.last = {}
        tokens = [_token() for _ in range(samples)]
        for i, token in enumerate(tokens):
            t = start + i * 500_000
            self.tables["sample"].append({"token": token, "timestamp": t, "scene_token": "",
                                          "prev": tokens[i - 1] if i else "",
                                          "next": tokens[i + 1] if i + 1 < samples else ""})
            self.sample_data("LIDAR_TOP", token, t, True, speed, labels=labels)
            for channel in CAMERAS:
                self.sample_data(channel, token, t + CAMERA_DELAYS_US[channel], True, speed)
            if i + 1 < samples:
                for k in range(1, sweeps + 1):
                    ts = t + k * 500_000 // (sweeps + 1)
                    self.sample_data("LIDAR_TOP", tokens[i + 1], ts, False, speed)
                    for channel in CAMERAS:
                        self.sample_data(channel, tokens[i + 1], ts + CAMERA_DELAYS_US[channel], False, speed)
        scene = {"token": _token(), "log_token": log["token"], "nbr_samples": samples, "name": name,
                 "first_sample_token": tokens[0], "last_sample_token": tokens[-1], "description": "test"}
        for sample in self.tables["sample"]:
            if sample["token"] in tokens:
                sample["scene_token"] = scene["token"]
        self.tables["scene"].append(scene)

    def finish(self) -> Path:
        folder = self.root / self.version
        folder.mkdir(parents=True, exist_ok=True)
        for name, records in self.tables.items():
            (folder / f"{name}.json").write_text(json.dumps(records, indent=1))
        return self.root


def write_nuscenes(root: Path, scenes: int = 1, samples: int = 3, sweeps: int = 1, speed: float = 10.0) -> Path:
    writer = NuScenesWriter(root)
    for k in range(scenes):
        writer.scene(f"scene-{k + 1:04d}", samples, sweeps, speed)
    return writer.finish()


def kitti_from_realdata(frame: Path, folder: Path) -> Path:
    """The realdata KITTI frame as a one-scan SemanticKITTI sequence (object-benchmark calib keys kept)."""
    calib = json.loads((frame / "calib.json").read_text())
    for sub in ("velodyne", "image_2"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    shutil.copy(frame / "velodyne.bin", folder / "velodyne" / "000000.bin")
    shutil.copy(frame / "image_2.png", folder / "image_2" / "000000.png")
    lines = [_line("P2", np.array(calib["P2"])), _line("R0_rect", np.array(calib["R0_rect"])),
             _line("Tr", np.array(calib["Tr_velo_to_cam"]))]
    (folder / "calib.txt").write_text("\n".join(lines) + "\n")
    (folder / "times.txt").write_text("0.000000e+00\n")
    return folder


def nuscenes_from_realdata(frame: Path, root: Path) -> Path:
    """The realdata nuScenes sample as a one-sample v1.0-mini dataroot: its sweep, six JPEGs (bytes as they
    are), calibration (camera to ego = LiDAR to ego . T_cam_lidar^-1) and stamps; the ego poses are all the
    same, so the transform at each camera's stamp is the published T_cam_lidar."""
    calib = json.loads((frame / "calib.json").read_text())
    writer = NuScenesWriter(root)
    lidar_to_ego = np.array(calib["lidar2ego"])
    writer.lidar_to_ego = lidar_to_ego
    for record in writer.tables["calibrated_sensor"]:
        channel = next(s["channel"] for s in writer.tables["sensor"] if s["token"] == record["sensor_token"])
        if channel == "LIDAR_TOP":
            T = lidar_to_ego
        else:
            camera = calib["cameras"][channel]
            T = lidar_to_ego @ np.linalg.inv(np.array(camera["T_cam_lidar"]))
            record["camera_intrinsic"] = camera["K"]
        record["translation"], record["rotation"] = T[:3, 3].tolist(), _wxyz(T[:3, :3])
    sample = _token()
    t_lidar = round(calib["lidar_timestamp_s"] * 1e6)
    writer.tables["sample"].append({"token": sample, "timestamp": t_lidar, "scene_token": "", "prev": "", "next": ""})
    points = np.fromfile(frame / "LIDAR_TOP.bin", dtype="<f4").reshape(-1, 5)
    writer.sample_data("LIDAR_TOP", sample, t_lidar, True, 0.0, labels=False, points=points)
    for channel in CAMERAS:
        camera = calib["cameras"][channel]
        writer.sample_data(channel, sample, round(camera["timestamp_s"] * 1e6), True, 0.0,
                           payload=(frame / camera["image_file"]).read_bytes())
    for pose in writer.tables["ego_pose"]:  # a car standing still
        pose["translation"], pose["rotation"] = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]
    log = {"token": _token(), "logfile": "n015-2018-07-24-11-22-45+0800", "vehicle": "n015",
           "date_captured": "2018-07-24", "location": "singapore-onenorth"}
    writer.tables["log"].append(log)
    writer.tables["scene"].append({"token": _token(), "log_token": log["token"], "nbr_samples": 1,
                                   "name": "scene-real", "first_sample_token": sample, "last_sample_token": sample,
                                   "description": "realdata"})
    return writer.finish()
