"""sensor_msgs/CameraInfo <-> epmf_ros.geometry.Intrinsics, duck-typed like pointcloud.py."""

from __future__ import annotations

from typing import Any

import numpy as np

from epmf_ros.errors import InputError
from epmf_ros.geometry import Intrinsics


def from_camera_info(msg: Any, where: str = "CameraInfo") -> Intrinsics:
    """Validated intrinsics. Drivers of uncalibrated or mono cameras leave P or R zero: then P = [K | 0] and
    R = I; an all-zero CameraInfo (or one with no focal length) is an InputError."""
    K = np.asarray(msg.k, dtype=np.float64).reshape(3, 3)
    P = np.asarray(msg.p, dtype=np.float64).reshape(3, 4)
    R = np.asarray(msg.r, dtype=np.float64).reshape(3, 3)
    if not K.any() and not P.any():
        raise InputError(f"{where}: K and P are all zero (an uncalibrated camera?)")
    if not P.any():
        P = np.hstack([K, np.zeros((3, 1))])
    if not K.any():
        K = P[:, :3].copy()
    if not R.any():
        R = np.eye(3)
    intrinsics = Intrinsics(
        width=int(msg.width), height=int(msg.height), K=K, P=P, R=R,
        D=np.asarray(msg.d, dtype=np.float64), distortion_model=str(msg.distortion_model),
    )
    intrinsics.validate(where)
    return intrinsics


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
