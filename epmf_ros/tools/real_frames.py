"""The shared real frames (../shared/realdata: a KITTI and a six-camera nuScenes frame) as Frames for a rig,
for the benchmarks' label-agreement checks. They never go into this repository."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.image_files import read_image
from epmf_ros.core.frame import Frame
from epmf_ros.core.geometry import Intrinsics
from epmf_ros.core.rig import Rig

REALDATA = Path(__file__).resolve().parents[2].parent / "shared" / "realdata"
KITTI = "kitti_000008"
NUSCENES = "nuscenes_n015_1532402927"


def _folder(root: Path, name: str) -> Path:
    folder = root / name
    if not folder.is_dir():
        raise InputError(f"{folder}: real frame not found (the shared frames lie beside the checkout, "
                         "in ../shared/realdata; --realdata names another folder)")
    return folder


def kitti_rig_and_frame(rig: Rig, root: Path = REALDATA) -> tuple[Rig, Frame]:
    """The KITTI frame and the rig with its one camera calibrated as the frame is (P2, R0_rect,
    Tr_velo_to_cam: the object benchmark's image is 1242 x 375, not the odometry sequences' size)."""
    folder = _folder(root, KITTI)
    calib = json.loads((folder / "calib.json").read_text())
    P = np.array(calib["P2"], dtype=np.float64)
    T = np.eye(4)
    T[:3, :3] = np.array(calib["R0_rect"])
    velo = np.eye(4)
    velo[:3] = np.array(calib["Tr_velo_to_cam"])
    intrinsics = Intrinsics(width=int(calib["image_width"]), height=int(calib["image_height"]),
                            K=P[:, :3], P=P)
    camera = replace(rig.cameras[0], intrinsics=intrinsics, T_cam_lidar=T @ velo, rectified=True)
    rig = replace(rig, cameras=(camera,))
    points = np.fromfile(folder / "velodyne.bin", dtype=np.float32).reshape(-1, 4)
    image = read_image(folder / "image_2.png", rig.max_image_pixels)
    return rig, Frame(points, {camera.name: camera.view(image)})


def nuscenes_frame(rig: Rig, root: Path = REALDATA) -> Frame:
    """The nuScenes sample for config/nuscenes.yaml (whose calibration is this sample's)."""
    folder = _folder(root, NUSCENES)
    points = np.fromfile(folder / "LIDAR_TOP.bin", dtype=np.float32).reshape(-1, 5)[:, :4]
    return Frame(points, {c.name: c.view(read_image(folder / f"{c.name}.jpg", rig.max_image_pixels))
                          for c in rig.cameras})
