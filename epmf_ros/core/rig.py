"""The sensor rig: one YAML per rig, in ROS 2 params-file form, parsed into a validated `Rig`.

This is the only module that knows the YAML keys. Each key's type, default, range and description live
once, in `rig_params.py`; the node declares the parameters listed by `parameter_specs` and hands their
values to `rig_from_parameters`; the tools read the same file with `load_rig`. Nested maps in the file are
the dotted parameter names ROS 2 uses (`camera.front.image_topic`).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from epmf_ros.base.errors import InputError
from epmf_ros.core.ego_motion import pose_matrix
from epmf_ros.core.frame import CameraView
from epmf_ros.core.geometry import CropPolicy, Intrinsics
from epmf_ros.core.model_info import FeatureFrame
from epmf_ros.core.rig_params import (
    CAMERA_PARAMETERS,
    KITTI_LIDAR_MEAN,
    KITTI_LIDAR_STD,
    MAX_IMAGE_PIXELS,
    NODE_NAME,
    PROVIDER_OPTIONS,
    RIG_PARAMETERS,
    ROS_OWN_PARAMETERS,
    ParamSpec,
    ParamValues,
    default_of,
    parameter_specs,
)

__all__ = [  # the table's names too, for the modules that import them from here
    "CAMERA_PARAMETERS", "KITTI_LIDAR_MEAN", "KITTI_LIDAR_STD", "MAX_IMAGE_PIXELS", "NODE_NAME",
    "RIG_PARAMETERS", "Camera", "ParamSpec", "Rig", "SyncSettings", "flatten", "load_rig", "parameter_specs",
    "rig_document", "rig_from_parameters", "with_live_values",
]


@dataclass(frozen=True)
class Camera:
    name: str
    image_topic: str
    info_topic: str
    T_cam_lidar: np.ndarray
    rectified: bool = default_of("rectified", camera=True)
    compressed: bool = default_of("compressed", camera=True)
    time_offset: float = default_of("time_offset", camera=True)
    intrinsics: Intrinsics | None = None

    def view(self, image: np.ndarray | None, intrinsics: Intrinsics | None = None, stamp_ns: int = 0) -> CameraView:
        """This camera's view of a frame; live CameraInfo (`intrinsics`) wins over the rig's."""
        intrinsics = intrinsics or self.intrinsics
        if intrinsics is None:
            raise InputError(f"camera {self.name}: no CameraInfo received and no intrinsics in the rig")
        return CameraView(self.name, image, intrinsics, self.T_cam_lidar, self.rectified, stamp_ns)


@dataclass(frozen=True)
class SyncSettings:
    queue_size: int = default_of("sync.queue_size")
    slop: float = default_of("sync.slop")
    camera_timeout: float = default_of("sync.camera_timeout")
    lidar_timeout: float = default_of("sync.lidar_timeout")


def _default_crop() -> CropPolicy:
    size = default_of("crop.size")
    return CropPolicy(stride=default_of("crop.stride"), size=None if size == [0, 0] else tuple(size),
                      extend_above=default_of("crop.extend_above"))


@dataclass(frozen=True)
class Rig:
    cameras: tuple[Camera, ...]
    lidar_topic: str = default_of("lidar.topic")
    lidar_frame: str = default_of("lidar.frame_id")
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
    provider_options: dict[str, dict[str, Any]] = field(default_factory=lambda: provider_options_of(None))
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
    ego_topic: str = default_of("ego_motion.topic")  # empty: no ego-motion compensation
    T_ego_lidar: np.ndarray = field(default_factory=lambda: np.eye(4))
    max_image_pixels: int = default_of("input.max_image_pixels")
    source: str = "<parameters>"

    def camera(self, name: str) -> Camera:
        for camera in self.cameras:
            if camera.name == name:
                return camera
        raise InputError(f"{self.source}: no camera named {name!r} (cameras: {', '.join(self.camera_names)})")

    @property
    def camera_names(self) -> tuple[str, ...]:
        return tuple(camera.name for camera in self.cameras)

    @property
    def labels_topic(self) -> str:
        """output.topic as the node publishes it (named NODE_NAME, in the root namespace): `~/labels` is
        /segmenter/labels."""
        private = self.output_topic.startswith("~/")
        return f"/{NODE_NAME}/{self.output_topic[2:]}" if private else self.output_topic


def load_rig(path: str | Path, require_model: bool = False) -> Rig:
    """Read and validate a rig YAML; every problem raises InputError naming the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: rig file not found")
    try:
        document = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise InputError(f"{path}: not valid YAML ({str(error).splitlines()[0]})") from None
    if not isinstance(document, dict) or len(document) != 1:
        raise InputError(f"{path}: expected one node section `{NODE_NAME}: ros__parameters: ...`")
    (node, section), = document.items()
    if not isinstance(section, dict) or "ros__parameters" not in section:
        raise InputError(f"{path}: section {node!r} has no ros__parameters")
    values = flatten(section["ros__parameters"] or {})
    return rig_from_parameters(values, base_dir=path.parent, source=str(path), require_model=require_model)


def flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    """Nested maps to ROS 2's dotted parameter names."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def rig_from_parameters(
    values: dict[str, Any], base_dir: Path | None = None, source: str = "<parameters>", require_model: bool = False
) -> Rig:
    """Validate flat parameter values (dotted names) into a Rig.

    Unset values take the table's defaults (rig_params.py). Raises InputError naming `source` and the key
    for a missing, mistyped, out-of-range or unknown key.
    """
    values = {key: value for key, value in values.items() if key not in ROS_OWN_PARAMETERS}
    names = ParamValues(values, source).value("cameras")
    if not names:
        raise InputError(f"{source}: cameras: at least one camera is needed")
    if len(set(names)) != len(names):
        raise InputError(f"{source}: cameras: names repeat")
    get = ParamValues(values, source, names)
    for key in values:
        if key not in get.specs:
            raise InputError(f"{source}: {key}: unknown key{_unknown_key_hint(key, names, set(get.specs))}")
    mean, std = _normalization(get)
    return Rig(
        cameras=tuple(_camera(get, name) for name in names),
        lidar_topic=get.value("lidar.topic"),
        lidar_frame=get.value("lidar.frame_id"),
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
        sync=SyncSettings(
            queue_size=get.value("sync.queue_size"),
            slop=get.value("sync.slop"),
            camera_timeout=get.value("sync.camera_timeout"),
            lidar_timeout=get.value("sync.lidar_timeout"),
        ),
        output_topic=get.value("output.topic"),
        overlay=get.value("output.overlay"),
        max_pending=get.value("output.max_pending"),
        diagnostics_period=get.value("diagnostics.period"),
        ego_topic=get.value("ego_motion.topic"),
        T_ego_lidar=_rigid(get, "ego_motion.T_ego_lidar"),
        max_image_pixels=get.value("input.max_image_pixels"),
        source=source,
    )


def with_live_values(rig: Rig, values: dict[str, Any]) -> Rig:
    """The rig with new values of its live parameters (rig_params `live`), already checked by the table;
    a key that is not live raises KeyError (the caller refused it before)."""
    sync = rig.sync
    top = {"output.overlay": "overlay", "output.max_pending": "max_pending", "diagnostics.period": "diagnostics_period"}
    changes: dict[str, Any] = {}
    offsets = {camera.name: camera.time_offset for camera in rig.cameras}
    for key, value in values.items():
        if key in top:
            changes[top[key]] = value
        elif key in ("sync.slop", "sync.camera_timeout", "sync.lidar_timeout"):
            sync = replace(sync, **{key.removeprefix("sync."): float(value)})
        elif key.startswith("camera.") and key.endswith(".time_offset") and key[7:-12] in offsets:
            offsets[key[7:-12]] = float(value)
        else:
            raise KeyError(key)
    cameras = tuple(replace(camera, time_offset=offsets[camera.name]) for camera in rig.cameras)
    return replace(rig, sync=sync, cameras=cameras, **changes)


def provider_options_of(get: ParamValues | None, base_dir: Path | None = None) -> dict[str, dict[str, Any]]:
    """model.provider_options.<provider>.<option> as provider -> option -> value (the table's defaults
    without `get`); a relative engine cache folder is taken from the rig file's folder, as model.path is."""
    options: dict[str, dict[str, Any]] = {}
    for spec in RIG_PARAMETERS:
        if spec.name.startswith(PROVIDER_OPTIONS):
            provider, option = spec.name[len(PROVIDER_OPTIONS):].split(".", 1)
            value = spec.default if get is None else get.value(spec.name)
            if option == "trt_engine_cache_path" and value and base_dir is not None and not Path(value).is_absolute():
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
        raise InputError(f"{get.source}: crop.size: {size} is not a positive multiple of crop.stride {stride}")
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
    if require_model and not path.is_file():
        raise InputError(f"{get.source}: model.path: file not found: {path}")
    return path


def _feature_frame(get: ParamValues) -> FeatureFrame:
    feature_frame = get.value("lidar.feature_frame")
    try:
        return FeatureFrame(feature_frame)
    except ValueError:
        raise InputError(f"{get.source}: lidar.feature_frame: expected lidar or camera, "
                         f"got {feature_frame!r}") from None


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
    return Camera(
        name=name,
        image_topic=get.value(key + "image_topic"),
        info_topic=get.value(key + "info_topic"),
        T_cam_lidar=_extrinsic(get, name),
        rectified=get.value(key + "rectified"),
        compressed=get.value(key + "compressed"),
        time_offset=get.value(key + "time_offset"),
        intrinsics=_intrinsics(get, key + "intrinsics."),
    )


def _extrinsic(get: ParamValues, name: str) -> np.ndarray:
    """camera.<name>.T_cam_lidar (4x4 row-major), or translation + rotation (a quaternion [x, y, z, w])."""
    key = f"camera.{name}."
    matrix = get.value(key + "T_cam_lidar")
    translation = get.value(key + "translation")
    rotation = get.value(key + "rotation")
    if matrix is not None and (translation is not None or rotation is not None):
        raise InputError(f"{get.source}: {key}T_cam_lidar: give either T_cam_lidar or translation + rotation")
    if matrix is not None:
        if len(matrix) != 16:
            raise InputError(f"{get.source}: {key}T_cam_lidar: expected 16 values (4x4 row-major), got {len(matrix)}")
        T = np.array(matrix, dtype=np.float64).reshape(4, 4)
        if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
            raise InputError(f"{get.source}: {key}T_cam_lidar: last row must be [0, 0, 0, 1]")
    elif translation is not None and rotation is not None:
        if len(translation) != 3:
            raise InputError(f"{get.source}: {key}translation: expected 3 values, got {len(translation)}")
        if len(rotation) != 4:
            raise InputError(f"{get.source}: {key}rotation: expected a quaternion [x, y, z, w], got {len(rotation)}")
        norm = float(np.linalg.norm(rotation))
        if abs(norm - 1.0) > 1e-3:
            raise InputError(f"{get.source}: {key}rotation: quaternion norm is {norm:.4f}, not 1")
        T = pose_matrix(translation, rotation)
    else:
        raise InputError(f"{get.source}: camera {name}: no extrinsics (T_cam_lidar, or translation + rotation)")
    R = T[:3, :3]
    error = float(np.abs(R.T @ R - np.eye(3)).max())
    if error > 1e-4 or np.linalg.det(R) < 0:
        what = "T_cam_lidar" if matrix is not None else "rotation"
        raise InputError(f"{get.source}: {key}{what}: rotation is not orthonormal (|R^T R - I| = {error:.2g})")
    return T


def _rigid(get: ParamValues, key: str) -> np.ndarray:
    """An optional 4x4 row-major rigid transform (identity when unset)."""
    T = get.matrix(key, (4, 4))
    if T is None:
        return np.eye(4)
    R = T[:3, :3]
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6) or np.abs(R.T @ R - np.eye(3)).max() > 1e-4:
        raise InputError(f"{get.source}: {key}: not a rigid transform (orthonormal rotation, last row 0 0 0 1)")
    return T


def _intrinsics(get: ParamValues, key: str) -> Intrinsics | None:
    """camera.<name>.intrinsics.*: None when none is given; width, height and K or P when any is."""
    width = get.value(key + "width")
    height = get.value(key + "height")
    K = get.matrix(key + "K", (3, 3))
    P = get.matrix(key + "P", (3, 4))
    if width is None and height is None and K is None and P is None:
        return None
    if width is None or height is None or (K is None and P is None):
        raise InputError(f"{get.source}: {key[:-1]}: needs width, height and K or P")
    if K is None:
        K = P[:, :3]
    if P is None:
        P = np.hstack([K, np.zeros((3, 1))])
    R = get.matrix(key + "R", (3, 3))
    intrinsics = Intrinsics(
        width=width,
        height=height,
        K=K,
        P=P,
        R=np.eye(3) if R is None else R,
        D=np.array(get.value(key + "D") or [], dtype=np.float64),
        distortion_model=get.value(key + "distortion_model"),
    )
    intrinsics.validate(f"{get.source}: {key[:-1]}")
    return intrinsics


def rig_document(rig: Rig, note: str = "") -> str:
    """A Rig as a YAML file load_rig reads back (what `epmf convert` writes beside a bag), comment first."""
    def flat(matrix: np.ndarray) -> list[float]:
        return [float(v) for v in np.asarray(matrix).reshape(-1)]

    cameras = {}
    for camera in rig.cameras:
        entry: dict[str, Any] = {"image_topic": camera.image_topic, "info_topic": camera.info_topic,
                                 "compressed": camera.compressed, "rectified": camera.rectified,
                                 "time_offset": camera.time_offset, "T_cam_lidar": flat(camera.T_cam_lidar)}
        if camera.intrinsics is not None:
            i = camera.intrinsics
            entry["intrinsics"] = {"width": i.width, "height": i.height, "K": flat(i.K), "D": flat(i.D),
                                   "distortion_model": i.distortion_model, "R": flat(i.R), "P": flat(i.P)}
        cameras[camera.name] = entry
    params: dict[str, Any] = {
        "lidar": {"topic": rig.lidar_topic, "frame_id": rig.lidar_frame,
                  "feature_frame": FeatureFrame(rig.feature_frame).value,
                  "normalization": {"mean": flat(rig.lidar_mean), "std": flat(rig.lidar_std)}},
        "projection": {"min_depth": rig.min_depth},
        "cameras": list(rig.camera_names),
        "camera": cameras,
        "classes": list(rig.classes),
        "crop": {"stride": rig.crop.stride, "size": list(rig.crop.size or (0, 0)),
                 "extend_above": rig.crop.extend_above},
        "sync": {"queue_size": rig.sync.queue_size, "slop": rig.sync.slop,
                 "camera_timeout": rig.sync.camera_timeout, "lidar_timeout": rig.sync.lidar_timeout},
    }
    if rig.model_path is not None:
        params["model"] = {"path": str(rig.model_path)}
    if rig.ego_topic:
        params["ego_motion"] = {"topic": rig.ego_topic, "T_ego_lidar": flat(rig.T_ego_lidar)}
    comment = "".join(f"# {line}\n" for line in note.splitlines())
    document = {NODE_NAME: {"ros__parameters": params}}
    return comment + yaml.safe_dump(document, sort_keys=False, width=200, default_flow_style=None)
