"""A Frame: one synchronised LiDAR sweep and its camera images as plain arrays, wherever it came from
(DDS, a bag, a dataset folder or the simulator). Everything downstream of `ros/msgs` works on Frames."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from epmf_ros.core.geometry import Intrinsics


@dataclass(frozen=True)
class CameraView:
    """One camera's image (H x W x 3 uint8 RGB) with its calibration: CameraInfo and the rig's extrinsic.
    `image` None is a camera gone silent: its points are still projected, and fused with a blank image."""

    name: str
    image: np.ndarray | None
    intrinsics: Intrinsics
    # 4 x 4, LiDAR frame to camera frame (at the image's stamp when ego poses are known)
    T_cam_lidar: np.ndarray
    rectified: bool = True
    stamp_ns: int = 0


@dataclass(frozen=True)
class Frame:
    """Points are N x 4 float32 (x, y, z, intensity) in the LiDAR frame at `stamp_ns`; a camera of the rig
    absent from `views` has no calibration yet, and its points stay unlabelled. Where each point was carried
    from its own firing time to the stamp (core.deskew), `measured` holds the cloud as the LiDAR gave it,
    for what is published, written or binned by range; the projection uses `points`."""

    points: np.ndarray
    views: dict[str, CameraView] = field(default_factory=dict)
    stamp_ns: int = 0
    measured: np.ndarray | None = None

    @property
    def measured_points(self) -> np.ndarray:
        """The cloud as the LiDAR measured it (N x 4): `measured`, or `points` where nothing was moved."""
        return self.points if self.measured is None else self.measured
