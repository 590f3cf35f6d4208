"""Input that parses but is probably not what the user meant: a 5-column cloud file read as 4 columns, an
extrinsic that puts no point in a camera's view, intensities on another scale than the model's.

Each check is cheap and answers one line that names the likely cause, so a wrong setting is caught at the
first frame instead of as a silently poor score.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.frame import CameraView
from epmf_ros.core.geometry import fov_mask, project_points
from epmf_ros.core.model_info import ModelInfo
from epmf_ros.core.rig import Rig

# A LiDAR return further than this is no measurement (and its square overflows nothing in float32).
PLAUSIBLE_RANGE_M = 1000.0
ALMOST_NONE = 0.005  # share of a cloud in a camera's view below which the extrinsic is suspect
# The model's intensity normalisation is off when the cloud's typical intensity lies this many standard
# deviations from the mean it was trained with (uint8 0-255 against a 0-1 reflectance is ~1000).
INTENSITY_SIGMAS = 20.0


def check_point_file(path: Path, raw: np.ndarray, columns: int, layout: str | None = None) -> np.ndarray:
    """A flat float32 cloud file as N x `columns`, or an InputError when that reading cannot be right: a size
    that is not whole rows, a nuScenes-like ring column read as coordinates, or points kilometres away.

    The error's remedy is `--point-columns` where the caller lets the user set the column count (`layout`
    None), else it names the fixed `layout` the file fails to match (a dataset reader's)."""
    if raw.size == 0 or raw.size % columns:
        raise InputError(f"{path}: {raw.size * 4} bytes are not rows of {columns} float32 columns"
                         f"{_size_hint(raw.size, columns, layout)}")
    points = raw.reshape(-1, columns)
    if columns == 4 and raw.size % 5 == 0 and looks_like_ring(raw.reshape(-1, 5)[:, 4]):
        raise InputError(f"{path}: read as 4 float32 columns, but every 5th value is a small whole number "
                         "(a ring index, as nuScenes stores x, y, z, intensity, ring): "
                         f"{_remedy(5, 4, layout)}")
    with np.errstate(invalid="ignore"):  # NaN rows (an organised cloud's lost returns) are not "far"
        far = (np.abs(points[:, :3]) > PLAUSIBLE_RANGE_M).any(axis=1)
    if far.mean() > 0.1:
        fix = "not this layout (--point-columns)?" if layout is None else f"not a {layout} scan?"
        raise InputError(f"{path}: {far.mean():.0%} of the points read as {columns} float32 columns "
                         f"lie beyond {PLAUSIBLE_RANGE_M:.0f} m: {fix}")
    return points


def _size_hint(size: int, columns: int, layout: str | None) -> str:
    """Why a file is not whole rows: cut short first (a copy that broke off), then another column count,
    which a size that divides into other rows may be by chance alone."""
    if size == 0:
        return ""
    other = _other_columns(size, columns)
    if other is None:
        return " (truncated?)"
    if layout is None:
        return f" (truncated, or {other} values per point: then pass --point-columns {other})"
    return (f" (truncated, or a scan of another layout: it divides into rows of {other}, "
            f"a {layout} scan has {columns})")


def _remedy(other: int, columns: int, layout: str | None) -> str:
    if layout is None:
        return f"pass --point-columns {other}"
    return f"a {layout} scan has {columns} columns, so this file of {other} is from another layout"


def looks_like_ring(column: np.ndarray) -> bool:
    """Small non-negative whole numbers with some variety: a beam index, not a coordinate."""
    if len(column) < 8:
        return False
    with np.errstate(invalid="ignore"):
        whole = np.isfinite(column).all() and (column >= 0).all() and (column < 256).all() \
            and (column == np.round(column)).all()
    return bool(whole) and len(np.unique(column[:1000])) > 1


def _other_columns(size: int, columns: int) -> int | None:
    return next((c for c in (4, 5, 6) if c != columns and size % c == 0), None)


def view_share(
    points: np.ndarray, view: CameraView, T_cam_lidar: np.ndarray, min_depth: float = 0.1
) -> float:
    """The share of the points that land in the camera's image through T_cam_lidar (Eq. 1)."""
    intrinsics = view.intrinsics
    projection = project_points(points[:, :3], T_cam_lidar, intrinsics, view.rectified, min_depth)
    return float(fov_mask(projection, intrinsics.width, intrinsics.height).mean()) if len(points) else 0.0


def extrinsic_warning(points: np.ndarray, view: CameraView, min_depth: float = 0.1) -> str | None:
    """A line when almost no point falls in the camera's view, suggesting the inverse transform when it
    would put many more in view (a camera-to-LiDAR matrix given for T_cam_lidar); None when all is well."""
    share = view_share(points, view, view.T_cam_lidar, min_depth)
    if share >= ALMOST_NONE or len(points) == 0:
        return None
    line = f"camera {view.name}: only {share:.1%} of the points fall in its view"
    inverse = view_share(points, view, np.linalg.inv(view.T_cam_lidar), min_depth)
    if inverse >= max(10 * share, ALMOST_NONE * 4):
        return f"{line}; the inverse of its T_cam_lidar puts {inverse:.0%} in view: is it camera-to-LiDAR?"
    return f"{line}: check its T_cam_lidar (LiDAR frame to camera frame: camera x right, y down, z forward)"


def intensity_warning(intensity: np.ndarray, mean: float, std: float, source: str) -> str | None:
    """A line when the cloud's intensities sit far outside the model's normalisation (mean, std of the
    intensity channel), such as a driver's raw uint8 0-255 against a model trained on 0-1 reflectance."""
    finite = intensity[np.isfinite(intensity)]
    if len(finite) == 0 or std <= 0:
        return None
    typical = float(np.percentile(finite, 95))
    if abs(typical - mean) <= INTENSITY_SIGMAS * std:
        return None
    return (f"{source}: intensities reach {typical:.3g} (95th percentile) but the model normalises "
            f"intensity with mean {mean:.3g}, std {std:.3g}: "
            "scale the driver's intensity to the model's range (see README)")


# The rig's stated LiDAR statistics are another sensor's than the model's when a channel's mean lies this
# many of the model's standard deviations away, or a standard deviation differs by this factor (KITTI's
# HDL-64 against the synthetic rig's: 0.4 sigma in depth and x).
NORMALIZATION_SIGMAS = 0.25
NORMALIZATION_STD_RATIO = 1.5
PIPELINE_LIDAR_CHANNELS = ("d", "x", "y", "z", "r")  # what epmf_ros.core.features builds


def class_set_difference(rig_classes: Sequence[str], model_classes: Sequence[str]) -> str:
    """How the rig's class names differ from the model's, in words: the counts, or (equal counts) the
    first class that is another."""
    if len(rig_classes) != len(model_classes):
        return (f"the rig names {len(rig_classes)} classes, the model has {len(model_classes)} "
                f"({', '.join(model_classes[:4])}, ...)")
    index = next(i for i, (a, b) in enumerate(zip(rig_classes, model_classes, strict=True)) if a != b)
    return (f"the rig's class {index} is '{rig_classes[index]}', the model's '{model_classes[index]}' "
            f"({len(rig_classes)} classes each)")


def model_rig_warnings(rig: Rig, info: ModelInfo) -> list[str]:
    """Lines saying that a model was probably made for another rig: the rig's stated LiDAR statistics or
    feature frame are not the model's (the pipeline follows the model, so it runs, but on inputs it never
    saw). An InputError where it cannot work: another class set than the rig names, or input channels the
    pipeline does not build. The node, `epmf overlay --model` and `epmf segment` call it at start-up."""
    if rig.classes_given and tuple(rig.classes) != tuple(info.classes):
        raise InputError(f"{rig.source}: classes: {class_set_difference(rig.classes, info.classes)}: "
                         "a model for another label set")
    if tuple(info.lidar_channels) != PIPELINE_LIDAR_CHANNELS or info.image_channels != "RGB":
        raise InputError(f"the model expects LiDAR channels {','.join(info.lidar_channels)} and image "
                         f"{info.image_channels}; "
                         f"the pipeline builds {','.join(PIPELINE_LIDAR_CHANNELS)} and RGB")
    lines = []
    if rig.feature_frame_given and str(rig.feature_frame) != str(info.feature_frame):
        lines.append(f"{rig.source}: lidar.feature_frame is {rig.feature_frame}, the model was trained on "
                     f"{info.feature_frame}-frame features: "
                     "a model for another rig? (the model's frame is used)")
    if rig.normalization_given:
        mean, std = np.asarray(info.lidar_mean, float), np.asarray(info.lidar_std, float)
        shift = np.abs(np.asarray(rig.lidar_mean, float) - mean) / std
        ratio = np.asarray(rig.lidar_std, float) / std
        shifted = shift > NORMALIZATION_SIGMAS
        scaled = (ratio > NORMALIZATION_STD_RATIO) | (ratio < 1 / NORMALIZATION_STD_RATIO)
        odd = shifted | scaled
        if odd.any():
            k = int(np.argmax(shift + np.abs(np.log(ratio))))
            name = PIPELINE_LIDAR_CHANNELS[k]
            lines.append(f"{rig.source}: lidar.normalization (this LiDAR's statistics) is not the model's "
                         f"({name}: mean {rig.lidar_mean[k]:.3g}, std {rig.lidar_std[k]:.3g} "
                         f"against the model's {mean[k]:.3g}, {std[k]:.3g}): "
                         "a model trained on another sensor? "
                         f"(trained on: {info.trained_on or 'not stated'})")
    return lines


def empty_views_warning(in_view: dict[str, int], n_points: int) -> str | None:
    """A line naming the cameras of which the model's input contract keeps no point of a frame (in_view:
    points kept per camera that had a view), as a model made for another rig's cameras does; None if all
    keep some."""
    empty = [name for name, count in in_view.items() if count == 0]
    if not empty or n_points == 0:
        return None
    return (f"camera{'s' if len(empty) > 1 else ''} {', '.join(empty)}: "
            "the model's input contract keeps no point "
            f"of the frame in view ({n_points} points): a model made for another rig's cameras?")
