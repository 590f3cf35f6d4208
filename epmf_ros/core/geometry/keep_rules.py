"""Keep rules (InputContract.keep): which of the points in front of a camera a view keeps: the image's field
of view (CAC's alignment), the authors' SemanticKITTI rule, or their nuScenes horizontal sector."""

from __future__ import annotations

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.geometry.crop_policy import CropPolicy
from epmf_ros.core.geometry.float64_rows import row_products, xyz_float64
from epmf_ros.core.geometry.projection import Projection, ViewPoints


def fov_mask(projection: Projection, width: int, height: int, extend_above: int = 0) -> np.ndarray:
    """CAC's alignment: points inside the camera's horizontal field of view, in the image rows, or up to
    `extend_above` rows above them."""
    with np.errstate(invalid="ignore"):
        return (
            projection.in_front
            & (projection.u >= 0)
            & (projection.u < width)
            & (projection.v >= -extend_above)
            & (projection.v < height)
        )


def keep_mask(points: np.ndarray, projection: Projection, T_cam_lidar: np.ndarray, width: int, height: int,
              policy: CropPolicy) -> np.ndarray:
    """The points a view keeps under the policy's keep rule (InputContract.keep), as a mask over the
    cloud."""
    front = np.flatnonzero(projection.in_front)
    kept = keep_points(points, ViewPoints(front, projection.u[front], projection.v[front]), T_cam_lidar,
                       width, height, policy)
    mask = np.zeros(len(projection.in_front), dtype=bool)
    mask[kept.index] = True
    return mask


def keep_points(points: np.ndarray, front: ViewPoints, T_cam_lidar: np.ndarray, width: int, height: int,
                policy: CropPolicy) -> ViewPoints:
    """The points in front of the camera (`front`) that a view keeps under the policy's keep rule
    (InputContract.keep). Each rule is evaluated on those points only, with the arithmetic it has on the
    whole cloud, so it decides every point as it would there."""
    u, v = front.u, front.v
    with np.errstate(invalid="ignore"):
        if policy.keep == "image":
            # CAC's alignment: inside the camera's horizontal field of view and the image rows, or up to
            # `extend_above` rows above them (fov_mask).
            return front.where((u >= 0) & (u < width) & (v >= -policy.extend_above) & (v < height))
        if policy.keep == "kitti":
            # The authors' SemanticKITTI rule: in front of the LiDAR, then strictly inside the image.
            ahead = points[:, 0][front.index] > policy.min_lidar_x
            return front.where(ahead & (u > 0) & (u < width) & (v > 0) & (v < height))
    if policy.keep == "sector":
        # The authors' nuScenes rule: a horizontal sector around the optical axis, above or below the image
        # or beside it alike (the canvas reaches there, black).
        R, t = T_cam_lidar[:3, :3], T_cam_lidar[:3, 3]
        xyz = xyz_float64(points, front.index)
        x_cam = row_products(xyz, R[0]) + t[0]
        z_cam = row_products(xyz, R[2]) + t[2]
        return front.where(in_sector(x_cam, z_cam, policy.half_angle))
    raise InputError(f"unknown keep rule {policy.keep!r}")


# How far |x| / z may be from tan(half-angle) and still be decided by arctan2 itself. The decision the authors
# make is |degrees(arctan2(x, z))| <= half-angle. For z > 0, |x| / z (rounded: relative error 2^-53) below
# tan(half-angle) (1 - 1e-9) puts the angle more than about sin(2 h) / 2 * 1e-9 rad inside the border, a
# million times what arctan2's few ulps and the degree conversion's rounding can move it (for 1 to 89
# degrees): such points are kept by arctan2 too, and those beyond tan(half-angle) (1 + 1e-9) dropped.
SECTOR_MARGIN = 1e-9
SECTOR_FAST_RANGE = (1.0, 89.0)  # degrees: half-angles the comparison of |x| / z decides (see SECTOR_MARGIN)


def in_sector(x_cam: np.ndarray, z_cam: np.ndarray, half_angle: float) -> np.ndarray:
    """|degrees(arctan2(x, z))| <= half_angle, per point, decision for decision: arctan2 (40 ns a point here)
    only for the points whose |x| / z lies within SECTOR_MARGIN of tan(half_angle) or that are not ahead
    (z <= 0), the others decided by |x| / z alone."""
    if half_angle is None or not SECTOR_FAST_RANGE[0] <= half_angle <= SECTOR_FAST_RANGE[1]:
        return np.abs(np.degrees(np.arctan2(x_cam, z_cam))) <= half_angle
    reach = np.tan(np.radians(half_angle))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.abs(x_cam) / z_cam
    inside = ratio <= reach * (1 - SECTOR_MARGIN)
    unsure = np.flatnonzero(~(inside | (ratio >= reach * (1 + SECTOR_MARGIN))) | (z_cam <= 0))
    if len(unsure):
        angle = np.degrees(np.arctan2(x_cam.take(unsure), z_cam.take(unsure)))
        inside[unsure] = np.abs(angle) <= half_angle
    return inside
