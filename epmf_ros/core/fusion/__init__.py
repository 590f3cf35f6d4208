"""fusion: a Frame in, per-point labels and confidence out. The one implementation of every step from
sensor data to labels, shared by the node, the evaluator, training and export validation.

- points: the cloud's shape checked and its unusable points found, once per frame (Cloud).
- view_rules: a model's input contract applied to each camera of a rig (ViewRules).
- view_resize: a camera as a model that resizes it sees it, and its pixels back in the camera's image.
- view_inputs: one camera's view (project, keep, crop) and what its two tensors are painted from.
- inference: the Engine Protocol, and the views run through an engine (painted, batched).
- merge: the views' labels merged into one per point (Segmentation).
- pipeline: FusionPipeline, which reads as those steps.
"""

from epmf_ros.core.fusion.inference import (
    Answer,
    Engine,
    Extent,
    OneViewAtATime,
    RunOnly,
    ViewLabels,
    as_engine,
)
from epmf_ros.core.fusion.merge import Segmentation, merge_views, merge_views_with_source, winning_pixels
from epmf_ros.core.fusion.pipeline import FusionPipeline, PreparedFrame, model_normalization
from epmf_ros.core.fusion.points import MAX_COORDINATE_M, Cloud, checked_cloud, usable_points, validate_points
from epmf_ros.core.fusion.view_inputs import ModelInputs, camera_coverage, prepare_view, view_geometry
from epmf_ros.core.fusion.view_resize import image_pixels, resize_view, resized_intrinsics
from epmf_ros.core.fusion.view_rules import ViewRules, fixed_canvas, view_rules
from epmf_ros.core.view_canvas import Normalization  # callers of prepare_view import it from here

__all__ = [
    "MAX_COORDINATE_M",
    "Answer",
    "Cloud",
    "Engine",
    "Extent",
    "FusionPipeline",
    "ModelInputs",
    "Normalization",
    "OneViewAtATime",
    "PreparedFrame",
    "RunOnly",
    "Segmentation",
    "ViewLabels",
    "ViewRules",
    "as_engine",
    "camera_coverage",
    "checked_cloud",
    "fixed_canvas",
    "image_pixels",
    "merge_views",
    "merge_views_with_source",
    "model_normalization",
    "prepare_view",
    "resize_view",
    "resized_intrinsics",
    "usable_points",
    "validate_points",
    "view_geometry",
    "view_rules",
    "winning_pixels",
]
