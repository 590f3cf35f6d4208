"""The frames of `bench-gpu --backend torch`: the shared real frames' geometry, read with numpy and the
standard library alone, and images the bench synthesises. A GPU machine without a package index has Python,
numpy and torch, and no image decoder, PIL or PyYAML.

Each frame's rig is built from its calib.json: the calibration tools/real_frames puts into the camera of
config/semantickitti.yaml for the KITTI frame, and the one config/nuscenes.yaml carries for the nuScenes
sample, its cameras in the authors' order (the contract's). Every other rig value is the parameter table's
default, as those files leave it for what the views depend on (test_bench_gpu checks that the views are the
rig files'). The images are seeded noise at the size the net sees, after the contract's resize: what a view
costs the net does not depend on what its pixels show, and no decoder or resize is needed on the way.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.frame import Frame
from epmf_ros.core.fusion import ModelInputs
from epmf_ros.core.geometry import Intrinsics
from epmf_ros.core.profiles import profile
from epmf_ros.core.rig import Camera, Rig
from epmf_ros.tools.real_frames import KITTI, NUSCENES

KITTI_CAMERA = "image_2"  # the left colour camera, as config/semantickitti.yaml names it


def _calibration(root: Path, name: str) -> tuple[Path, dict]:
    folder = root / name
    if not (folder / "calib.json").is_file():
        raise InputError(f"{folder}: real frame not found (the shared frames lie beside the checkout, "
                         "in ../shared/realdata; --realdata names another folder)")
    return folder, json.loads((folder / "calib.json").read_text())


def _camera(name: str, width: int, height: int, P: np.ndarray, T_cam_lidar: np.ndarray) -> Camera:
    """A rectified camera with projection P (3 x 4); the topics are unused offline."""
    intrinsics = Intrinsics(width=width, height=height, K=P[:, :3], P=P)
    return Camera(name, image_topic="", info_topic="", T_cam_lidar=T_cam_lidar, rectified=True,
                  intrinsics=intrinsics)


def kitti_geometry(root: Path) -> tuple[Rig, Frame]:
    """The KITTI frame's rig (P2, R0_rect, Tr_velo_to_cam: pixel ~ P2 . R0_rect . Tr . [x y z 1]^T, Eq. (1))
    and its scan, the camera's image absent."""
    folder, calib = _calibration(root, KITTI)
    T = np.eye(4)
    T[:3, :3] = np.array(calib["R0_rect"])
    velo = np.eye(4)
    velo[:3] = np.array(calib["Tr_velo_to_cam"])
    camera = _camera(KITTI_CAMERA, int(calib["image_width"]), int(calib["image_height"]),
                     np.array(calib["P2"], dtype=np.float64), T @ velo)
    points = np.fromfile(folder / calib["points_file"], dtype=np.float32).reshape(-1, 4)
    rig = Rig(cameras=(camera,), source=str(folder / "calib.json"))
    return rig, Frame(points, {camera.name: camera.view(None)})


def nuscenes_geometry(root: Path, cameras: Sequence[str]) -> tuple[Rig, Frame]:
    """The nuScenes sample's rig (pixel ~ K . (T_cam_lidar . [x y z 1]^T)[:3], undistorted: P = [K | 0]) with
    `cameras` in that order, and its LIDAR_TOP sweep (x, y, z, intensity), the images absent."""
    folder, calib = _calibration(root, NUSCENES)
    rig_cameras = []
    for name in cameras:
        entry = calib["cameras"][name]
        P = np.c_[np.array(entry["K"], dtype=np.float64), np.zeros(3)]
        rig_cameras.append(_camera(name, int(entry["image_width"]), int(entry["image_height"]), P,
                                   np.array(entry["T_cam_lidar"], dtype=np.float64)))
    points = np.fromfile(folder / calib["points_file"], dtype=np.float32).reshape(-1, 5)[:, :4]
    rig = Rig(cameras=tuple(rig_cameras), source=str(folder / "calib.json"))
    return rig, Frame(points, {camera.name: camera.view(None) for camera in rig.cameras})


def geometry_rig_and_frame(profile_name: str, root: Path) -> tuple[Rig, Frame]:
    """The shared frame an authors' profile is benchmarked on (PMF: KITTI, EPMF: nuScenes), as its rig and
    its points with no images."""
    if profile_name == "semantickitti-pmf":
        return kitti_geometry(root)
    return nuscenes_geometry(root, [camera.name for camera in profile(profile_name).contract.cameras])


def synthesised_images(views: Sequence[ModelInputs], seed: int) -> list[ModelInputs]:
    """The views, each with a seeded uint8 noise image at the size its window lies in (the camera's image as
    the contract resizes it), so that painting its tensor needs no resize."""
    rng = np.random.default_rng(seed)
    out = []
    for view in views:
        image = rng.integers(0, 256, (*view.canvas.image_size, 3), dtype=np.uint8)
        out.append(replace(view, canvas=replace(view.canvas, image=image), blank=False))
    return out
