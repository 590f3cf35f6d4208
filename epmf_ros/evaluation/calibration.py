"""Whose calibration a dataset folder's frames use: the dataset's own (SemanticKITTI's calib.txt, nuScenes'
calibrated_sensor with the ego poses), as the dataset's authors score it, or the rig file's
(`--calibration rig`). A run says which, and warns when the rig's extrinsic differs from the dataset's: a rig
that would put no point in view must not score like a good one in silence."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.frame import Frame
from epmf_ros.core.rig import Rig
from epmf_ros.core.transform_difference import transform_difference
from epmf_ros.datasets import nuscenes
from epmf_ros.datasets.semantickitti import calib_camera, open_sequence, sequence_dirs
from epmf_ros.evaluation.settings import Settings


def with_rig_calibration(frame: Frame, rig: Rig) -> Frame:
    """The frame with each view's extrinsic (and intrinsics, where the rig has them) the rig's."""
    views = {}
    for name, view in frame.views.items():
        camera = rig.camera(name)
        intrinsics = camera.intrinsics or view.intrinsics
        if view.image is not None and view.image.shape[:2] != (intrinsics.height, intrinsics.width):
            raise InputError(f"--calibration rig: camera {name}: the image is {view.image.shape[1]} x "
                             f"{view.image.shape[0]}, the rig's intrinsics say {intrinsics.width} x "
                             f"{intrinsics.height}")
        views[name] = replace(view, T_cam_lidar=camera.T_cam_lidar, intrinsics=intrinsics,
                              rectified=camera.rectified)
    return replace(frame, views=views)


def calibration_lines(root: str, rig: Rig, settings: Settings) -> list[str]:
    """What a run on the dataset at `root` says before its first frame: whose calibration it uses, and each
    camera whose extrinsic in the rig differs from the dataset's (first sequence or scene)."""
    kitti = not nuscenes.is_dataroot(root)
    if settings.calibration == "rig":
        if not kitti:
            raise InputError("--calibration rig is for SemanticKITTI-layout folders; a nuScenes dataroot's "
                             "frames are calibrated by its calibrated_sensor table and ego poses")
        return [f"calibration: the rig's ({rig.source}), not the dataset's calib.txt"]
    source = "calib.txt of each sequence" if kitti else "calibrated_sensor and the ego poses"
    lines = [f"calibration: the dataset's ({source}); --calibration rig uses the rig's"]
    for name, T in dataset_extrinsics(root, rig, settings, kitti).items():
        difference = transform_difference(rig.camera(name).T_cam_lidar, T)
        if difference.exceeds():
            lines.append(f"warning: {name}: the rig's T_cam_lidar differs from the dataset's by {difference} "
                         "(the dataset's is used)")
    return lines


def dataset_extrinsics(root: str, rig: Rig, settings: Settings, kitti: bool) -> dict[str, np.ndarray]:
    """T_cam_lidar per rig camera as the dataset states it, without ego motion."""
    if kitti:
        calib = open_sequence(sequence_dirs(root)[0]).calib
        found = {name: calib_camera(calib, name) for name in rig.camera_names}
        return {name: entry[2] for name, entry in found.items() if entry is not None}
    dataset = nuscenes.NuScenes(root, settings.version)
    scene = settings.scenes[0] if settings.scenes else sorted(dataset.scenes)[0]
    keyframe = next(dataset.keyframes(scene, rig.camera_names), None)
    if keyframe is None:
        return {}
    return {name: nuscenes.static_extrinsic(keyframe.lidar, record)
            for name, record in keyframe.cameras.items()}
