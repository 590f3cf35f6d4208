"""sensor_msgs/CameraInfo <-> epmf_ros.core.geometry.Intrinsics, duck-typed like pointcloud.py."""

from __future__ import annotations

from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.geometry import Intrinsics
from epmf_ros.core.rig import MAX_IMAGE_PIXELS


def from_camera_info(msg: Any, where: str = "CameraInfo", max_pixels: int = MAX_IMAGE_PIXELS) -> Intrinsics:
    """Validated intrinsics. Drivers of uncalibrated or mono cameras leave P or R zero: then P = [K | 0] and
    R = I; an all-zero CameraInfo (or one with no focal length) is an InputError, and so is one whose
    width x height exceeds `max_pixels` (its size would set the size of every buffer after it)."""
    width, height = int(msg.width), int(msg.height)
    if width > 0 and height > 0 and width * height > max_pixels:
        raise InputError(f"{where}: image size {width} x {height} exceeds the limit of {max_pixels} pixels "
                         "(input.max_image_pixels)")
    K, P, R = (_matrix(values, shape, name, where) for values, shape, name in
               ((msg.k, (3, 3), "K"), (msg.p, (3, 4), "P"), (msg.r, (3, 3), "R")))
    if not K.any() and not P.any():
        raise InputError(f"{where}: K and P are all zero (an uncalibrated camera?)")
    if not P.any():
        P = np.hstack([K, np.zeros((3, 1))])
    if not K.any():
        K = P[:, :3].copy()
    if not R.any():
        R = np.eye(3)
    try:
        D = np.asarray(msg.d, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{where}: D is not a list of numbers") from None
    intrinsics = Intrinsics(width=width, height=height, K=K, P=P, R=R, D=D,
                            distortion_model=str(msg.distortion_model))
    intrinsics.validate(where)
    return intrinsics


def _matrix(values: Any, shape: tuple[int, int], name: str, where: str) -> np.ndarray:
    try:
        flat = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {name} is not a list of numbers") from None
    if flat.size != shape[0] * shape[1]:
        raise InputError(f"{where}: {name} has {flat.size} values, expected {shape[0] * shape[1]}")
    return flat.reshape(shape)


def make_camera_info(intrinsics: Intrinsics, header: Any, typestore: Any = None) -> Any:
    """A CameraInfo message (rclpy's, or the rosbags typestore's)."""
    if typestore is None:
        from sensor_msgs.msg import CameraInfo, RegionOfInterest
    else:
        CameraInfo = typestore.types["sensor_msgs/msg/CameraInfo"]
        RegionOfInterest = typestore.types["sensor_msgs/msg/RegionOfInterest"]

    def flat(matrix: np.ndarray) -> Any:
        values = np.asarray(matrix, dtype=np.float64).reshape(-1)
        return values if typestore is not None else values.tolist()

    return CameraInfo(
        header=header, height=intrinsics.height, width=intrinsics.width,
        distortion_model=intrinsics.distortion_model, d=flat(intrinsics.D), k=flat(intrinsics.K),
        r=flat(intrinsics.R), p=flat(intrinsics.P), binning_x=0, binning_y=0,
        roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
    )
