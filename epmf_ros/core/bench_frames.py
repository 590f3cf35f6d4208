"""Random frames at a rig's camera sizes, for the benchmarks (`epmf bench engine`, `epmf bench node`): what
the pipeline costs does not depend on what the pixels show, only on how many points land where."""

from __future__ import annotations

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.frame import Frame
from epmf_ros.core.rig import Rig


def hdl64_like_scan(n_points: int = 120_000, seed: int = 0) -> np.ndarray:
    """A 64-beam sweep's geometry: beams from +2 to -24.9 degrees, ground returns where beams hit z = -1.73."""
    rng = np.random.default_rng(seed)
    elevation = np.deg2rad(rng.choice(np.linspace(2.0, -24.9, 64), n_points))
    azimuth = rng.uniform(-np.pi, np.pi, n_points)
    ground = np.where(elevation < -0.02, 1.73 / np.maximum(np.tan(-elevation), 1e-3), np.inf)
    rng_m = np.minimum(ground, rng.uniform(3.0, 80.0, n_points))
    xyz = np.stack(
        [rng_m * np.cos(elevation) * np.cos(azimuth), rng_m * np.cos(elevation) * np.sin(azimuth),
         rng_m * np.sin(elevation)], axis=1)
    return np.c_[xyz, rng.uniform(0, 1, n_points)].astype(np.float32)


def random_frame(rig: Rig, seed: int) -> Frame:
    rng = np.random.default_rng(seed)
    views = {}
    for camera in rig.cameras:
        if camera.intrinsics is None:
            raise InputError(f"{rig.source}: camera {camera.name} has no intrinsics to make frames with")
        shape = (camera.intrinsics.height, camera.intrinsics.width, 3)
        views[camera.name] = camera.view(rng.integers(0, 256, shape, dtype=np.uint8))
    return Frame(points=hdl64_like_scan(seed=seed), views=views)
