"""The input shapes a rig's cameras give a model, known before the first frame, so the engine can run each
once at start (TensorRT builds its engines then, not on the road).

A camera's shape is fixed when the model was exported for one size, when the contract's canvas is the whole
image (its size follows from the camera's intrinsics and the contract's resize), or when the rig fixes the
CAC window (`crop.size`), or when the contract places every canvas into one size per camera (`fixed_canvas`,
epmf import --fixed-canvas). Otherwise a `cac` or `points` canvas follows the points and changes every frame:
None.
"""

from __future__ import annotations

from collections.abc import Callable

from epmf_ros.core.engine import default_input_shapes
from epmf_ros.core.fusion import resized_intrinsics, view_rules
from epmf_ros.core.geometry import largest_canvas
from epmf_ros.core.model_info import ModelInfo
from epmf_ros.core.rig import Rig
from epmf_ros.core.rig_params import TENSORRT_PROVIDER


def camera_input_shapes(rig: Rig, info: ModelInfo) -> dict[str, tuple[int, int] | None]:
    """Per camera of the rig, the (height, width) of the model inputs it gives every frame; None where the
    canvas follows the points (or the camera's size is known only from its CameraInfo)."""
    rules = view_rules(rig, info)
    shapes: dict[str, tuple[int, int] | None] = {}
    for camera in rig.cameras:
        policy = rules[camera.name].policy
        if info.fixed_size is not None:
            shapes[camera.name] = tuple(info.fixed_size)
        elif policy.fixed_canvas is not None:
            shapes[camera.name] = tuple(policy.fixed_canvas)
        elif policy.canvas == "cac" and policy.size is not None:
            shapes[camera.name] = tuple(policy.size)
        elif policy.canvas == "image" and camera.intrinsics is not None:
            # The whole (resized) image padded to the stride: the one window the `image` canvas gives.
            resized = resized_intrinsics(camera.intrinsics, rules[camera.name].resize, camera.name)
            shapes[camera.name] = largest_canvas(resized, policy)
        else:
            shapes[camera.name] = None
    return shapes


def variable_canvas_note(shapes: dict[str, tuple[int, int] | None], info: ModelInfo) -> str | None:
    """The start-up note for cameras whose input size changes every frame (None when every one is fixed)."""
    variable = [name for name, shape in shapes.items() if shape is None]
    if not variable:
        return None
    return (f"cameras {', '.join(variable)}: the {info.contract.canvas!r} canvas changes size with the "
            "points, so it cannot be warmed up before the first frame; TensorRT builds an engine for each "
            "new size (a fixed canvas, or crop.size, avoids that)")


def rig_input_shapes(rig: Rig, logger=None) -> Callable[[ModelInfo], list[tuple[int, int]]]:
    """The Engine's `input_shapes` for this rig: every fixed camera shape (the engine's default small one
    when none is fixed); where the rig asks for TensorRT, the variable-canvas note is told to `logger`."""
    def shapes(info: ModelInfo) -> list[tuple[int, int]]:
        per_camera = camera_input_shapes(rig, info)
        note = variable_canvas_note(per_camera, info)
        if note is not None and logger is not None and TENSORRT_PROVIDER in rig.providers:
            logger.info(note)
        fixed = [shape for shape in per_camera.values() if shape is not None]
        return list(dict.fromkeys(fixed)) or default_input_shapes(info)

    return shapes
