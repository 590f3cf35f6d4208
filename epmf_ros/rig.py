"""The sensor rig: one YAML per rig, in ROS 2 params-file form, parsed into a validated `Rig`.

This is the only module that knows the YAML keys. The node declares the parameters listed by
`parameter_specs` and hands their values to `rig_from_parameters`; the tools read the same file with
`load_rig`. Nested maps in the file are the dotted parameter names ROS 2 uses (`camera.front.image_topic`).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from epmf_ros.errors import InputError
from epmf_ros.frame import CameraView
from epmf_ros.geometry import CropPolicy, Intrinsics
from epmf_ros.labels import CLASS_NAMES

NODE_NAME = "segmenter"
# The largest image a CameraInfo may declare (`input.max_image_pixels`): the CAC window and the feature images
# are sized from it, so a message claiming 40000 x 40000 must not get that far.
MAX_IMAGE_PIXELS = 4096 * 4096

# SemanticKITTI's LiDAR feature statistics (d, x, y, z, r), as the EPMF authors computed them.
KITTI_LIDAR_MEAN = (12.12, 10.88, 0.23, -1.04, 0.21)
KITTI_LIDAR_STD = (12.32, 11.47, 6.91, 0.86, 0.16)


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any  # None: optional, no default (its ROS type comes from `kind`)
    kind: str  # string | bool | integer | double | double_array | string_array | integer_array
    description: str


RIG_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("lidar.topic", "/points", "string", "PointCloud2 topic of the LiDAR"),
    ParamSpec("lidar.frame_id", "lidar", "string", "frame of the LiDAR cloud, for the output header check"),
    ParamSpec("lidar.normalization.mean", list(KITTI_LIDAR_MEAN), "double_array",
              "mean of the (d, x, y, z, r) LiDAR features, used when training on this rig"),
    ParamSpec("lidar.normalization.std", list(KITTI_LIDAR_STD), "double_array",
              "standard deviation of the (d, x, y, z, r) LiDAR features"),
    ParamSpec("lidar.feature_frame", "lidar", "string",
              "frame of the x, y, z feature channels: lidar, or camera (view-invariant, for multi-camera rigs)"),
    ParamSpec("projection.min_depth", 0.1, "double", "points nearer than this camera depth (m) are not projected"),
    ParamSpec("cameras", None, "string_array", "names of the cameras; each has its camera.<name>.* keys"),
    ParamSpec("crop.stride", 32, "integer", "the CAC window is padded to a multiple of this (the net's stride)"),
    ParamSpec("crop.size", [0, 0], "integer_array",
              "fixed CAC window [height, width] for a fixed-size model; [0, 0] sizes it to the points"),
    ParamSpec("crop.extend_above", 0, "integer",
              "rows above the image the window may cover when the LiDAR sees higher than the camera"),
    ParamSpec("model.path", "", "string", "ONNX model, relative to this file's folder"),
    ParamSpec("model.providers", ["CPUExecutionProvider"], "string_array",
              "ONNX Runtime execution providers, in order of preference"),
    ParamSpec("model.threads", 0, "integer", "intra-op threads of the ONNX Runtime session; 0 = all cores"),
    ParamSpec("classes", list(CLASS_NAMES), "string_array", "training class names; index 0 is unlabelled"),
    ParamSpec("sync.queue_size", 10, "integer", "messages kept per topic while waiting for a match"),
    ParamSpec("sync.slop", 0.05, "double", "largest stamp difference (s) between a cloud and an image"),
    ParamSpec("sync.camera_timeout", 0.5, "double",
              "a camera silent this long (s) is fused with a blank image and the frame flagged degraded"),
    ParamSpec("sync.lidar_timeout", 1.0, "double", "warn when no cloud arrived for this long (s)"),
    ParamSpec("output.topic", "~/labels", "string", "labelled PointCloud2 topic"),
    ParamSpec("output.overlay", False, "bool", "also publish one overlay Image per camera (~/overlay/<name>)"),
    ParamSpec("output.max_pending", 1, "integer",
              "frames waiting for inference; older ones are dropped (1: always the newest, the least latency)"),
    ParamSpec("diagnostics.period", 1.0, "double", "seconds between /diagnostics messages"),
    ParamSpec("ego_motion.topic", "", "string",
              "nav_msgs/Odometry of the vehicle pose in a fixed frame; when set, each camera's T_cam_lidar is "
              "formed at the camera's stamp (ego-motion compensation); empty: the static extrinsics"),
    ParamSpec("ego_motion.T_ego_lidar", None, "double_array",
              "LiDAR-to-vehicle transform (4x4 row-major) of the frame the poses are of; default identity "
              "(the poses are the LiDAR's own)"),
    ParamSpec("input.max_image_pixels", MAX_IMAGE_PIXELS, "integer",
              "largest width x height a CameraInfo may declare; a larger one is dropped, the last good one kept"),
)

CAMERA_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("image_topic", None, "string", "sensor_msgs/Image (or CompressedImage) topic"),
    ParamSpec("info_topic", None, "string", "sensor_msgs/CameraInfo topic"),
    ParamSpec("compressed", False, "bool", "the image topic carries sensor_msgs/CompressedImage (jpeg, png)"),
    ParamSpec("T_cam_lidar", None, "double_array", "LiDAR-to-camera transform, 4x4 row-major (16 values)"),
    ParamSpec("translation", None, "double_array", "LiDAR-to-camera translation [x, y, z] (m), with rotation"),
    ParamSpec("rotation", None, "double_array", "LiDAR-to-camera rotation quaternion [x, y, z, w]"),
    ParamSpec("rectified", True, "bool", "the image is rectified (use P . R); else K and D are applied"),
    ParamSpec("time_offset", 0.0, "double", "added to the image stamp before matching it with a cloud (s)"),
    ParamSpec("intrinsics.width", None, "integer", "image width, for offline use (CameraInfo wins live)"),
    ParamSpec("intrinsics.height", None, "integer", "image height, for offline use"),
    ParamSpec("intrinsics.K", None, "double_array", "3x3 camera matrix, row-major"),
    ParamSpec("intrinsics.D", None, "double_array", "distortion coefficients"),
    ParamSpec("intrinsics.distortion_model", "plumb_bob", "string", "plumb_bob, rational_polynomial, ..."),
    ParamSpec("intrinsics.R", None, "double_array", "3x3 rectification rotation, row-major"),
    ParamSpec("intrinsics.P", None, "double_array", "3x4 projection matrix, row-major"),
)


@dataclass(frozen=True)
class Camera:
    name: str
    image_topic: str
    info_topic: str
    T_cam_lidar: np.ndarray
    rectified: bool = True
    compressed: bool = False
    time_offset: float = 0.0
    intrinsics: Intrinsics | None = None

    def view(self, image: np.ndarray | None, intrinsics: Intrinsics | None = None, stamp_ns: int = 0) -> CameraView:
        """This camera's view of a frame; live CameraInfo (`intrinsics`) wins over the rig's."""
        intrinsics = intrinsics or self.intrinsics
        if intrinsics is None:
            raise InputError(f"camera {self.name}: no CameraInfo received and no intrinsics in the rig")
        return CameraView(self.name, image, intrinsics, self.T_cam_lidar, self.rectified, stamp_ns)


@dataclass(frozen=True)
class SyncSettings:
    queue_size: int = 10
    slop: float = 0.05
    camera_timeout: float = 0.5
    lidar_timeout: float = 1.0


@dataclass(frozen=True)
class Rig:
    cameras: tuple[Camera, ...]
    lidar_topic: str = "/points"
    lidar_frame: str = "lidar"
    lidar_mean: np.ndarray = field(default_factory=lambda: np.array(KITTI_LIDAR_MEAN))
    lidar_std: np.ndarray = field(default_factory=lambda: np.array(KITTI_LIDAR_STD))
    feature_frame: str = "lidar"
    min_depth: float = 0.1
    crop: CropPolicy = CropPolicy()
    model_path: Path | None = None
    providers: tuple[str, ...] = ("CPUExecutionProvider",)
    threads: int = 0
    classes: tuple[str, ...] = CLASS_NAMES
    classes_given: bool = False  # the file names its classes; else the model's class set is used
    sync: SyncSettings = SyncSettings()
    output_topic: str = "~/labels"
    overlay: bool = False
    max_pending: int = 1
    diagnostics_period: float = 1.0
    ego_topic: str = ""  # empty: no ego-motion compensation
    T_ego_lidar: np.ndarray = field(default_factory=lambda: np.eye(4))
    max_image_pixels: int = MAX_IMAGE_PIXELS
    source: str = "<parameters>"

    def camera(self, name: str) -> Camera:
        for camera in self.cameras:
            if camera.name == name:
                return camera
        raise InputError(f"{self.source}: no camera named {name!r} (cameras: {', '.join(self.camera_names)})")

    @property
    def camera_names(self) -> tuple[str, ...]:
        return tuple(camera.name for camera in self.cameras)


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


def parameter_specs(camera_names: list[str] | tuple[str, ...]) -> list[ParamSpec]:
    """Every parameter a rig with these cameras has, with its default and description."""
    specs = list(RIG_PARAMETERS)
    for name in camera_names:
        specs += [ParamSpec(f"camera.{name}.{s.name}", s.default, s.kind, s.description) for s in CAMERA_PARAMETERS]
    return specs


def rig_from_parameters(
    values: dict[str, Any], base_dir: Path | None = None, source: str = "<parameters>", require_model: bool = False
) -> Rig:
    """Validate flat parameter values (dotted names) into a Rig. Unset values take their defaults."""
    get = _Getter(values, source)
    names = get.list("cameras", str, required=True)
    if not names:
        raise InputError(f"{source}: cameras: at least one camera is needed")
    if len(set(names)) != len(names):
        raise InputError(f"{source}: cameras: names repeat")
    known = {spec.name for spec in parameter_specs(names)}
    for key in values:
        if key not in known:
            raise InputError(f"{source}: {key}: unknown key{_unknown_key_hint(key, names, known)}")

    mean = get.vector("lidar.normalization.mean", 5, KITTI_LIDAR_MEAN)
    std = get.vector("lidar.normalization.std", 5, KITTI_LIDAR_STD)
    if np.any(std <= 0):
        raise InputError(f"{source}: lidar.normalization.std: every value must be positive")
    size = get.list("crop.size", int) or [0, 0]
    if len(size) != 2 or min(size) < 0:
        raise InputError(f"{source}: crop.size: expected [height, width], got {size}")
    stride = get.integer("crop.stride", 32, minimum=1)
    if size != [0, 0] and (size[0] % stride or size[1] % stride or 0 in size):
        raise InputError(f"{source}: crop.size: {size} is not a positive multiple of crop.stride {stride}")
    crop = CropPolicy(
        stride=stride,
        size=None if size == [0, 0] else (size[0], size[1]),
        extend_above=get.integer("crop.extend_above", 0, minimum=0),
    )
    model = get.string("model.path", "")
    model_path = None
    if model:
        model_path = Path(model) if Path(model).is_absolute() or base_dir is None else (base_dir / model).resolve()
        if require_model and not model_path.is_file():
            raise InputError(f"{source}: model.path: file not found: {model_path}")
    elif require_model:
        raise InputError(f"{source}: model.path: no model given")
    feature_frame = get.string("lidar.feature_frame", "lidar")
    if feature_frame not in ("lidar", "camera"):
        raise InputError(f"{source}: lidar.feature_frame: expected lidar or camera, got {feature_frame!r}")
    classes = tuple(get.list("classes", str) or CLASS_NAMES)
    if len(classes) < 2:
        raise InputError(f"{source}: classes: need at least two (index 0 is unlabelled)")

    return Rig(
        cameras=tuple(_camera(get, name) for name in names),
        lidar_topic=get.string("lidar.topic", "/points"),
        lidar_frame=get.string("lidar.frame_id", "lidar"),
        lidar_mean=mean,
        lidar_std=std,
        feature_frame=feature_frame,
        min_depth=get.number("projection.min_depth", 0.1, minimum=0.0),
        crop=crop,
        model_path=model_path,
        providers=tuple(get.list("model.providers", str) or ["CPUExecutionProvider"]),
        threads=get.integer("model.threads", 0, minimum=0),
        classes=classes,
        classes_given=values.get("classes") is not None,
        sync=SyncSettings(
            queue_size=get.integer("sync.queue_size", 10, minimum=1),
            slop=get.number("sync.slop", 0.05, minimum=0.0),
            camera_timeout=get.number("sync.camera_timeout", 0.5, minimum=0.0),
            lidar_timeout=get.number("sync.lidar_timeout", 1.0, minimum=0.0),
        ),
        output_topic=get.string("output.topic", "~/labels"),
        overlay=get.boolean("output.overlay", False),
        max_pending=get.integer("output.max_pending", 1, minimum=1),
        diagnostics_period=get.number("diagnostics.period", 1.0, minimum=0.01),
        ego_topic=get.string("ego_motion.topic", ""),
        T_ego_lidar=_rigid(get, "ego_motion.T_ego_lidar"),
        max_image_pixels=get.integer("input.max_image_pixels", MAX_IMAGE_PIXELS, minimum=1),
        source=source,
    )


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


def _camera(get: _Getter, name: str) -> Camera:
    key = f"camera.{name}."
    image_topic = get.string(key + "image_topic", None, required=True)
    info_topic = get.string(key + "info_topic", None, required=True)
    matrix = get.list(key + "T_cam_lidar", float)
    translation = get.list(key + "translation", float)
    rotation = get.list(key + "rotation", float)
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
        T = np.eye(4)
        T[:3, :3] = quaternion_to_matrix(np.array(rotation) / norm)
        T[:3, 3] = translation
    else:
        raise InputError(f"{get.source}: camera {name}: no extrinsics (T_cam_lidar, or translation + rotation)")
    R = T[:3, :3]
    error = float(np.abs(R.T @ R - np.eye(3)).max())
    if error > 1e-4 or np.linalg.det(R) < 0:
        what = "T_cam_lidar" if matrix is not None else "rotation"
        raise InputError(f"{get.source}: {key}{what}: rotation is not orthonormal (|R^T R - I| = {error:.2g})")
    return Camera(
        name=name,
        image_topic=image_topic,
        info_topic=info_topic,
        T_cam_lidar=T,
        rectified=get.boolean(key + "rectified", True),
        compressed=get.boolean(key + "compressed", False),
        time_offset=get.number(key + "time_offset", 0.0),
        intrinsics=_intrinsics(get, key + "intrinsics."),
    )


def _rigid(get: _Getter, key: str) -> np.ndarray:
    """An optional 4x4 row-major rigid transform (identity when unset)."""
    T = get.matrix(key, (4, 4))
    if T is None:
        return np.eye(4)
    R = T[:3, :3]
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6) or np.abs(R.T @ R - np.eye(3)).max() > 1e-4:
        raise InputError(f"{get.source}: {key}: not a rigid transform (orthonormal rotation, last row 0 0 0 1)")
    return T


def _intrinsics(get: _Getter, key: str) -> Intrinsics | None:
    width = get.integer(key + "width", None)
    height = get.integer(key + "height", None)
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
    D = get.list(key + "D", float) or []
    intrinsics = Intrinsics(
        width=width,
        height=height,
        K=K,
        P=P,
        R=np.eye(3) if R is None else R,
        D=np.array(D, dtype=np.float64),
        distortion_model=get.string(key + "distortion_model", "plumb_bob"),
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
        "lidar": {"topic": rig.lidar_topic, "frame_id": rig.lidar_frame, "feature_frame": rig.feature_frame,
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


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion [x, y, z, w]."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


class _Getter:
    """Typed access to flat parameter values, with one-line errors naming the key."""

    def __init__(self, values: dict[str, Any], source: str):
        self.values = values
        self.source = source

    def _raw(self, key: str, required: bool) -> Any:
        value = self.values.get(key)
        if value is None and required:
            raise InputError(f"{self.source}: {key}: missing")
        return value

    def _fail(self, key: str, expected: str, value: Any) -> None:
        raise InputError(f"{self.source}: {key}: expected {expected}, got {value!r}")

    def string(self, key: str, default: str | None, required: bool = False) -> str | None:
        value = self._raw(key, required)
        if value is None:
            return default
        if not isinstance(value, str):
            self._fail(key, "a string", value)
        return value

    def boolean(self, key: str, default: bool) -> bool:
        value = self._raw(key, False)
        if value is None:
            return default
        if not isinstance(value, bool):
            self._fail(key, "true or false", value)
        return value

    def integer(self, key: str, default: int | None, minimum: int | None = None) -> int | None:
        value = self._raw(key, False)
        if value is None:
            return default
        if isinstance(value, bool) or not isinstance(value, int):
            self._fail(key, "an integer", value)
        if minimum is not None and value < minimum:
            self._fail(key, f"an integer >= {minimum}", value)
        return value

    def number(self, key: str, default: float, minimum: float | None = None) -> float:
        value = self._raw(key, False)
        if value is None:
            return default
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            self._fail(key, "a number", value)
        if minimum is not None and value < minimum:
            self._fail(key, f"a number >= {minimum}", value)
        return float(value)

    def list(self, key: str, kind: type, required: bool = False) -> list | None:
        value = self._raw(key, required)
        if value is None:
            return None
        if not isinstance(value, (list, tuple)):
            self._fail(key, "a list", value)
        out = []
        for item in value:
            if kind is float and isinstance(item, (int, float)) and not isinstance(item, bool):
                if not np.isfinite(item):
                    self._fail(key, "finite numbers", value)
                out.append(float(item))
            elif kind is int and isinstance(item, int) and not isinstance(item, bool):
                out.append(item)
            elif kind is str and isinstance(item, str):
                out.append(item)
            else:
                self._fail(key, f"a list of {kind.__name__}", value)
        return out

    def vector(self, key: str, length: int, default: tuple[float, ...]) -> np.ndarray:
        value = self.list(key, float)
        if value is None:
            return np.array(default, dtype=np.float64)
        if len(value) != length:
            raise InputError(f"{self.source}: {key}: expected {length} values, got {len(value)}")
        return np.array(value, dtype=np.float64)

    def matrix(self, key: str, shape: tuple[int, int]) -> np.ndarray | None:
        value = self.list(key, float)
        if value is None:
            return None
        if len(value) != shape[0] * shape[1]:
            raise InputError(
                f"{self.source}: {key}: expected a {shape[0]}x{shape[1]} matrix ({shape[0] * shape[1]} values), "
                f"got {len(value)} values"
            )
        return np.array(value, dtype=np.float64).reshape(shape)
