"""A model's input contract (epmf_ros.core.model_info.InputContract) applied to each camera of a rig: the
crop policy, resize, feature frame, depth origin and pixel winner every view of that camera is built by."""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass, replace

from epmf_ros.base.errors import InputError
from epmf_ros.core.fusion.view_resize import resized_intrinsics
from epmf_ros.core.geometry import CropPolicy, largest_canvas
from epmf_ros.core.model_info import DepthOrigin, FeatureFrame, ModelInfo, PixelWinner
from epmf_ros.core.rig import Rig


@dataclass(frozen=True)
class ViewRules:
    """How one camera's inputs are built: the model's input contract (epmf_ros.core.model_info.InputContract)
    applied to that camera of the rig. All but the policy by keyword: two of them are string literals."""

    policy: CropPolicy
    _: KW_ONLY
    resize: tuple[float, float] = (1.0, 1.0)  # (rows, cols) scale of the image and of K and P
    camera_frame_features: bool = False
    depth_origin: DepthOrigin = "lidar"
    winner: PixelWinner = "nearest"


def fixed_canvas(rig: Rig, name: str, policy: CropPolicy, resize: tuple[float, float]) -> tuple[int, int]:
    """The one canvas size of a camera under a fixed-canvas contract (geometry.largest_canvas), from the rig's
    intrinsics; InputError when the camera has none or the canvas exceeds input.max_image_pixels."""
    intrinsics = rig.camera(name).intrinsics
    if intrinsics is None:
        raise InputError(f"{rig.source}: camera {name}: a fixed canvas is computed from the rig's "
                         "intrinsics, and this camera has none")
    height, width = largest_canvas(resized_intrinsics(intrinsics, resize, name), policy)
    if height * width > rig.max_image_pixels:
        raise InputError(f"{rig.source}: camera {name}: fixed canvas {width} x {height} "
                         f"({height * width} pixels) exceeds input.max_image_pixels {rig.max_image_pixels}")
    return height, width


def _base_policy(rig: Rig, info: ModelInfo) -> CropPolicy:
    """The crop policy every camera shares before its own half-angle and fixed canvas."""
    contract = info.contract
    if info.fixed_size:
        size = tuple(info.fixed_size)
    else:
        size = rig.crop.size if contract.canvas == "cac" else None
    return CropPolicy(
        stride=contract.pad_multiple or max(rig.crop.stride, info.stride),
        size=size,
        extend_above=rig.crop.extend_above if contract.keep == "image" else 0,
        keep=contract.keep,
        canvas=contract.canvas,
        rounding=contract.pixel_rounding,
        min_lidar_x=contract.min_lidar_x,
    )


def view_rules(rig: Rig, info: ModelInfo) -> dict[str, ViewRules]:
    """The model's input contract applied to each camera of the rig; InputError when a rig camera is not
    one the contract names."""
    contract = info.contract
    unfit = contract.unfit_camera(rig.camera_names)
    if unfit is not None:
        raise InputError(f"{rig.source}: camera {unfit} is not one the model was made for "
                         f"({', '.join(c.name for c in contract.cameras)})")
    base = _base_policy(rig, info)
    camera_frame = info.feature_frame == FeatureFrame.CAMERA
    rules = {}
    for name in rig.camera_names:
        camera = contract.camera(name)
        policy = replace(base, half_angle=camera.half_angle)
        if contract.fixed_canvas:
            policy = replace(policy, fixed_canvas=fixed_canvas(rig, name, policy, tuple(camera.resize)))
        rules[name] = ViewRules(
            policy=policy,
            resize=tuple(camera.resize),
            camera_frame_features=camera_frame,
            depth_origin=contract.depth_origin,
            winner=contract.pixel_winner,
        )
    return rules
