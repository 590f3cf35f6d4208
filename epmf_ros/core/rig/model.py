"""The rig as dataclasses: its cameras, their sync settings, and everything else a frame needs to know.

Every default is the parameter table's (`rig_params`), so a Rig built here and one parsed from a file that
leaves a key unset agree; parsing and checking live in `parse.py` and `calibration.py`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.deskew import SweepClock
from epmf_ros.core.frame import CameraView
from epmf_ros.core.geometry import CropPolicy, Intrinsics
from epmf_ros.core.model_info import FeatureFrame
from epmf_ros.core.rig_params import NODE_NAME, default_of, default_provider_options


@dataclass(frozen=True)
class Camera:
    name: str
    image_topic: str
    info_topic: str
    T_cam_lidar: np.ndarray | None  # None: taken from TF at each frame (extrinsics tf, none in the file)
    rectified: bool = default_of("rectified", camera=True)
    compressed: bool = default_of("compressed", camera=True)
    time_offset: float = default_of("time_offset", camera=True)
    intrinsics: Intrinsics | None = None
    extrinsics: str = default_of("extrinsics")  # yaml | tf, the rig's unless camera.<name>.extrinsics says
    frame_id: str = ""  # the frame TF is asked for; empty: the CameraInfo's header.frame_id

    @property
    def from_tf(self) -> bool:
        return self.extrinsics == "tf"

    def view(self, image: np.ndarray | None, intrinsics: Intrinsics | None = None,
             stamp_ns: int = 0) -> CameraView:
        """This camera's view of a frame; live CameraInfo (`intrinsics`) wins over the rig's."""
        intrinsics = intrinsics or self.intrinsics
        if intrinsics is None:
            raise InputError(f"camera {self.name}: no CameraInfo received and no intrinsics in the rig")
        if self.T_cam_lidar is None:
            raise InputError(f"camera {self.name}: its extrinsics come from TF and none was looked up")
        return CameraView(self.name, image, intrinsics, self.T_cam_lidar, self.rectified, stamp_ns)


@dataclass(frozen=True)
class SyncSettings:
    queue_size: int = default_of("sync.queue_size")
    slop: float = default_of("sync.slop")
    camera_timeout: float = default_of("sync.camera_timeout")
    lidar_timeout: float = default_of("sync.lidar_timeout")


@dataclass(frozen=True)
class FilteredOutput:
    """The class-filtered cloud: class names as the rig gives them (checked against the model's classes at
    configure, `core.class_filter`); neither list: no filtered cloud."""

    topic: str = default_of("output.filtered.topic")
    keep_classes: tuple[str, ...] | None = None
    drop_classes: tuple[str, ...] | None = None
    keep_unseen: bool = default_of("output.filtered.keep_unseen")

    @property
    def enabled(self) -> bool:
        return self.keep_classes is not None or self.drop_classes is not None


def _default_crop() -> CropPolicy:
    size = default_of("crop.size")
    return CropPolicy(stride=default_of("crop.stride"), size=None if size == [0, 0] else tuple(size),
                      extend_above=default_of("crop.extend_above"))


@dataclass(frozen=True)
class Rig:
    cameras: tuple[Camera, ...]
    lidar_topic: str = default_of("lidar.topic")
    lidar_frame: str = default_of("lidar.frame_id")
    lidar_frame_given: bool = False  # the file names it: TF is asked for it instead of the cloud's frame_id
    lidar_mean: np.ndarray = field(default_factory=lambda: np.array(default_of("lidar.normalization.mean")))
    lidar_std: np.ndarray = field(default_factory=lambda: np.array(default_of("lidar.normalization.std")))
    feature_frame: FeatureFrame = FeatureFrame(default_of("lidar.feature_frame"))
    min_depth: float = default_of("projection.min_depth")
    crop: CropPolicy = field(default_factory=_default_crop)
    model_path: Path | None = None
    providers: tuple[str, ...] = tuple(default_of("model.providers"))
    threads: int = default_of("model.threads")
    require_providers: bool = default_of("model.require_providers")
    prepare: str = default_of("model.prepare")  # cpu | engine | auto (core.engine.Engine's `prepare`)
    # provider -> ONNX Runtime option -> value, every provider's table entries (engine cache path resolved)
    provider_options: dict[str, dict[str, Any]] = field(default_factory=default_provider_options)
    classes: tuple[str, ...] = tuple(default_of("classes"))
    classes_given: bool = False  # the file names its classes; else the model's class set is used
    # The file states its LiDAR's statistics / feature frame (a model for another sensor is then noticed).
    normalization_given: bool = False
    feature_frame_given: bool = False
    sync: SyncSettings = SyncSettings()
    output_topic: str = default_of("output.topic")
    overlay: bool = default_of("output.overlay")
    max_pending: int = default_of("output.max_pending")
    diagnostics_period: float = default_of("diagnostics.period")
    processing_warn_ms: float = default_of("diagnostics.processing_warn_ms")  # 0: off
    processing_error_ms: float = default_of("diagnostics.processing_error_ms")
    lazy: bool = default_of("output.lazy")
    filtered: FilteredOutput = FilteredOutput()
    ego_topic: str = default_of("ego_motion.topic")  # empty: no ego-motion compensation
    # None only in one frame's rig whose mounting was to come from TF and did not (tf_extrinsics.rig_with)
    T_ego_lidar: np.ndarray | None = field(default_factory=lambda: np.eye(4))
    ego_mounting_given: bool = False  # the file gives ego_motion.T_ego_lidar; else, with TF poses, TF does
    ego_source: str = default_of("ego_motion.source")  # odometry (ego_topic) | tf
    ego_fixed_frame: str = default_of("ego_motion.fixed_frame")
    ego_base_frame: str = default_of("ego_motion.base_frame")
    # lidar.time_*: how the cloud's per-point time reads (field "" : none, one compensation per sweep)
    sweep: SweepClock = SweepClock(default_of("lidar.time_field"), default_of("lidar.time_unit"),
                                   default_of("lidar.time_reference"), default_of("lidar.sweep_period"))
    max_image_pixels: int = default_of("input.max_image_pixels")
    decode_threads: int = default_of("input.decode_threads")  # 0: the cores available
    gpu_decode: bool = default_of("input.gpu_decode")
    source: str = "<parameters>"

    def camera(self, name: str) -> Camera:
        """The camera named `name`; InputError naming the rig's cameras when there is none."""
        for camera in self.cameras:
            if camera.name == name:
                return camera
        raise InputError(f"{self.source}: no camera named {name!r} (cameras: {', '.join(self.camera_names)})")

    @property
    def ego_motion(self) -> bool:
        """Ego-motion compensation is on: poses from ego_topic's Odometry, or from TF."""
        return self.ego_source == "tf" or bool(self.ego_topic)

    @property
    def odometry_topic(self) -> str:
        """The Odometry topic the poses come from; empty when there is none (off, or poses from TF)."""
        return self.ego_topic if self.ego_source == "odometry" else ""

    @property
    def uses_tf(self) -> bool:
        """Some camera's extrinsics or the ego poses come from TF: the node listens to /tf and /tf_static."""
        return self.ego_source == "tf" or any(camera.from_tf for camera in self.cameras)

    @property
    def camera_names(self) -> tuple[str, ...]:
        return tuple(camera.name for camera in self.cameras)

    @property
    def labels_topic(self) -> str:
        """output.topic as the node publishes it (named NODE_NAME, in the root namespace): `~/labels` is
        /segmenter/labels."""
        private = self.output_topic.startswith("~/")
        return f"/{NODE_NAME}/{self.output_topic[2:]}" if private else self.output_topic
