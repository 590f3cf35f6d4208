"""Hand-made SemanticKITTI-layout frames for the training-side tests: a road, a sidewalk, a wall and a car,
ray-cast analytically from one origin for a 48-beam LiDAR and a 320 x 96 camera looking forward."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

from epmf_ros.core.labels import CLASS_COLORS, LEARNING_MAP, RAW_ID
from epmf_ros.core.rig import load_rig

WIDTH, HEIGHT = 320, 96
K = np.array([[160.0, 0.0, 160.0], [0.0, 160.0, 48.0], [0.0, 0.0, 1.0]])
# LiDAR x forward, y left, z up -> camera x right, y down, z forward.
T_CAM_LIDAR = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], dtype=np.float64)
GROUND_Z = -1.5


def cast(directions: np.ndarray, car: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Hit distance and raw label of each unit ray from the origin (inf and 0 for a miss)."""
    d = directions
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(d[:, 2] < -1e-6, GROUND_Z / d[:, 2], np.inf)
        t_wall = np.where(d[:, 0] > 1e-6, 18.0 / d[:, 0], np.inf)
        lo = np.array([car[0] - 2.0, car[1] - 0.9, GROUND_Z])
        hi = np.array([car[0] + 2.0, car[1] + 0.9, GROUND_Z + 1.5])
        t1, t2 = lo / d, hi / d
        t_near = np.nanmax(np.minimum(t1, t2), axis=1)
        t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    t_car = np.where((t_far >= t_near) & (t_near > 0), t_near, np.inf)
    t = np.stack((t_ground, t_wall, t_car), 1)
    which = t.argmin(1)
    dist = t[np.arange(len(d)), which]
    hit = d * dist[:, None]
    ground = np.where(hit[:, 1] > -2.0, RAW_ID["road"], RAW_ID["sidewalk"])
    label = np.choose(which, [ground, np.full(len(d), RAW_ID["building"]), np.full(len(d), RAW_ID["car"])])
    label = np.where(np.isfinite(dist), label, 0)
    return dist, label.astype(np.uint32)


def lidar_scan(car: tuple[float, float], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    elevation = np.radians(np.linspace(-16.0, 2.0, 48))
    azimuth = np.radians(np.arange(-50.0, 50.0, 0.25))
    el, az = np.meshgrid(elevation, azimuth, indexing="ij")
    d = np.stack((np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), -1).reshape(-1, 3)
    dist, label = cast(d, car)
    keep = np.isfinite(dist) & (dist < 60)
    xyz = d[keep] * dist[keep, None]
    intensity = np.where(label[keep] == RAW_ID["car"], 0.8, 0.3) + rng.normal(0, 0.02, keep.sum())
    points = np.hstack((xyz, intensity[:, None])).astype(np.float32)
    return points, label[keep]


def camera_image(car: tuple[float, float], rng: np.random.Generator) -> np.ndarray:
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH] + 0.5
    rays_cam = np.stack((u.ravel(), v.ravel(), np.ones(u.size)), -1) @ np.linalg.inv(K).T
    rays = rays_cam @ T_CAM_LIDAR[:3, :3]  # camera to LiDAR frame (R^T applied to row vectors)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    dist, label = cast(rays, car)
    lut = {raw: np.array(CLASS_COLORS[LEARNING_MAP[raw]], dtype=np.float64) for raw in np.unique(label)}
    colour = np.zeros((label.size, 3))
    for raw, rgb in lut.items():
        colour[label == raw] = rgb if raw else (120, 170, 230)  # sky
    shade = np.clip(1.2 - np.nan_to_num(dist, posinf=60.0) / 60.0, 0.5, 1.0)[:, None]
    image = colour * shade + rng.normal(0, 6, colour.shape)
    return np.clip(image, 0, 255).astype(np.uint8).reshape(HEIGHT, WIDTH, 3)


def write_folder(root: Path, frames: int = 4, sequences: tuple[str, ...] = ("00",), seed: int = 0) -> Path:
    """A SemanticKITTI-layout folder with calib.txt (P2, Tr) and `frames` frames per sequence."""
    rng = np.random.default_rng(seed)
    for seq in sequences:
        base = root / "sequences" / seq
        for sub in ("velodyne", "labels", "image_2"):
            (base / sub).mkdir(parents=True, exist_ok=True)
        P2 = np.hstack((K, np.zeros((3, 1))))
        (base / "calib.txt").write_text(
            "P2: " + " ".join(f"{v:.12e}" for v in P2.ravel()) + "\n"
            + "Tr: " + " ".join(f"{v:.12e}" for v in T_CAM_LIDAR[:3].ravel()) + "\n")
        for i in range(frames):
            car = (rng.uniform(7.0, 12.0), rng.uniform(-3.0, 3.0))
            points, labels = lidar_scan(car, rng)
            frame_id = f"{i:06d}"
            points.tofile(base / "velodyne" / f"{frame_id}.bin")
            (labels | (np.uint32(i + 1) << np.uint32(16))).astype(np.uint32).tofile(
                base / "labels" / f"{frame_id}.label")
            image = camera_image(car, rng)
            cv2.imwrite(str(base / "image_2" / f"{frame_id}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    return root


def write_rig(path: Path) -> Path:
    """The rig of these frames (calibration as in calib.txt; statistics of the scene)."""
    params = {
        "lidar": {"topic": "/points", "frame_id": "lidar",
                  "normalization": {"mean": [10.0, 9.0, 0.0, -1.2, 0.4], "std": [5.0, 5.0, 4.0, 0.5, 0.2]}},
        "cameras": ["image_2"],
        "camera": {"image_2": {
            "image_topic": "/image", "info_topic": "/info", "T_cam_lidar": T_CAM_LIDAR.ravel().tolist(),
            "intrinsics": {"width": WIDTH, "height": HEIGHT, "K": K.ravel().tolist()}}},
        "crop": {"stride": 32},
    }
    path.write_text(yaml.safe_dump({"segmenter": {"ros__parameters": params}}))
    return path


def rig(tmp_path: Path):
    return load_rig(write_rig(tmp_path / "rig.yaml"))
