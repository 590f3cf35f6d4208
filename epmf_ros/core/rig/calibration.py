"""A rig's calibration read from its parameters: each camera's extrinsics and intrinsics, the LiDAR's
mounting on the vehicle, and the one rigid-transform check every extrinsic and mounting passes.

`check_rigid` is public: whatever else hands the pipeline a transform (a TF lookup) checks it the same way
and says the same words.
"""

from __future__ import annotations

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.ego_motion import pose_matrix
from epmf_ros.core.geometry import Intrinsics
from epmf_ros.core.rig_params import ParamValues

# |R^T R - I| a calibration may carry: a rotation written with 6-7 significant digits stays well within.
ORTHONORMAL_TOLERANCE = 1e-4
LAST_ROW_TOLERANCE = 1e-6


def check_rigid(T: np.ndarray, where: str) -> np.ndarray:
    """`T` itself when it is a 4x4 rigid transform: a proper rotation (orthonormal, determinant +1), a
    translation, last row [0, 0, 0, 1]. Else InputError, one line starting with `where`, saying which."""
    matrix = np.asarray(T, dtype=np.float64)
    if matrix.shape != (4, 4):
        raise InputError(f"{where}: expected a 4x4 matrix, got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise InputError(f"{where}: every value must be finite")
    if not np.allclose(matrix[3], [0, 0, 0, 1], atol=LAST_ROW_TOLERANCE):
        raise InputError(f"{where}: last row must be [0, 0, 0, 1]")
    R = matrix[:3, :3]
    error = float(np.abs(R.T @ R - np.eye(3)).max())
    if error > ORTHONORMAL_TOLERANCE:
        raise InputError(f"{where}: rotation is not orthonormal (|R^T R - I| = {error:.2g})")
    determinant = float(np.linalg.det(R))
    if determinant < 0:  # orthonormal with determinant -1: a mirror, which no mounting can be
        raise InputError(f"{where}: is a reflection (determinant {determinant:.1f}), not a rotation")
    return matrix


def camera_extrinsic(get: ParamValues, name: str) -> np.ndarray:
    """camera.<name>.T_cam_lidar (4x4 row-major), or translation + rotation (a quaternion [x, y, z, w])."""
    key = f"camera.{name}."
    matrix = get.value(key + "T_cam_lidar")
    translation = get.value(key + "translation")
    rotation = get.value(key + "rotation")
    if matrix is not None and (translation is not None or rotation is not None):
        raise InputError(f"{get.source}: {key}T_cam_lidar: give either T_cam_lidar or translation + rotation")
    if matrix is not None:
        if len(matrix) != 16:
            raise InputError(f"{get.source}: {key}T_cam_lidar: expected 16 values (4x4 row-major), "
                             f"got {len(matrix)}")
        T = np.array(matrix, dtype=np.float64).reshape(4, 4)
        return check_rigid(T, f"{get.source}: {key}T_cam_lidar")
    if translation is None or rotation is None:
        raise InputError(f"{get.source}: camera {name}: no extrinsics "
                         "(T_cam_lidar, or translation + rotation)")
    if len(translation) != 3:
        raise InputError(f"{get.source}: {key}translation: expected 3 values, got {len(translation)}")
    if len(rotation) != 4:
        raise InputError(f"{get.source}: {key}rotation: expected a quaternion [x, y, z, w], "
                         f"got {len(rotation)}")
    norm = float(np.linalg.norm(rotation))
    if abs(norm - 1.0) > 1e-3:
        raise InputError(f"{get.source}: {key}rotation: quaternion norm is {norm:.4f}, not 1")
    return check_rigid(pose_matrix(translation, rotation), f"{get.source}: {key}rotation")


def mounting(get: ParamValues, key: str) -> np.ndarray:
    """An optional 4x4 row-major rigid transform such as ego_motion.T_ego_lidar (identity when unset)."""
    T = get.matrix(key, (4, 4))
    return np.eye(4) if T is None else check_rigid(T, f"{get.source}: {key}")


def camera_intrinsics(get: ParamValues, key: str) -> Intrinsics | None:
    """camera.<name>.intrinsics.*: None when none is given; width, height and K or P when any is."""
    width = get.value(key + "width")
    height = get.value(key + "height")
    K = get.matrix(key + "K", (3, 3))
    P = get.matrix(key + "P", (3, 4))
    if width is None and height is None and K is None and P is None:
        return None
    if width is None or height is None or (K is None and P is None):
        raise InputError(f"{get.source}: {key[:-1]}: needs width, height and K or P")
    if K is None:
        K = P[:, :3]
    if P is None:
        P = np.hstack([K, np.zeros((3, 1))])
    R = get.matrix(key + "R", (3, 3))
    intrinsics = Intrinsics(
        width=width,
        height=height,
        K=K,
        P=P,
        R=np.eye(3) if R is None else R,
        D=np.array(get.value(key + "D") or [], dtype=np.float64),
        distortion_model=get.value(key + "distortion_model"),
    )
    intrinsics.validate(f"{get.source}: {key[:-1]}")
    return intrinsics
