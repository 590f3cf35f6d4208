"""Ego-motion compensation of the LiDAR-to-camera transform, in plain numpy.

A spinning LiDAR and the cameras do not sample the world at the same instant (nuScenes' cameras fire as the
sweep passes them, up to ~50 ms from the sweep's stamp); at 20 m/s the car moves a metre in that time. With
the vehicle's pose W(t) = T_world_ego(t) at both stamps, a LiDAR point is carried through the world frame to
where the camera saw it, as the nuScenes devkit and the EPMF authors' loader chain it:

    T_cam_lidar(t_cam, t_lidar) = T_cam_ego . W(t_cam)^-1 . W(t_lidar) . T_ego_lidar
                                = T_cam_lidar . T_ego_lidar^-1 . W(t_cam)^-1 . W(t_lidar) . T_ego_lidar

where the static T_cam_lidar = T_cam_ego . T_ego_lidar is the rig's extrinsic and T_ego_lidar the LiDAR's
mounting on the vehicle frame the poses are of (identity when the poses are the LiDAR's own).
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

MAX_GAP_NS = 500_000_000  # poses further apart than this are not interpolated between


def quaternion_to_matrix(quaternion_xyzw: Sequence[float]) -> np.ndarray:
    """3 x 3 rotation matrix of a quaternion [x, y, z, w] (normalised first)."""
    x, y, z, w = np.asarray(quaternion_xyzw, dtype=np.float64) / np.linalg.norm(quaternion_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose_matrix(translation: Sequence[float], quaternion_xyzw: Sequence[float]) -> np.ndarray:
    """4 x 4 rigid transform from a translation and a unit quaternion [x, y, z, w]."""
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix(quaternion_xyzw)
    T[:3, 3] = translation
    return T


def matrix_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion [x, y, z, w] (w >= 0) of a 3 x 3 rotation matrix."""
    m = np.asarray(R, dtype=np.float64)
    trace = np.trace(m)
    # Shepperd's method: divide by the largest of the four candidates, so no root of a small number
    candidates = [trace, m[0, 0], m[1, 1], m[2, 2]]
    k = int(np.argmax(candidates))
    if k == 0:
        s = 2 * np.sqrt(1 + trace)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    else:
        i, j, n = k - 1, k % 3, (k + 1) % 3
        s = 2 * np.sqrt(1 + m[i, i] - m[j, j] - m[n, n])
        q = [0.0, 0.0, 0.0, (m[n, j] - m[j, n]) / s]
        q[i], q[j], q[n] = s / 4, (m[j, i] + m[i, j]) / s, (m[n, i] + m[i, n]) / s
    q = np.array(q)
    return q if q[3] >= 0 else -q


def interpolate(T0: np.ndarray, T1: np.ndarray, fraction: float) -> np.ndarray:
    """The pose `fraction` of the way from T0 to T1: translation linear, rotation by slerp."""
    if fraction == 0.0:
        return np.array(T0, dtype=np.float64)
    if fraction == 1.0:
        return np.array(T1, dtype=np.float64)
    q0, q1 = matrix_quaternion(T0[:3, :3]), matrix_quaternion(T1[:3, :3])
    dot = float(q0 @ q1)
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:  # nearly the same rotation: slerp's sine would vanish
        q = q0 + fraction * (q1 - q0)
    else:
        angle = np.arccos(dot)
        q = (np.sin((1 - fraction) * angle) * q0 + np.sin(fraction * angle) * q1) / np.sin(angle)
    return pose_matrix((1 - fraction) * T0[:3, 3] + fraction * T1[:3, 3], q)


class PoseSamples(NamedTuple):
    """Vehicle poses (K x 4 x 4, vehicle to world) at K increasing stamps (int64 ns): what a pose source
    (Odometry through the synchroniser, a TF tree) gives for the span of one sweep."""

    stamps_ns: np.ndarray
    poses: np.ndarray

    def at(self, stamp_ns: int) -> np.ndarray | None:
        """The pose at `stamp_ns`, interpolated; None outside the samples (no extrapolation)."""
        stamps = self.stamps_ns
        if len(stamps) == 0 or not stamps[0] <= stamp_ns <= stamps[-1]:
            return None
        k = int(np.searchsorted(stamps, stamp_ns, side="right")) - 1
        if k == len(stamps) - 1:
            return np.array(self.poses[k], dtype=np.float64)
        fraction = (stamp_ns - stamps[k]) / (stamps[k + 1] - stamps[k])
        return interpolate(self.poses[k], self.poses[k + 1], float(fraction))


class PoseBuffer:
    """Timestamped vehicle poses (4 x 4, vehicle to world), bounded, looked up by interpolation."""

    def __init__(self, capacity: int = 1000):
        self.capacity = capacity
        self.stamps: list[int] = []
        self.poses: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.stamps)

    @property
    def newest_ns(self) -> int | None:
        return self.stamps[-1] if self.stamps else None

    def add(self, stamp_ns: int, pose: np.ndarray) -> None:
        at = bisect.bisect_left(self.stamps, stamp_ns)
        if at < len(self.stamps) and self.stamps[at] == stamp_ns:
            self.poses[at] = pose  # a repeated stamp: the latest message wins
            return
        self.stamps.insert(at, stamp_ns)
        self.poses.insert(at, pose)
        if len(self.stamps) > self.capacity:
            del self.stamps[0], self.poses[0]

    def at(self, stamp_ns: int) -> np.ndarray | None:
        """The pose at `stamp_ns`: exact, or interpolated between the two around it; None outside them
        (no extrapolation: an uncompensated transform is safer than a guessed one)."""
        at = bisect.bisect_left(self.stamps, stamp_ns)
        if at < len(self.stamps) and self.stamps[at] == stamp_ns:
            return self.poses[at]
        if at == 0 or at == len(self.stamps):
            return None
        t0, t1 = self.stamps[at - 1], self.stamps[at]
        if t1 - t0 > MAX_GAP_NS:
            return None
        return interpolate(self.poses[at - 1], self.poses[at], (stamp_ns - t0) / (t1 - t0))

    def samples(self, start_ns: int, end_ns: int) -> PoseSamples:
        """The poses over [start_ns, end_ns], with the one before and the one after it (to interpolate
        from); empty where the buffer holds none there."""
        first = max(bisect.bisect_right(self.stamps, start_ns) - 1, 0)
        last = min(bisect.bisect_left(self.stamps, end_ns) + 1, len(self.stamps))
        stamps = np.array(self.stamps[first:last], dtype=np.int64)
        poses = np.array(self.poses[first:last], dtype=np.float64).reshape(-1, 4, 4)
        return PoseSamples(stamps, poses)

    def prune(self, before_ns: int) -> None:
        """Forget poses older than `before_ns`, keeping the one just before it (to interpolate from)."""
        keep = max(0, bisect.bisect_left(self.stamps, before_ns) - 1)
        if keep:
            del self.stamps[:keep], self.poses[:keep]

    def clear(self) -> None:
        self.stamps.clear()
        self.poses.clear()


def compensated(T_cam_lidar: np.ndarray, T_ego_lidar: np.ndarray, pose_lidar: np.ndarray,
                pose_camera: np.ndarray) -> np.ndarray:
    """The LiDAR-to-camera transform at the camera's stamp (module docstring): static extrinsic, the
    LiDAR's mounting, and the vehicle poses at the LiDAR's and the camera's stamps."""
    ego_to_lidar = np.linalg.inv(T_ego_lidar)
    motion = np.linalg.inv(pose_camera) @ pose_lidar  # ego(t_lidar) -> world -> ego(t_cam)
    return T_cam_lidar @ ego_to_lidar @ motion @ T_ego_lidar

