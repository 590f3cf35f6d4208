"""Random frames at a rig's camera sizes, for the benchmarks (`epmf bench preprocess`, `engine`, `node`): what
the pipeline costs does not depend on what the pixels show, only on how many points land where."""

from __future__ import annotations

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.frame import Frame
from epmf_ros.core.rig import Rig

NUSCENES_SWEEP_POINTS = 34_688  # the shared nuScenes frame's LIDAR_TOP sweep
SIX_CAMERAS = 6  # a rig with this many cameras or more is benchmarked with a nuScenes-like sweep


def beam_sweep(n_points: int, elevations_deg: np.ndarray, height_m: float, seed: int) -> np.ndarray:
    """A spinning LiDAR's geometry: N x 4 float32 (x, y, z, intensity), beams at `elevations_deg`, returns
    3-80 m away or on the ground plane `height_m` below the sensor, whichever is nearer."""
    rng = np.random.default_rng(seed)
    elevation = np.deg2rad(rng.choice(elevations_deg, n_points))
    azimuth = rng.uniform(-np.pi, np.pi, n_points)
    ground = np.where(elevation < -0.02, height_m / np.maximum(np.tan(-elevation), 1e-3), np.inf)
    rng_m = np.minimum(ground, rng.uniform(3.0, 80.0, n_points))
    xyz = np.stack(
        [rng_m * np.cos(elevation) * np.cos(azimuth), rng_m * np.cos(elevation) * np.sin(azimuth),
         rng_m * np.sin(elevation)], axis=1)
    return np.c_[xyz, rng.uniform(0, 1, n_points)].astype(np.float32)


def hdl64_like_scan(n_points: int = 120_000, seed: int = 0) -> np.ndarray:
    """A 64-beam sweep (KITTI's HDL-64E): beams from +2 to -24.9 degrees, the ground 1.73 m below."""
    return beam_sweep(n_points, np.linspace(2.0, -24.9, 64), 1.73, seed)


def nuscenes_like_sweep(n_points: int = NUSCENES_SWEEP_POINTS, seed: int = 0) -> np.ndarray:
    """A 32-beam sweep (nuScenes' HDL-32E): beams from +10.67 to -30.67 degrees, the ground 1.84 m below;
    intensity on nuScenes' 0..255 scale."""
    points = beam_sweep(n_points, np.linspace(10.67, -30.67, 32), 1.84, seed)
    points[:, 3] *= 255
    return points


def rig_sweep(rig: Rig, seed: int) -> np.ndarray:
    """The sweep a rig's benchmark uses: nuScenes-like for a six-camera rig, HDL-64E-like otherwise."""
    return nuscenes_like_sweep(seed=seed) if len(rig.cameras) >= SIX_CAMERAS else hdl64_like_scan(seed=seed)


def random_frame(rig: Rig, seed: int) -> Frame:
    """A frame of random images at every camera's CameraInfo size and the rig's sweep (rig_sweep)."""
    rng = np.random.default_rng(seed)
    views = {}
    for camera in rig.cameras:
        if camera.intrinsics is None:
            raise InputError(f"{rig.source}: camera {camera.name} has no intrinsics to make frames with")
        shape = (camera.intrinsics.height, camera.intrinsics.width, 3)
        views[camera.name] = camera.view(rng.integers(0, 256, shape, dtype=np.uint8))
    return Frame(points=rig_sweep(rig, seed), views=views)
