"""The pixel of every kept point is a float64 evaluation of P . R . T . x with the contract's rounding, as the
authors compute it; in float32 a point a hair left of a column boundary lands in the next column."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from epmf_ros.core.frame import Frame
from epmf_ros.core.fusion import FusionPipeline, resize_view
from epmf_ros.core.geometry import lidar_to_pixel_matrix
from epmf_ros.core.model_info import InputContract, ModelInfo
from epmf_ros.core.profiles import PROFILES, profile_info
from epmf_ros.core.rig import load_rig

from .conftest import CONFIG

NUSCENES = "nuscenes_n015_1532402927"
# Points within 1e-4 px of a pixel boundary on the shared frames (float64 value, float32 gave the next pixel).
NUSCENES_EDGE_POINTS = {  # camera: (point, u or v in float64 in the resized image, (row, col) in the image)
    "CAM_FRONT_RIGHT": (14661, 647.9999947, (532, 647)),
    "CAM_BACK_LEFT": (765, 833.9999328, (124, 833)),
    "CAM_FRONT_LEFT": (3657, 453.9999565, (453, 507)),
}


def _default_info() -> ModelInfo:
    return replace(profile_info(PROFILES["semantickitti-pmf"]), contract=InputContract())


CONTRACTS = {"semantickitti-pmf": lambda: profile_info(PROFILES["semantickitti-pmf"]),
             "nuscenes-epmf": lambda: profile_info(PROFILES["nuscenes-epmf"]), "default": _default_info}


def _frame(realdata, rig, dataset: str) -> Frame:
    if dataset == "kitti":
        points = np.fromfile(realdata / "kitti_000008" / "velodyne.bin", dtype=np.float32).reshape(-1, 4)
    else:
        points = np.fromfile(realdata / NUSCENES / "LIDAR_TOP.bin", dtype=np.float32).reshape(-1, 5)[:, :4]
    return Frame(points, {camera.name: camera.view(None) for camera in rig.cameras})


def _float64_pixels(points: np.ndarray, view, rounding: str) -> tuple[np.ndarray, np.ndarray]:
    """(row, col) in the image by the authors' arithmetic: float64 P . R . T . [x y z 1], then u / w, v / w."""
    M = lidar_to_pixel_matrix(view.T_cam_lidar, view.intrinsics)
    q = np.c_[points[:, :3].astype(np.float64), np.ones(len(points))] @ M.T
    round_down = np.trunc if rounding == "trunc" else np.floor
    return round_down(q[:, 1] / q[:, 2]).astype(np.int64), round_down(q[:, 0] / q[:, 2]).astype(np.int64)


def _image_pixels(inputs) -> tuple[np.ndarray, np.ndarray]:
    window = inputs.window
    return inputs.pixel // window.width + window.row, inputs.pixel % window.width + window.col


def _pixel_of(inputs, point: int) -> tuple[int, int]:
    """The image (row, col) a view gives one point of the cloud."""
    (where,) = np.flatnonzero(inputs.index == point)
    rows, cols = _image_pixels(inputs)
    return int(rows[where]), int(cols[where])


@pytest.mark.parametrize("contract", sorted(CONTRACTS))
@pytest.mark.parametrize("dataset,rig_file,identity_rectification", [
    ("kitti", "kitti.yaml", False), ("kitti", "kitti.yaml", True), ("nuscenes", "nuscenes.yaml", False)])
def test_every_kept_pixel_is_the_float64_projection(realdata, contract, dataset, rig_file, identity_rectification):
    info = CONTRACTS[contract]()
    rig = load_rig(CONFIG / rig_file)
    if identity_rectification:  # P2 . Tr, the SemanticKITTI odometry calibration the authors use (no R0_rect)
        rig = replace(rig, cameras=tuple(replace(c, intrinsics=replace(c.intrinsics, R=np.eye(3)))
                                         for c in rig.cameras))
    if contract == "nuscenes-epmf" and dataset == "kitti":
        pytest.skip("the nuScenes contract names nuScenes cameras")
    pipeline = FusionPipeline(rig, SimpleNamespace(info=info))
    frame = _frame(realdata, rig, dataset)
    for inputs in pipeline.prepare(frame):
        view = resize_view(frame.views[inputs.camera], pipeline.rules[inputs.camera].resize)
        rows, cols = _float64_pixels(frame.points[inputs.index], view, info.contract.pixel_rounding)
        got_rows, got_cols = _image_pixels(inputs)
        assert np.array_equal(got_rows, rows) and np.array_equal(got_cols, cols), inputs.camera


def test_the_three_nuscenes_edge_points_land_where_float64_puts_them(realdata):
    rig = load_rig(CONFIG / "nuscenes.yaml")
    pipeline = FusionPipeline(rig, SimpleNamespace(info=profile_info(PROFILES["nuscenes-epmf"])))
    inputs = {view.camera: view for view in pipeline.prepare(_frame(realdata, rig, "nuscenes"))}
    for camera, (point, coordinate, pixel) in NUSCENES_EDGE_POINTS.items():
        assert _pixel_of(inputs[camera], point) == pixel, camera
        assert abs(coordinate - np.rint(coordinate)) < 1e-4  # the point is truly a hair off the boundary


def test_kitti_edge_points_under_p2_tr_land_where_float64_puts_them(realdata):
    # u = 639.99996 (float32: 640.0) and v = 267.999993 (float32: 268.0) under the authors' P2 . Tr.
    rig = load_rig(CONFIG / "kitti.yaml")
    rig = replace(rig, cameras=tuple(replace(c, intrinsics=replace(c.intrinsics, R=np.eye(3))) for c in rig.cameras))
    pipeline = FusionPipeline(rig, SimpleNamespace(info=profile_info(PROFILES["semantickitti-pmf"])))
    (view,) = pipeline.prepare(_frame(realdata, rig, "kitti"))
    assert _pixel_of(view, 2552) == (172, 639)
    assert _pixel_of(view, 11472) == (267, 387)
