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

MOUNTING = "ego_motion.T_ego_lidar"  # the LiDAR's mounting's lookup, beside the cameras' (by their names)


@dataclass(frozen=True)
class Lookup:
    """One transform of a frame, a camera's camera <- LiDAR (`name` the camera's) or the LiDAR's mounting on
    the vehicle frame (`name` MOUNTING): found (T) or not (`reason` says why)."""

    name: str
    pair: str  # "target_frame <- lidar_frame", the two frames asked for ("?" for a frame not known)
    T: np.ndarray | None  # 4 x 4 T_target_lidar, None when missing
    reason: str = ""

    @property
    def subject(self) -> str:
        """What the transform is for, as the node's lines name it."""
        return self.name if self.name == MOUNTING else f"camera {self.name}"


def lidar_frame(rig: Rig, cloud_frame: str) -> str:
    """The LiDAR frame TF is asked for: lidar.frame_id when the file names it, else the cloud's."""
    return rig.lidar_frame if rig.lidar_frame_given else cloud_frame


def look_up(tree: TFTree, rig: Rig, cloud_frame: str, camera_frames: Mapping[str, str],
            stamp_ns: int) -> dict[str, Lookup]:
    """Each TF camera's T_cam_lidar at `stamp_ns` (the cloud's). `camera_frames`: camera -> its CameraInfo's
    (or image's) header.frame_id, for the cameras that have sent one; camera.<name>.frame_id wins. With ego
    poses from TF and no ego_motion.T_ego_lidar in the file, also the LiDAR's mounting on the vehicle frame
    (ego_motion.base_frame <- LiDAR), under MOUNTING."""
    source = lidar_frame(rig, cloud_frame)
    targets = {camera.name: camera.frame_id or camera_frames.get(camera.name, "")
               for camera in rig.cameras if camera.from_tf}
    if rig.ego_source == "tf" and not rig.ego_mounting_given:
        targets[MOUNTING] = rig.ego_base_frame
    return {name: _one(tree, name, target, source, stamp_ns) for name, target in targets.items()}


def _one(tree: TFTree, name: str, target: str, source: str, stamp_ns: int) -> Lookup:
    pair = f"{target or '?'} <- {source or '?'}"
    if not target or not source:
        which = f"camera.{name}.frame_id" if not target else "lidar.frame_id"
        return Lookup(name, pair, None, f"no frame_id known yet (none received; set {which})")
    try:
        T = check_rigid(tree.lookup(target, source, stamp_ns), f"{name}: TF {pair}")
    except (TransformMissing, InputError) as error:
        return Lookup(name, pair, None, error.reason if isinstance(error, TransformMissing) else str(error))
    return Lookup(name, pair, T)


def rig_with(rig: Rig, lookups: Mapping[str, Lookup]) -> tuple[Rig, tuple[str, ...]]:
    """The rig for one frame: each TF camera with its looked-up T_cam_lidar, those without one left out
    (their points stay unlabelled, as a camera without calibration); returns it and the cameras left out.
    A mounting looked up sets T_ego_lidar; one missing sets it None: that frame is not compensated."""
    if MOUNTING in lookups:
        rig = replace(rig, T_ego_lidar=lookups[MOUNTING].T)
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


def yaml_tf_warning(rig: Rig, found: Lookup) -> str:
    """A line when the file's T_cam_lidar for this camera and TF's differ by over 1 cm or 0.1 deg; else ''."""
    if found.name == MOUNTING or found.T is None:
        return ""
    given = rig.camera(found.name).T_cam_lidar
    if given is None:
        return ""
    difference = transform_difference(given, found.T)
    if not difference.exceeds():
        return ""
    return (f"camera {found.name}: the rig's T_cam_lidar and TF's {found.pair} differ by {difference} "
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
