"""Simulator frames for the tests: config/synthetic.yaml with its camera scaled down (same field of view) and
a lighter LiDAR, written as a SemanticKITTI-layout folder with the scaled rig beside it."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from epmf_ros.core.rig import load_rig
from epmf_ros.sim.dataset import write_dataset
from epmf_ros.sim.lidar import HDL64E
from epmf_ros.sim.simulate import Simulator

from .conftest import CONFIG


def write_scaled_rig(path: Path, scale: float) -> Path:
    """config/synthetic.yaml with the camera's image `scale` times as large (K and P scaled, no model)."""
    document = yaml.safe_load((CONFIG / "synthetic.yaml").read_text())
    params = document["segmenter"]["ros__parameters"]
    params.get("model", {}).pop("path", None)
    for camera in params["camera"].values():
        intrinsics = camera["intrinsics"]
        intrinsics["width"] = round(intrinsics["width"] * scale)
        intrinsics["height"] = round(intrinsics["height"] * scale)
        for key, columns in (("K", 3), ("P", 4)):
            matrix = np.array(intrinsics[key], dtype=np.float64).reshape(3, columns)
            matrix[:2] *= scale
            intrinsics[key] = matrix.ravel().tolist()
    path.write_text(yaml.safe_dump(document))
    return path


def write_sim_folder(root: Path, frames: int, scale: float = 0.5, seed: int = 11,
                     azimuth_steps: int = 1024) -> Path:
    """`frames` simulator frames in root/sequences/00 and their rig in root/rig.yaml."""
    rig_path = write_scaled_rig(root / "rig.yaml", scale)
    sim = Simulator(load_rig(rig_path), seed=seed, lidar=replace(HDL64E, azimuth_steps=azimuth_steps))
    write_dataset(root, sim, range(frames), progress=False)
    return root
