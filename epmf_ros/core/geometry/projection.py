"""Projection models: where LiDAR points land in one camera, through P . R . T (Eq. 1) for a rectified image
or without distortion to apply, through K and OpenCV's lens distortion otherwise.

OpenCV loads on the first projection, not with the package: what only reads intrinsics, windows or keep
rules (the frame, a torch route) imports the geometry without it. Where OpenCV is not installed at all (the
torch bench on a GPU machine without a package index, tools/bench_gpu_torch), the undistorted projection is
the same sums in numpy; distortion still needs OpenCV.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from epmf_ros.core.geometry.float64_rows import Scratch, xyz_float64
from epmf_ros.core.geometry.intrinsics import Intrinsics


@dataclass(frozen=True)
class Projection:
    """Where each point lands in one camera: u (column), v (row), camera depth, and depth > min_depth."""

    u: np.ndarray
    v: np.ndarray
    depth: np.ndarray
    in_front: np.ndarray


@dataclass(frozen=True)
class ViewPoints:
    """Some points of the cloud and where they land in one camera: `index` ascending into the cloud, u
    (column) and v (row) in float64 per index. What view_geometry works on: the points in front of the
    camera, then those the keep rule keeps, never arrays over the whole cloud."""

    index: np.ndarray
    u: np.ndarray
    v: np.ndarray

    def where(self, mask: np.ndarray) -> ViewPoints:
        """The points where `mask` (one bool per index) holds."""
        index = np.flatnonzero(mask)
        return ViewPoints(self.index.take(index), self.u.take(index), self.v.take(index))


def _cv2():
    """OpenCV, imported on first use (see the module's docstring)."""
    import cv2

    return cv2


@lru_cache(maxsize=1)
def _has_cv2() -> bool:
    try:
        _cv2()
    except ImportError:
        return False
    return True


def _affine(source: np.ndarray, M: np.ndarray, dst: np.ndarray | None) -> np.ndarray:
    """M (3 x 4) applied to each row (x, y, z, 1) of the N x 3 float64 `source`, into `dst` if given. Without
    OpenCV the same sums in numpy: OpenCV's fused multiply-adds round differently, in the last place of a
    float64 (1e-16 of a coordinate), which leaves every pixel of the shared frames' points as it was."""
    if _has_cv2():
        pixels = None if dst is None else dst.reshape(-1, 1, 3)
        return _cv2().transform(source.reshape(-1, 1, 3), M, dst=pixels)
    out = np.empty((len(source), 3)) if dst is None else dst.reshape(-1, 3)
    np.multiply(source[:, 0:1], M[:, 0], out=out)
    for k in (1, 2):
        out += source[:, k:k + 1] * M[:, k]
    out += M[:, 3]
    return out


def homogeneous(matrix: np.ndarray) -> np.ndarray:
    """A 3x3 rotation or 3x4 transform expanded to 4x4 (the paper's R with R(4,4) = 1)."""
    out = np.eye(4)
    rows, cols = matrix.shape
    out[:rows, :cols] = matrix
    return out


def lidar_to_pixel_matrix(T_cam_lidar: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """P . R_rect . T_cam_lidar as one 3x4 matrix (Eq. 1)."""
    return intrinsics.P @ homogeneous(intrinsics.R) @ T_cam_lidar


def _homogeneous_pixels(xyz: np.ndarray, T_cam_lidar: np.ndarray, intrinsics: Intrinsics, rectified: bool,
                        out: np.ndarray | None = None) -> np.ndarray:
    """N x 3 float64 (u w, v w, w) of a camera without distortion to apply (Eq. 1), into `out` if given."""
    M = lidar_to_pixel_matrix(T_cam_lidar, intrinsics) if rectified else intrinsics.K @ T_cam_lidar[:3]
    # One fused affine transform per point (OpenCV): no copy beyond x, y, z and no BLAS threads.
    # In float64, as the authors compute it: float32's relative error (~1e-7, 1e-4 px) moves a point that
    # lies a hair left of a pixel boundary into the next pixel (three points of the shared nuScenes frame).
    # Only x, y, z are converted: OpenCV's transform of 4-channel float64 was 4x slower than of 3.
    ready = xyz.dtype == np.float64 and xyz.shape[1] == 3 and xyz.flags.c_contiguous
    source = xyz if ready else xyz_float64(xyz)
    return _affine(source, M, out).reshape(-1, 3)  # Eq. (1)


def _undistorted(rectified: bool, intrinsics: Intrinsics) -> bool:
    return rectified or not np.any(intrinsics.D)


def project_points(
    xyz: np.ndarray,
    T_cam_lidar: np.ndarray,
    intrinsics: Intrinsics,
    rectified: bool = True,
    min_depth: float = 0.1,
) -> Projection:
    """Project LiDAR points (N x 3, or N x C with x, y, z first; LiDAR frame) into one camera image.

    A rectified image uses pixel ~ P . R . T . [x y z 1]^T (Eq. 1). An image that is not rectified is
    projected through K and the lens distortion D, which is what its pixels really show.
    """
    xyz = np.asarray(xyz)
    if not _undistorted(rectified, intrinsics):
        return _project_distorted(xyz, T_cam_lidar, intrinsics, min_depth)
    p = _homogeneous_pixels(xyz, T_cam_lidar, intrinsics, rectified)
    depth = p[:, 2]
    in_front = depth > min_depth
    front = _divide(p, np.flatnonzero(in_front))
    u = np.full(len(depth), np.nan)
    v = np.full(len(depth), np.nan)
    u[front.index] = front.u
    v[front.index] = front.v
    return Projection(u=u, v=v, depth=depth, in_front=in_front)


def _divide(p: np.ndarray, front: np.ndarray) -> ViewPoints:
    """u = u w / w and v = v w / w of the points `front` (as u w * (1 / w)): only where the point is in
    front, most of a 360-degree sweep being behind any one camera."""
    # Gathers from the columns as views (a strided array's take copies the whole column first).
    inverse = 1.0 / p[:, 2][front]
    return ViewPoints(front, p[:, 0][front] * inverse, p[:, 1][front] * inverse)


def project_front(
    xyz: np.ndarray,
    T_cam_lidar: np.ndarray,
    intrinsics: Intrinsics,
    rectified: bool = True,
    min_depth: float = 0.1,
    scratch: Scratch | None = None,
) -> ViewPoints:
    """project_points' u and v of the points in front of the camera (depth > min_depth), bit for bit, and
    nothing of the others; the projection of every point goes into `scratch`'s memory if given."""
    xyz = np.asarray(xyz)
    if not _undistorted(rectified, intrinsics):
        projection = _project_distorted(xyz, T_cam_lidar, intrinsics, min_depth)
        front = np.flatnonzero(projection.in_front)
        return ViewPoints(front, projection.u[front], projection.v[front])
    out = None if scratch is None else scratch.array("projection", len(xyz))
    p = _homogeneous_pixels(xyz, T_cam_lidar, intrinsics, rectified, out)
    return _divide(p, np.flatnonzero(p[:, 2] > min_depth))


def _project_distorted(
    xyz: np.ndarray, T_cam_lidar: np.ndarray, intrinsics: Intrinsics, min_depth: float
) -> Projection:
    cam = xyz[:, :3] @ T_cam_lidar[:3, :3].T + T_cam_lidar[:3, 3]
    depth = cam[:, 2]
    in_front = depth > min_depth
    u = np.full(len(xyz), np.nan)
    v = np.full(len(xyz), np.nan)
    front = cam[in_front]
    if len(front):
        # Far off-axis rays fold back inside the image under polynomial distortion; beyond the
        # undistorted image border the model is not valid, so such points are not projected.
        x, y = front[:, 0] / front[:, 2], front[:, 1] / front[:, 2]
        K = intrinsics.K
        margin = 0.25
        x_lim = (np.array([-K[0, 2], intrinsics.width - K[0, 2]]) / K[0, 0]) * (1 + margin)
        y_lim = (np.array([-K[1, 2], intrinsics.height - K[1, 2]]) / K[1, 1]) * (1 + margin)
        valid = (x > x_lim[0]) & (x < x_lim[1]) & (y > y_lim[0]) & (y < y_lim[1])
        pts = _distorted_pixels(front, K, intrinsics)
        idx = np.flatnonzero(in_front)
        u[idx[valid]] = pts[valid, 0]
        v[idx[valid]] = pts[valid, 1]
        in_front = in_front.copy()
        in_front[idx[~valid]] = False
    return Projection(u=u, v=v, depth=depth, in_front=in_front)


def _distorted_pixels(front: np.ndarray, K: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """k x 2 pixels of points in the camera frame through K and D (OpenCV's fisheye model for equidistant)."""
    cv2 = _cv2()
    if intrinsics.distortion_model == "equidistant":
        pts, _ = cv2.fisheye.projectPoints(
            front.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, intrinsics.D[:4].astype(np.float64)
        )
    else:
        pts, _ = cv2.projectPoints(front, np.zeros(3), np.zeros(3), K, intrinsics.D.astype(np.float64))
    return pts.reshape(-1, 2)
