"""A small two-camera rig and synthetic frames for the ROS-side tests (bags, node)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import yaml

from epmf_ros.core.geometry import Intrinsics
from epmf_ros.core.rig import load_rig

WIDTH, HEIGHT = 320, 96
K = [[160.0, 0.0, 160.0], [0.0, 160.0, 48.0], [0.0, 0.0, 1.0]]
# LiDAR x forward, y left, z up -> camera x right, y down, z forward; "left" looks along LiDAR +y.
T_FRONT = [0, -1, 0, 0, 0, 0, -1, 0, 1, 0, 0, 0, 0, 0, 0, 1]
T_LEFT = [1, 0, 0, 0, 0, 0, -1, 0, 0, 1, 0, 0, 0, 0, 0, 1]
CAMERAS = {"front": T_FRONT, "left": T_LEFT}


def intrinsics() -> Intrinsics:
    return Intrinsics.from_k(np.array(K), WIDTH, HEIGHT)


def write_rig(folder: Path, model: str | Path = "", **overrides) -> Path:
    """A params-file YAML for the test rig; `overrides` are dotted parameter names."""
    params = {
        "lidar.topic": "/points",
        "lidar.frame_id": "lidar",
        "cameras": list(CAMERAS),
        "model.path": str(model),
        "model.threads": 1,
        "sync.slop": 0.03,
        "sync.camera_timeout": 0.4,
        "output.max_pending": 1,
        "diagnostics.period": 0.5,
        "output.overlay": True,
    }
    for name, T in CAMERAS.items():
        params[f"camera.{name}.image_topic"] = f"/{name}/image"
        params[f"camera.{name}.info_topic"] = f"/{name}/camera_info"
        params[f"camera.{name}.T_cam_lidar"] = [float(v) for v in T]
    params.update(overrides)
    path = folder / "rig.yaml"
    # rcl's params-file parser refuses the anchors PyYAML writes for lists that repeat.
    params = {key: list(value) if isinstance(value, list) else value for key, value in params.items()}
    path.write_text(yaml.safe_dump({"segmenter": {"ros__parameters": params}}))
    return path


def test_rig(folder: Path, model: str | Path = "", **overrides):
    return load_rig(write_rig(folder, model, **overrides))


test_rig.__test__ = False  # a helper, not a test


def points(seed: int, n: int = 3000) -> np.ndarray:
    """N x 4 float32: a ground plane and walls around the car, mostly seen by the two cameras."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(-0.3, 2.0, n)
    distance = rng.uniform(3.0, 30.0, n)
    height = np.where(rng.random(n) < 0.5, -1.7, rng.uniform(-1.5, 2.0, n))
    xyz = np.stack([distance * np.cos(angle), distance * np.sin(angle), height], axis=1)
    intensity = rng.uniform(0, 1, (n, 1))
    return np.hstack([xyz, intensity]).astype(np.float32)


def image(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed + 1000)
    img = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    img[: HEIGHT // 2] = (90, 140, 220)
    img[HEIGHT // 2:] = (80, 80, 80)
    img += rng.integers(0, 30, img.shape, dtype=np.uint8)
    return img


def spin_until(executor, condition, timeout: float) -> bool:
    """Spin a test node's executor until `condition()` holds or `timeout` seconds pass: whether it holds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and not condition():
        executor.spin_once(timeout_sec=0.02)
    return condition()
