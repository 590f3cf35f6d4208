"""Flat rig parameters (dotted names) validated into a `Rig`: the only code that knows the keys' meaning.

Each key's type, default, range and description live once, in `rig_params.py`; the node declares the
parameters listed by `parameter_specs` and hands their values to `rig_from_parameters`; the tools read the
same values from a file with `yaml_file.load_rig`. The calibration keys are read by `calibration.py`.
"""

from __future__ import annotations

import difflib
import os
from pathlib import Path
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.deskew import SweepClock
from epmf_ros.core.geometry import CropPolicy
from epmf_ros.core.model_info import FeatureFrame
from epmf_ros.core.rig.calibration import camera_extrinsic, camera_intrinsics, mounting
from epmf_ros.core.rig.model import Camera, FilteredOutput, Rig, SyncSettings
from epmf_ros.core.rig_params import CAMERA_PARAMETERS, ParamValues, is_ros_own, provider_option_specs


def rig_from_parameters(values: dict[str, Any], base_dir: Path | None = None, source: str = "<parameters>",
                        require_model: bool = False) -> Rig:
    """Validate flat parameter values (dotted names) into a Rig.

    Unset values take the table's defaults (rig_params.py). Raises InputError naming `source` and the key
    for a missing, mistyped, out-of-range or unknown key. rclpy's own parameters (`is_ros_own`) are skipped.
    """
    values = {key: value for key, value in values.items() if not is_ros_own(key)}
    get, names = _checked_keys(values, source)
    mean, std = _normalization(get)
    return Rig(
        cameras=tuple(_camera(get, name) for name in names),
        lidar_topic=get.value("lidar.topic"),
        lidar_frame=get.value("lidar.frame_id"),
        lidar_frame_given=values.get("lidar.frame_id") is not None,
        lidar_mean=mean,
        lidar_std=std,
        feature_frame=_feature_frame(get),
        min_depth=get.value("projection.min_depth"),
        crop=_crop(get),
        model_path=_model_path(get, base_dir, require_model),
        providers=tuple(get.value_or_default("model.providers")),
        threads=get.value("model.threads"),
        require_providers=get.value("model.require_providers"),
        prepare=get.value("model.prepare"),
        provider_options=provider_options_of(get, base_dir),
        classes=_classes(get),
        classes_given=values.get("classes") is not None,
        normalization_given=values.get("lidar.normalization.mean") is not None,
        feature_frame_given=values.get("lidar.feature_frame") is not None,
        sync=_sync(get),
        output_topic=get.value("output.topic"),
        overlay=get.value("output.overlay"),
        max_pending=get.value("output.max_pending"),
        diagnostics_period=get.value("diagnostics.period"),
        processing_warn_ms=get.value("diagnostics.processing_warn_ms"),
        processing_error_ms=get.value("diagnostics.processing_error_ms"),
        lazy=get.value("output.lazy"),
        filtered=_filtered(get),
        ego_topic=get.value("ego_motion.topic"),
        T_ego_lidar=mounting(get, "ego_motion.T_ego_lidar"),
        ego_mounting_given=values.get("ego_motion.T_ego_lidar") is not None,
        ego_source=get.value("ego_motion.source"),
        ego_fixed_frame=get.value("ego_motion.fixed_frame"),
        ego_base_frame=get.value("ego_motion.base_frame"),
        sweep=SweepClock(get.value("lidar.time_field"), get.value("lidar.time_unit"),
                         get.value("lidar.time_reference"), get.value("lidar.sweep_period")),
        max_image_pixels=get.value("input.max_image_pixels"),
        decode_threads=get.value("input.decode_threads"),
        gpu_decode=get.value("input.gpu_decode"),
        source=source,
    )


def _checked_keys(values: dict[str, Any], source: str) -> tuple[ParamValues, list[str]]:
    """The values' reader and the camera names; an InputError for no camera, a repeated one or an unknown
    key (with the nearest known one)."""
    names = ParamValues(values, source).value("cameras")
    if not names:
        raise InputError(f"{source}: cameras: at least one camera is needed")
    if len(set(names)) != len(names):
        raise InputError(f"{source}: cameras: names repeat")
    get = ParamValues(values, source, names)
    for key in values:
        if key not in get.specs:
            raise InputError(f"{source}: {key}: unknown key{_unknown_key_hint(key, names, set(get.specs))}")
    return get, names


def _sync(get: ParamValues) -> SyncSettings:
    return SyncSettings(
        queue_size=get.value("sync.queue_size"),
        slop=get.value("sync.slop"),
        camera_timeout=get.value("sync.camera_timeout"),
        lidar_timeout=get.value("sync.lidar_timeout"),
    )


def provider_options_of(get: ParamValues, base_dir: Path | None = None) -> dict[str, dict[str, Any]]:
    """model.provider_options.<provider>.<option> as provider -> option -> value (the table's defaults are
    `rig_params.default_provider_options`); a relative engine cache folder is taken from the rig file's
    folder, as model.path is."""
    options: dict[str, dict[str, Any]] = {}
    for provider, option, spec in provider_option_specs():
        value = get.value(spec.name)
        is_folder = option == "trt_engine_cache_path" and bool(value)
        if is_folder and base_dir is not None and not Path(value).is_absolute():
            value = str((base_dir / value).resolve())
        options.setdefault(provider, {})[option] = value
    return options


def _normalization(get: ParamValues) -> tuple[np.ndarray, np.ndarray]:
    mean = get.vector("lidar.normalization.mean", 5)
    std = get.vector("lidar.normalization.std", 5)
    if np.any(std <= 0):
        raise InputError(f"{get.source}: lidar.normalization.std: every value must be positive")
    return mean, std


def _crop(get: ParamValues) -> CropPolicy:
    size = get.value_or_default("crop.size")
    if len(size) != 2 or min(size) < 0:
        raise InputError(f"{get.source}: crop.size: expected [height, width], got {size}")
    stride = get.value("crop.stride")
    if size != [0, 0] and (size[0] % stride or size[1] % stride or 0 in size):
        raise InputError(f"{get.source}: crop.size: {size} is not a positive multiple of "
                         f"crop.stride {stride}")
    return CropPolicy(stride=stride, size=None if size == [0, 0] else (size[0], size[1]),
                      extend_above=get.value("crop.extend_above"))


def _model_path(get: ParamValues, base_dir: Path | None, require_model: bool) -> Path | None:
    """model.path, relative to the rig file's folder; with `require_model`, a file that exists."""
    model = get.value("model.path")
    if not model:
        if require_model:
            raise InputError(f"{get.source}: model.path: no model given")
        return None
    path = Path(model) if Path(model).is_absolute() or base_dir is None else (base_dir / model).resolve()
    if require_model:
        check_model_file(path, get.source, _relative_hint(model, base_dir))
    return path


def check_model_file(path: Path, source: str, hint: str = "") -> None:
    """An InputError naming `source` (the file or `-p` that gave model.path) unless `path` is a file."""
    if path.is_dir():
        raise InputError(f"{source}: model.path: {path}: is a folder, not a model file")
    if not path.is_file():
        raise InputError(f"{source}: model.path: file not found: {path}{hint}")


def _relative_hint(model: str, base_dir: Path | None) -> str:
    """Why a relative model.path missed: it is the rig file's, not the working directory's; and what to write
    when the working directory holds the file."""
    if Path(model).is_absolute() or base_dir is None:
        return ""
    hint = f" (a relative model.path is taken from the rig file's folder, {base_dir}/"
    if (Path.cwd() / model).is_file():
        hint += f"; write {os.path.relpath(Path.cwd() / model, base_dir)}"
    return hint + ")"


def _feature_frame(get: ParamValues) -> FeatureFrame:
    feature_frame = get.value("lidar.feature_frame")
    try:
        return FeatureFrame(feature_frame)
    except ValueError:
        raise InputError(f"{get.source}: lidar.feature_frame: expected lidar or camera, "
                         f"got {feature_frame!r}") from None


def _filtered(get: ParamValues) -> FilteredOutput:
    """output.filtered.*: one of keep_classes and drop_classes (the names are the model's, checked at
    configure, when the model is known)."""
    keep, drop = get.value("output.filtered.keep_classes"), get.value("output.filtered.drop_classes")
    if keep is not None and drop is not None:
        raise InputError(f"{get.source}: output.filtered.keep_classes and output.filtered.drop_classes: "
                         "give one of them, not both")
    return FilteredOutput(topic=get.value("output.filtered.topic"),
                          keep_classes=None if keep is None else tuple(keep),
                          drop_classes=None if drop is None else tuple(drop),
                          keep_unseen=get.value("output.filtered.keep_unseen"))


def _classes(get: ParamValues) -> tuple[str, ...]:
    classes = tuple(get.value_or_default("classes"))
    if len(classes) < 2:
        raise InputError(f"{get.source}: classes: need at least two (index 0 is unlabelled)")
    return classes


def _unknown_key_hint(key: str, cameras: list[str], known: set[str]) -> str:
    """Why a key is unknown: the nearest known key, or a camera `cameras` does not list (and the listed name
    it may be a typo of)."""
    def closest(word: str, choices: list[str] | set[str]) -> str | None:
        found = difflib.get_close_matches(word, sorted(choices), n=1, cutoff=0.6)
        return found[0] if found else None

    if key.startswith("camera.") and key.count(".") >= 2:
        camera, rest = key.split(".", 2)[1:]
        if camera in cameras:
            near = closest(rest, [spec.name for spec in CAMERA_PARAMETERS])
            return f" (did you mean camera.{camera}.{near}?)" if near else ""
        near_camera = closest(camera, cameras)
        if near_camera and camera not in cameras:
            return (f" (camera {camera!r} is not in `cameras` [{', '.join(cameras)}]: "
                    f"is {near_camera!r} a typo of it, or the other way round?)")
        return f" (camera {camera!r} is not listed in `cameras` [{', '.join(cameras)}])"
    near = closest(key, {name for name in known if not name.startswith("camera.")})
    return f" (did you mean {near}?)" if near else ""


def _camera(get: ParamValues, name: str) -> Camera:
    key = f"camera.{name}."
    extrinsics = get.value(key + "extrinsics") or get.value("extrinsics")
    given = any(get.values.get(key + entry) is not None
                for entry in ("T_cam_lidar", "translation", "rotation"))
    return Camera(
        name=name,
        image_topic=get.value(key + "image_topic"),
        info_topic=get.value(key + "info_topic"),
        # from TF, a file's own extrinsic is optional: given, it is compared with TF's at the first frame
        T_cam_lidar=camera_extrinsic(get, name) if extrinsics == "yaml" or given else None,
        extrinsics=extrinsics,
        frame_id=get.value(key + "frame_id") or "",
        rectified=get.value(key + "rectified"),
        compressed=get.value(key + "compressed"),
        time_offset=get.value(key + "time_offset"),
        intrinsics=camera_intrinsics(get, key + "intrinsics."),
    )


