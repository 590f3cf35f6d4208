"""FusionPipeline: a Frame in, per-point labels and confidence out, as its steps: check the cloud once,
prepare each camera's view, paint, infer, merge."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.canvases import CameraCanvases
from epmf_ros.core.frame import CameraView, Frame
from epmf_ros.core.fusion.inference import Answer, Engine, RunOnly, ViewLabels, as_engine
from epmf_ros.core.fusion.inference import infer_view as _infer_view
from epmf_ros.core.fusion.inference import infer_views as _infer_views
from epmf_ros.core.fusion.inference import paint as _paint
from epmf_ros.core.fusion.merge import Segmentation, merge_views_with_source
from epmf_ros.core.fusion.points import Cloud, checked_cloud, validate_points
from epmf_ros.core.fusion.view_inputs import ModelInputs, camera_coverage, prepare_view
from epmf_ros.core.fusion.view_rules import view_rules
from epmf_ros.core.geometry import Scratch
from epmf_ros.core.model_info import ModelInfo
from epmf_ros.core.rig import Rig
from epmf_ros.core.view_canvas import Normalization

log = logging.getLogger(__name__)


def model_normalization(info: ModelInfo) -> Normalization:
    """The statistics both tensors are standardised by: the model's, the image's left out (0 and 1) where
    the contract scales images to [0, 1] only."""
    unit = info.contract.image_scaling == "unit"
    return Normalization(
        lidar_mean=np.asarray(info.lidar_mean), lidar_std=np.asarray(info.lidar_std),
        image_mean=(0.0, 0.0, 0.0) if unit else tuple(info.image_mean),
        image_std=(1.0, 1.0, 1.0) if unit else tuple(info.image_std),
    )


class PreparedFrame(NamedTuple):
    """A frame prepared and painted, waiting for the engine (FusionPipeline.prepare_frame)."""

    points: int  # the frame's point count: the merge's output length
    views: list[ModelInputs]  # every present camera's, in the rig's camera order
    usable: np.ndarray | None  # per point, whether it is a measurement; None: every point


class FusionPipeline:
    """Frame -> Segmentation for one rig and one engine (one that has only `info` and `run` is completed
    by as_engine: the CPU route, one view per call)."""

    def __init__(self, rig: Rig, engine: Engine | RunOnly):
        self.rig = rig
        self.engine = as_engine(engine)
        info = self.engine.info
        self.normalization = model_normalization(info)
        self.rules = view_rules(rig, info)  # raises when the rig's cameras do not fit the model
        first = self.rules[rig.camera_names[0]]
        # The first camera's policy and feature frame, for callers that build one view by hand.
        self.policy = first.policy
        self.camera_frame_features = first.camera_frame_features
        self.canvases = {name: CameraCanvases() for name in rig.camera_names}
        self.reported_outside: set[str] = set()  # cameras whose points fell outside their fixed canvas
        self.scratch = Scratch()  # the whole-cloud float64 arrays, reused frame to frame
        self.fixed_canvas = info.contract.fixed_canvas  # the engine is told each view's own canvas

    def check(self, points: np.ndarray) -> Cloud:
        """The frame's points validated and scanned for usability once, for every camera (checked_cloud)."""
        return checked_cloud(validate_points(points), self.scratch)

    def prepare_view(self, points: np.ndarray | Cloud, view: CameraView) -> ModelInputs:
        """One camera's inputs under the model's contract (`points` already validated, or the frame's
        Cloud: check)."""
        rules = self.rules.get(view.name)
        if rules is None:
            raise InputError(f"camera {view.name} is not a camera of the rig {self.rig.source}")
        inputs = prepare_view(points, view, rules, self.normalization, min_depth=self.rig.min_depth,
                              canvases=self.canvases[view.name], scratch=self.scratch)
        if inputs.outside and view.name not in self.reported_outside:
            self.reported_outside.add(view.name)  # once per camera: a changed calibration repeats every frame
            log.warning("camera %s: %d kept points fall outside its fixed canvas %d x %d (has the "
                        "calibration changed?); they stay unlabelled", view.name, inputs.outside,
                        inputs.window.width, inputs.window.height)
        return inputs

    def prepare(self, frame: Frame, cloud: Cloud | None = None) -> list[ModelInputs]:
        """Every present camera's inputs, in the rig's camera order (`cloud`: check(frame.points) where the
        caller has it). One thread: on the shared 2-core machine (load 7) preparing the cameras side by
        side in threads was slower, not faster."""
        cloud = self.check(frame.points) if cloud is None else cloud
        return [
            self.prepare_view(cloud, view)
            for name in self.rig.camera_names
            if (view := frame.views.get(name)) is not None
        ]

    def paint(self, views: Sequence[ModelInputs]) -> None:
        """Paint the views' tensors now, where the engine takes them painted (inference.paint)."""
        _paint(self.engine, views)

    def infer(self, inputs: ModelInputs) -> Answer:
        """One view's labels and confidence in one engine call (inference.infer_view)."""
        return _infer_view(self.engine, inputs, self.fixed_canvas)

    def infer_views(self, views: Sequence[ModelInputs]) -> list[ViewLabels]:
        """Each view's labels, in the views' order, batched where the engine is (inference.infer_views)."""
        return _infer_views(self.engine, views, self.fixed_canvas)

    def coverage(self, frame: Frame) -> np.ndarray:
        """The points some camera's view keeps under the model's contract (camera_coverage)."""
        return camera_coverage(frame, self.rig, self.engine.info)

    def prepare_frame(self, frame: Frame) -> PreparedFrame:
        """Check, prepare and paint: the host's part of a frame, before the engine. Scratch and the canvases
        are this pipeline's, so one thread prepares; what it returns holds none of the scratch memory, and
        the canvases it holds are not handed out again while it lives (canvases.py), so another thread may
        infer it while this one prepares the next frame."""
        cloud = self.check(frame.points)  # validated and scanned for unusable points once, for every camera
        views = self.prepare(frame, cloud)
        self.paint(views)
        return PreparedFrame(len(frame.points), views, cloud.usable)

    def merge(self, prepared: PreparedFrame, per_view: Sequence[ViewLabels]) -> Segmentation:
        """The views' labels merged into the frame's (merge_views_with_source, Sec. 3.5)."""
        labels, confidence, source = merge_views_with_source(prepared.points, list(per_view))
        return Segmentation(labels=labels, confidence=confidence, views=tuple(prepared.views), source=source,
                            rig_cameras=tuple(self.rig.camera_names), usable=prepared.usable)

    def __call__(self, frame: Frame) -> Segmentation:
        """The frame's per-point labels and confidence, index-aligned with its points."""
        prepared = self.prepare_frame(frame)
        return self.merge(prepared, self.infer_views(prepared.views))
