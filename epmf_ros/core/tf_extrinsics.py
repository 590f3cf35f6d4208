"""A rig's extrinsics and ego poses taken from the vehicle's TF tree (core.tf_tree), in plain numpy.

Each camera whose extrinsics come from TF (`extrinsics: tf`) is looked up as T_camera_frame_lidar_frame: the
camera frame is `camera.<name>.frame_id` or, unset, its CameraInfo's header.frame_id; the LiDAR frame is
`lidar.frame_id` when the file gives it, else the cloud's header.frame_id. The chain through intermediate
frames (lidar -> base_link -> camera_mount -> camera_optical) is composed by the tree.

At which stamp: the cloud's, as Autoware's fusion nodes ask `lookupTransform(camera frame, lidar frame, cloud
stamp)`. The mounting chain is rigid on a vehicle (its dynamic edges are odometry, which is above the LiDAR
and the cameras' common ancestor and so cancels out of the chain), so the stamp chooses nothing there; the
motion between the cloud's and each camera's stamp is ego motion, and ego-motion compensation applies it on
top of this transform (core.ego_motion.compensated), as it does to a YAML extrinsic. One lookup a camera a
frame, and the same answer whether the poses come from Odometry or from TF.

Ego poses from TF: T_fixed_base (ego_motion.fixed_frame <- ego_motion.base_frame) at each stamp a /tf message
moves one of the chain's edges, the very matrix an Odometry message with the same numbers gives
(msgs/odometry.from_odometry), handed to the synchroniser as those poses are.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.rig import Rig, check_rigid
from epmf_ros.core.tf_tree import TFTree, TransformMissing
from epmf_ros.core.transform_difference import transform_difference


@dataclass(frozen=True)
class CameraLookup:
    """One camera's camera <- LiDAR transform at a frame: found (T) or not (`reason` says why)."""

    camera: str
    pair: str  # "camera_frame <- lidar_frame", the two frames asked for ("?" for a frame not known)
    T: np.ndarray | None  # 4 x 4 T_cam_lidar, None when missing
    reason: str = ""


def lidar_frame(rig: Rig, cloud_frame: str) -> str:
    """The LiDAR frame TF is asked for: lidar.frame_id when the file names it, else the cloud's."""
    return rig.lidar_frame if rig.lidar_frame_given else cloud_frame


def look_up(tree: TFTree, rig: Rig, cloud_frame: str, camera_frames: Mapping[str, str],
            stamp_ns: int) -> dict[str, CameraLookup]:
    """Each TF camera's T_cam_lidar at `stamp_ns` (the cloud's). `camera_frames`: camera -> its CameraInfo's
    (or image's) header.frame_id, for the cameras that have sent one; camera.<name>.frame_id wins."""
    source = lidar_frame(rig, cloud_frame)
    out = {}
    for camera in rig.cameras:
        if not camera.from_tf:
            continue
        target = camera.frame_id or camera_frames.get(camera.name, "")
        pair = f"{target or '?'} <- {source or '?'}"
        if not target or not source:
            which = f"camera.{camera.name}.frame_id" if not target else "lidar.frame_id"
            out[camera.name] = CameraLookup(camera.name, pair, None,
                                            f"no frame_id known yet (none received; set {which})")
            continue
        try:
            T = tree.lookup(target, source, stamp_ns)
            T = check_rigid(T, f"camera {camera.name}: TF {pair}")
        except (TransformMissing, InputError) as error:
            reason = error.reason if isinstance(error, TransformMissing) else str(error)
            out[camera.name] = CameraLookup(camera.name, pair, None, reason)
            continue
        out[camera.name] = CameraLookup(camera.name, pair, T)
    return out


def rig_with(rig: Rig, lookups: Mapping[str, CameraLookup]) -> tuple[Rig, tuple[str, ...]]:
    """The rig for one frame: each TF camera with its looked-up T_cam_lidar, those without one left out
    (their points stay unlabelled, as a camera without calibration); returns it and the cameras left out."""
    cameras, left_out = [], []
    for camera in rig.cameras:
        found = lookups.get(camera.name)
        if found is None:
            cameras.append(camera)
        elif found.T is None:
            left_out.append(camera.name)
        else:
            cameras.append(replace(camera, T_cam_lidar=found.T))
    return replace(rig, cameras=tuple(cameras)), tuple(left_out)


def yaml_tf_warning(rig: Rig, found: CameraLookup) -> str:
    """A line when the file's T_cam_lidar for this camera and TF's differ by over 1 cm or 0.1 deg; else ''."""
    given = rig.camera(found.camera).T_cam_lidar
    if given is None or found.T is None:
        return ""
    difference = transform_difference(given, found.T)
    if not difference.exceeds():
        return ""
    return (f"camera {found.camera}: the rig's T_cam_lidar and TF's {found.pair} differ by {difference} "
            f"(more than 1 cm or 0.1 deg): TF's is used; is one of them another calibration?")


def ego_poses(tree: TFTree, moved: Iterable[tuple[str, int]], fixed: str,
              base: str) -> list[tuple[int, np.ndarray]]:
    """(stamp, T_fixed_base) at each stamp of `moved` ((child frame, stamp) of transforms just added) whose
    child lies on the chain between `fixed` and `base`; a stamp the tree cannot answer gives none."""
    up_base, up_fixed = tree.chain(base), tree.chain(fixed)
    path = set(up_base) ^ set(up_fixed)  # the frames below the common ancestor: each the child of one edge
    out = []
    for stamp in sorted({stamp for child, stamp in moved if child in path}):
        pose = tree.find(fixed, base, stamp)
        if pose is not None:
            out.append((stamp, pose))
    return out
