"""One camera's view of a frame: its geometry (project, keep, crop) and what the network's two input tensors
of that view are painted from; and which points some camera's view covers."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.canvases import CameraCanvases
from epmf_ros.core.features import camera_frame_xyz, lidar_image
from epmf_ros.core.frame import CameraView, Frame
from epmf_ros.core.fusion.points import Cloud, checked_cloud, validate_points
from epmf_ros.core.fusion.view_resize import UNSCALED, resize_view, resized_intrinsics
from epmf_ros.core.fusion.view_rules import ViewRules, view_rules
from epmf_ros.core.geometry import (
    CropPolicy,
    CropWindow,
    Scratch,
    ViewGeometry,
    crop,
    keep_points,
    project_front,
)
from epmf_ros.core.model_info import InputContract, ModelInfo
from epmf_ros.core.rig import Rig
from epmf_ros.core.view_canvas import Normalization, ViewCanvas, lidar_tensor, rgb_tensor


@dataclass(frozen=True)
class ModelInputs:
    """What the network sees of one camera view, and where its points lie in it. The two dense tensors are
    painted from `canvas` on first use: an engine that prepares its own inputs never asks for them."""

    camera: str
    window: CropWindow
    index: np.ndarray  # indices of the view's points in the cloud
    pixel: np.ndarray  # flat pixel (row * width + col) of each of those points in the window: each point
    # takes its pixel's label, occluded points included (Sec. 3.5)
    winner: np.ndarray  # the point shown at its pixel (the nearest)
    canvas: ViewCanvas  # what the tensors are painted from
    blank: bool  # the camera was silent: a blank image stands in
    image_size: tuple[int, int] = (0, 0)  # (height, width) of the camera's own image, before any resize
    resize: tuple[float, float] = UNSCALED  # (rows, cols) scale from that image to the one the window is in
    outside: int = 0  # kept points beyond a fixed canvas, left unlabelled (InputContract.fixed_canvas)
    # (height, width) of the view's own canvas at the top left of a fixed one, which a format-5 graph
    # labels as if alone; the window's size without a fixed canvas (None: the whole window).
    extent: tuple[int, int] | None = None
    # the camera's reused tensors
    canvases: CameraCanvases | None = field(default=None, repr=False, compare=False)

    @cached_property
    def lidar(self) -> np.ndarray:
        """1 x 5 x h x w, normalised."""
        return lidar_tensor(self.canvas, self.canvases)

    @cached_property
    def rgb(self) -> np.ndarray:
        """1 x 3 x h x w, normalised (the image resized by PIL first where the contract resizes it)."""
        return rgb_tensor(self.canvas, self.canvases)


def view_geometry(
    points: np.ndarray | Cloud, view: CameraView, policy: CropPolicy, min_depth: float = 0.1, *,
    scratch: Scratch | None = None,
) -> tuple[np.ndarray, ViewGeometry]:
    """Project (Eq. 1), keep (the policy's rule) and crop (CAC, or the policy's canvas) one camera's view.
    `points`: the validated cloud (validate_points), or the Cloud that a frame's cameras share (checked
    once: checked_cloud); unusable points (non-finite or absurdly far, zeroed in the returned copy) stay
    index-aligned and out of every view. `scratch`: memory for the whole-cloud projection, reused across
    calls (geometry.Scratch). Returns the points the view was built from and its geometry."""
    cloud = points if isinstance(points, Cloud) else checked_cloud(points)
    intrinsics = view.intrinsics
    # Arrays over the points in front of the camera only, then over those kept: no N-long temporaries.
    front = project_front(cloud.xyz64, view.T_cam_lidar, intrinsics, view.rectified, min_depth, scratch)
    if cloud.usable is not None:
        front = front.where(cloud.usable[front.index])
    kept = keep_points(cloud.points, front, view.T_cam_lidar, intrinsics.width, intrinsics.height, policy)
    return cloud.points, crop(kept, intrinsics.width, intrinsics.height, policy)


def _check_image(view: CameraView) -> None:
    """InputError unless the view's image (if any) is H x W x 3 at its CameraInfo's size."""
    image, intrinsics = view.image, view.intrinsics
    if image is None:
        return
    if image.ndim != 3 or image.shape[2] != 3:
        raise InputError(f"camera {view.name}: image must be H x W x 3 RGB, got shape {image.shape}")
    if image.shape[:2] != (intrinsics.height, intrinsics.width):
        raise InputError(f"camera {view.name}: image is {image.shape[1]} x {image.shape[0]} but CameraInfo "
                         f"says {intrinsics.width} x {intrinsics.height}")


def prepare_view(
    points: np.ndarray | Cloud,
    view: CameraView,
    rules: ViewRules,
    normalization: Normalization,
    *,
    min_depth: float = 0.1,
    canvases: CameraCanvases | None = None,
    scratch: Scratch | None = None,
) -> ModelInputs:
    """Project (Eq. 1), crop (CAC) and gather what the two input tensors of one camera are painted from (they
    are painted on first use), as the camera's ViewRules (a model's input contract) say. `points` and
    `scratch` as view_geometry's; `canvases`: this camera's tensors of the last frame, reused where nobody
    holds them any more (epmf_ros.core.canvases). InputError on an image of the wrong shape or size."""
    _check_image(view)
    own_size = (view.intrinsics.height, view.intrinsics.width)
    image = view.image
    # The geometry needs only the resized camera; the image is resized when (and where) it is painted.
    if tuple(rules.resize) != UNSCALED:
        resized = resized_intrinsics(view.intrinsics, rules.resize, view.name)
        view = replace(view, image=None, intrinsics=resized)
    points, geometry = view_geometry(points, view, rules.policy, min_depth, scratch=scratch)
    coords = None
    if rules.camera_frame_features:
        coords = camera_frame_xyz(points, geometry.index, view.T_cam_lidar)
    depth_from_xyz = coords is not None and rules.depth_origin == "camera"
    scan = lidar_image(points, geometry, coords, depth_from_xyz=depth_from_xyz, winner=rules.winner)
    canvas = ViewCanvas(
        window=geometry.window, content=geometry.content, lidar_target=scan.target,
        lidar_values=scan.values, image=image, image_size=(view.intrinsics.height, view.intrinsics.width),
        normalization=normalization,
    )
    return ModelInputs(
        camera=view.name,
        window=geometry.window,
        index=geometry.index,
        pixel=scan.pixel,
        winner=scan.winner,
        canvas=canvas,
        blank=image is None,
        image_size=own_size,
        resize=tuple(rules.resize),
        outside=geometry.outside,
        extent=geometry.extent or (geometry.window.height, geometry.window.width),
        canvases=canvases,
    )


def camera_coverage(frame: Frame, rig: Rig, info: ModelInfo | None = None) -> np.ndarray:
    """The points inside at least one camera's view (CAC's, or the one `info`'s contract keeps): those the
    fusion network labels, and the points a front-view evaluation scores (the paper's SemanticKITTI-FV
    protocol)."""
    cloud = checked_cloud(validate_points(frame.points))
    # Models with the default contract are scored where they always were: the rig's CAC views.
    rules = view_rules(rig, info) if info is not None and info.contract != InputContract() else None
    covered = np.zeros(len(cloud.points), dtype=bool)
    for name in rig.camera_names:
        view = frame.views.get(name)
        if view is not None:
            policy = rig.crop if rules is None else rules[name].policy
            if rules is not None:
                view = resize_view(replace(view, image=None), rules[name].resize)
            covered[view_geometry(cloud, view, policy, rig.min_depth)[1].index] = True
    return covered
