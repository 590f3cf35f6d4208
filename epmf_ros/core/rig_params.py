"""The rig's parameters, each written once: name, type, default, range and description.

`RIG_PARAMETERS` and `CAMERA_PARAMETERS` are the one source. `ParamValues` reads flat parameter values
(dotted names) against them, so the rig parser takes every default, type check and bound from the table;
the node builds its ROS parameter descriptors from the same entries (`epmf_ros/ros/parameters.py`), and
the dataclasses of `rig/model.py` take their defaults through `default_of` and `default_provider_options`.
`is_ros_own` tells rclpy's own parameters from the rig's.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.labels import CLASS_NAMES

NODE_NAME = "segmenter"
# rclpy's own parameters, declared by every node: not the rig's, and skipped where a rig file holds them
# (a `ros2 param dump` of the node does). Ask `is_ros_own`, which knows rclpy's QoS overrides too.
_ROS_OWN_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
# rclpy's QoSOverridingOptions: `qos_overrides.<topic>.<publisher|subscription>.<policy>`, any topic.
QOS_OVERRIDES = "qos_overrides."
# The largest image a CameraInfo may declare (`input.max_image_pixels`): the CAC window and the feature images
# are sized from it, so a message claiming 40000 x 40000 must not get that far.
MAX_IMAGE_PIXELS = 4096 * 4096
CPU_PROVIDER = "CPUExecutionProvider"  # every ONNX Runtime build has it
CUDA_PROVIDER = "CUDAExecutionProvider"  # onnxruntime-gpu (requirements/gpu.txt)
TENSORRT_PROVIDER = "TensorrtExecutionProvider"  # onnxruntime-gpu with the TensorRT wheels
# model.provider_options.<provider>.<option>: ONNX Runtime's own option names, so its documentation applies.
PROVIDER_OPTIONS = "model.provider_options."

# SemanticKITTI's LiDAR feature statistics (d, x, y, z, r), as the EPMF authors computed them.
KITTI_LIDAR_MEAN = (12.12, 10.88, 0.23, -1.04, 0.21)
KITTI_LIDAR_STD = (12.32, 11.47, 6.91, 0.86, 0.16)


class Kind(str, Enum):
    """A parameter's type, named as ROS 2 names parameter types."""

    STRING = "string"
    BOOL = "bool"
    INTEGER = "integer"
    DOUBLE = "double"
    STRING_ARRAY = "string_array"
    INTEGER_ARRAY = "integer_array"
    DOUBLE_ARRAY = "double_array"


@dataclass(frozen=True)
class ParamSpec:
    name: str
    kind: Kind
    default: Any  # None: optional, no default
    description: str
    minimum: float | None = None  # inclusive bounds, numbers only
    maximum: float | None = None
    required: bool = False
    # Settable on a running node (`ros2 param set`), applied from the next frame; every other parameter is
    # read once, at start (or at configure), and a set is refused with the reason.
    live: bool = False
    # A live entry: the attribute of the Rig (a camera entry: of its Camera) that its value sets, dotted into
    # nested settings (`sync.slop` is Rig.sync.slop), so `rig.live.with_live_values` needs no list of its own.
    attribute: str = ""
    choices: tuple[str, ...] = ()  # the closed set a string must be one of; empty: any string

    def __post_init__(self) -> None:
        if self.live and not self.attribute:  # a new live entry fails here, not with a set on a running node
            raise ValueError(f"{self.name}: a live parameter names the Rig attribute it sets")


RIG_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("lidar.topic", Kind.STRING, "/points", "PointCloud2 topic of the LiDAR"),
    ParamSpec("lidar.frame_id", Kind.STRING, "lidar",
              "frame of the LiDAR cloud, for the output header check; with TF extrinsics, when given, "
              "the frame looked up instead of the cloud's header.frame_id"),
    ParamSpec("extrinsics", Kind.STRING, "yaml",
              "where each camera's T_cam_lidar comes from: yaml (this file's camera.<name>.T_cam_lidar) "
              "or tf (/tf_static and /tf, camera frame <- LiDAR frame at the cloud's stamp); "
              "camera.<name>.extrinsics overrides it per camera", choices=("yaml", "tf")),
    ParamSpec("lidar.normalization.mean", Kind.DOUBLE_ARRAY, list(KITTI_LIDAR_MEAN),
              "mean of the (d, x, y, z, r) LiDAR features, used when training on this rig"),
    ParamSpec("lidar.normalization.std", Kind.DOUBLE_ARRAY, list(KITTI_LIDAR_STD),
              "standard deviation of the (d, x, y, z, r) LiDAR features"),
    ParamSpec("lidar.feature_frame", Kind.STRING, "lidar",
              "frame of the x, y, z feature channels: lidar, or camera (view-invariant, for multi-camera rigs)"),
    ParamSpec("lidar.time_field", Kind.STRING, "",
              "the cloud's per-point time field (Velodyne time, Ouster t, Hesai timestamp; any numeric "
              "type); each point is then carried from its own time to each camera's. Empty: one time per "
              "sweep"),
    ParamSpec("lidar.time_unit", Kind.STRING, "s", "unit of lidar.time_field: s, ms, us or ns",
              choices=("s", "ms", "us", "ns")),
    ParamSpec("lidar.time_reference", Kind.STRING, "start",
              "what the cloud's stamp is: the sweep's start (Velodyne), middle or end, the time field "
              "counting from it; or absolute: the field is on the stamp's clock (Hesai)",
              choices=("start", "middle", "end", "absolute")),
    ParamSpec("lidar.sweep_period", Kind.DOUBLE, 0.1,
              "seconds one sweep takes: the span the time field must lie in, and the poses the sync waits "
              "for",
              minimum=0.001, maximum=1.0),
    ParamSpec("projection.min_depth", Kind.DOUBLE, 0.1, "points nearer than this camera depth (m) are not projected",
              minimum=0.0),
    ParamSpec("cameras", Kind.STRING_ARRAY, None, "names of the cameras; each has its camera.<name>.* keys",
              required=True),
    ParamSpec("crop.stride", Kind.INTEGER, 32, "the CAC window is padded to a multiple of this (the net's stride)",
              minimum=1),
    ParamSpec("crop.size", Kind.INTEGER_ARRAY, [0, 0],
              "fixed CAC window [height, width] for a fixed-size model; [0, 0] sizes it to the points"),
    ParamSpec("crop.extend_above", Kind.INTEGER, 0,
              "rows above the image the window may cover when the LiDAR sees higher than the camera", minimum=0),
    ParamSpec("model.path", Kind.STRING, "", "ONNX model, relative to this file's folder"),
    ParamSpec("model.providers", Kind.STRING_ARRAY, [CPU_PROVIDER],
              "ONNX Runtime execution providers, in order of preference"),
    ParamSpec("model.threads", Kind.INTEGER, 0, "intra-op threads of the ONNX Runtime session; 0 = all cores",
              minimum=0),
    ParamSpec("model.require_providers", Kind.BOOL, False,
              "refuse to start when the first of model.providers cannot be had; false: warn and take the next"),
    ParamSpec("model.prepare", Kind.STRING, "auto",
              "where each view's input tensors are painted: cpu (PIL's exact resize), engine (a graph on the "
              "engine's device, resize within one level of PIL's) or auto (engine on a GPU provider, else cpu)",
              choices=("auto", "cpu", "engine")),
    ParamSpec(f"{PROVIDER_OPTIONS}{CUDA_PROVIDER}.device_id", Kind.INTEGER, 0, "GPU the CUDA provider runs on",
              minimum=0),
    ParamSpec(f"{PROVIDER_OPTIONS}{CUDA_PROVIDER}.cudnn_conv_algo_search", Kind.STRING, "EXHAUSTIVE",
              "how cuDNN picks convolution algorithms: EXHAUSTIVE (measured once per shape, at warm-up), "
              "HEURISTIC or DEFAULT", choices=("EXHAUSTIVE", "HEURISTIC", "DEFAULT")),
    ParamSpec(f"{PROVIDER_OPTIONS}{CUDA_PROVIDER}.arena_extend_strategy", Kind.STRING, "kNextPowerOfTwo",
              "how the CUDA memory arena grows: kNextPowerOfTwo or kSameAsRequested (tighter, for shared GPUs)",
              choices=("kNextPowerOfTwo", "kSameAsRequested")),
    ParamSpec(f"{PROVIDER_OPTIONS}{TENSORRT_PROVIDER}.device_id", Kind.INTEGER, 0,
              "GPU the TensorRT provider runs on", minimum=0),
    ParamSpec(f"{PROVIDER_OPTIONS}{TENSORRT_PROVIDER}.trt_fp16_enable", Kind.BOOL, False,
              "let TensorRT run layers in fp16 (check label agreement with `make bench-gpu` first)"),
    ParamSpec(f"{PROVIDER_OPTIONS}{TENSORRT_PROVIDER}.trt_engine_cache_enable", Kind.BOOL, True,
              "keep built TensorRT engines on disk, so a restart loads them instead of building them again"),
    ParamSpec(f"{PROVIDER_OPTIONS}{TENSORRT_PROVIDER}.trt_engine_cache_path", Kind.STRING, "",
              "folder of the engine cache, relative to this file's folder; empty: ~/.cache/epmf_ros/tensorrt "
              "($XDG_CACHE_HOME); each model, shape set, option set and TensorRT version gets its own subfolder"),
    ParamSpec(f"{PROVIDER_OPTIONS}{TENSORRT_PROVIDER}.trt_max_workspace_size", Kind.INTEGER, 4 * 2**30,
              "bytes of GPU memory TensorRT may use for building and running a layer", minimum=2**20),
    ParamSpec(f"{PROVIDER_OPTIONS}{TENSORRT_PROVIDER}.trt_builder_optimization_level", Kind.INTEGER, 3,
              "TensorRT builder effort: 0-5, higher builds longer for possibly faster engines", minimum=0,
              maximum=5),
    ParamSpec("classes", Kind.STRING_ARRAY, list(CLASS_NAMES), "training class names; index 0 is unlabelled"),
    ParamSpec("sync.queue_size", Kind.INTEGER, 10, "messages kept per topic while waiting for a match", minimum=1),
    ParamSpec("sync.slop", Kind.DOUBLE, 0.05, "largest stamp difference (s) between a cloud and an image",
              minimum=0.0, maximum=1.0, live=True, attribute="sync.slop"),
    ParamSpec("sync.camera_timeout", Kind.DOUBLE, 0.5,
              "a camera silent this long (s) is fused with a blank image and the frame flagged degraded",
              minimum=0.0, live=True, attribute="sync.camera_timeout"),
    ParamSpec("sync.lidar_timeout", Kind.DOUBLE, 1.0, "warn when no cloud arrived for this long (s)", minimum=0.0,
              live=True, attribute="sync.lidar_timeout"),
    ParamSpec("output.topic", Kind.STRING, "~/labels", "labelled PointCloud2 topic"),
    ParamSpec("output.overlay", Kind.BOOL, False, "also publish one overlay Image per camera (~/overlay/<name>)",
              live=True, attribute="overlay"),
    ParamSpec("output.max_pending", Kind.INTEGER, 1,
              "frames waiting to be prepared, besides the one being prepared and the one being inferred; "
              "older ones are dropped (1: always the newest, the least latency)",
              minimum=1, live=True, attribute="max_pending"),
    ParamSpec("diagnostics.period", Kind.DOUBLE, 1.0, "seconds between /diagnostics messages", minimum=0.01,
              live=True, attribute="diagnostics_period"),
    ParamSpec("diagnostics.processing_warn_ms", Kind.DOUBLE, 0.0,
              "WARN when the per-frame processing time's p99 (ms, over the last 500 frames) exceeds this; "
              "0: off (what is fast enough depends on the hardware and the model)", minimum=0.0, live=True,
              attribute="processing_warn_ms"),
    ParamSpec("diagnostics.processing_error_ms", Kind.DOUBLE, 0.0,
              "ERROR when the per-frame processing time's p99 (ms) exceeds this; 0: off", minimum=0.0,
              live=True, attribute="processing_error_ms"),
    ParamSpec("output.lazy", Kind.BOOL, False,
              "infer a frame only while some subscription matches one of the node's outputs (skipped frames "
              "are counted as frames/skipped/no_subscriber)", live=True, attribute="lazy"),
    ParamSpec("output.filtered.topic", Kind.STRING, "~/filtered",
              "class-filtered PointCloud2 topic, published when keep_classes or drop_classes is given"),
    ParamSpec("output.filtered.keep_classes", Kind.STRING_ARRAY, None,
              "the model's class names whose points the filtered cloud holds (not with drop_classes)"),
    ParamSpec("output.filtered.drop_classes", Kind.STRING_ARRAY, None,
              "the model's class names whose points the filtered cloud leaves out (not with keep_classes)"),
    ParamSpec("output.filtered.keep_unseen", Kind.BOOL, False,
              "the filtered cloud also holds the points no camera saw (label 0 without the network's word)"),
    ParamSpec("ego_motion.topic", Kind.STRING, "",
              "nav_msgs/Odometry of the vehicle pose in a fixed frame; when set, each camera's T_cam_lidar is "
              "formed at the camera's stamp (ego-motion compensation); empty: the static extrinsics"),
    ParamSpec("ego_motion.T_ego_lidar", Kind.DOUBLE_ARRAY, None,
              "LiDAR-to-vehicle transform (4x4 row-major) of the frame the poses are of; default identity "
              "(the poses are the LiDAR's own)"),
    ParamSpec("ego_motion.source", Kind.STRING, "odometry",
              "where the vehicle poses come from: odometry (nav_msgs/Odometry on ego_motion.topic) or tf "
              "(ego_motion.fixed_frame <- ego_motion.base_frame from /tf, ego_motion.topic unused)",
              choices=("odometry", "tf")),
    ParamSpec("ego_motion.fixed_frame", Kind.STRING, "odom",
              "with ego_motion.source tf: the fixed frame the vehicle's poses are in"),
    ParamSpec("ego_motion.base_frame", Kind.STRING, "base_link",
              "with ego_motion.source tf: the vehicle frame whose poses are taken (ego_motion.T_ego_lidar "
              "is the LiDAR's mounting on it)"),
    ParamSpec("input.max_image_pixels", Kind.INTEGER, MAX_IMAGE_PIXELS,
              "largest width x height a CameraInfo may declare; a larger one is dropped, the last good one kept",
              minimum=1),
    ParamSpec("input.decode_threads", Kind.INTEGER, 0,
              "threads decoding compressed images as they arrive, off the inference thread; 0 = the "
              "cores this process may use", minimum=0, maximum=64),
    ParamSpec("input.gpu_decode", Kind.BOOL, False,
              "decode jpeg images on the GPU (nvImageCodec, requirements/gpu.txt) when the engine runs a "
              "CUDA provider; else, or when unavailable (warned once), on the CPU, the exact route"),
)

# Per camera, named camera.<name>.<entry name>.
CAMERA_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("image_topic", Kind.STRING, None, "sensor_msgs/Image (or CompressedImage) topic", required=True),
    ParamSpec("info_topic", Kind.STRING, None, "sensor_msgs/CameraInfo topic", required=True),
    ParamSpec("compressed", Kind.BOOL, False, "the image topic carries sensor_msgs/CompressedImage (jpeg, png)"),
    ParamSpec("T_cam_lidar", Kind.DOUBLE_ARRAY, None,
              "LiDAR-to-camera transform, 4x4 row-major (16 values); optional with TF extrinsics, where "
              "a given one is compared with TF's at the first frame (a warning past 1 cm or 0.1 deg)"),
    ParamSpec("extrinsics", Kind.STRING, None, "yaml or tf for this camera; unset: the rig's `extrinsics`",
              choices=("yaml", "tf")),
    ParamSpec("frame_id", Kind.STRING, None,
              "with TF extrinsics: the camera frame looked up; unset: its CameraInfo's header.frame_id"),
    ParamSpec("translation", Kind.DOUBLE_ARRAY, None, "LiDAR-to-camera translation [x, y, z] (m), with rotation"),
    ParamSpec("rotation", Kind.DOUBLE_ARRAY, None, "LiDAR-to-camera rotation quaternion [x, y, z, w]"),
    ParamSpec("rectified", Kind.BOOL, True, "the image is rectified (use P . R); else K and D are applied"),
    ParamSpec("time_offset", Kind.DOUBLE, 0.0, "added to the image stamp before matching it with a cloud (s)",
              live=True, attribute="time_offset"),
    ParamSpec("intrinsics.width", Kind.INTEGER, None, "image width, for offline use (CameraInfo wins live)"),
    ParamSpec("intrinsics.height", Kind.INTEGER, None, "image height, for offline use"),
    ParamSpec("intrinsics.K", Kind.DOUBLE_ARRAY, None, "3x3 camera matrix, row-major"),
    ParamSpec("intrinsics.D", Kind.DOUBLE_ARRAY, None, "distortion coefficients"),
    ParamSpec("intrinsics.distortion_model", Kind.STRING, "plumb_bob", "plumb_bob, rational_polynomial, ..."),
    ParamSpec("intrinsics.R", Kind.DOUBLE_ARRAY, None, "3x3 rectification rotation, row-major"),
    ParamSpec("intrinsics.P", Kind.DOUBLE_ARRAY, None, "3x4 projection matrix, row-major"),
)


def parameter_specs(camera_names: list[str] | tuple[str, ...]) -> list[ParamSpec]:
    """Every parameter a rig with these cameras has, with its default and description."""
    specs = list(RIG_PARAMETERS)
    for name in camera_names:
        specs += [replace(spec, name=f"camera.{name}.{spec.name}") for spec in CAMERA_PARAMETERS]
    return specs


def is_ros_own(name: str) -> bool:
    """Whether a parameter is rclpy's own (`use_sim_time`, a `qos_overrides.` entry), not the rig's: the rig
    parser, the node's given values and its on-set check all skip these."""
    return name in _ROS_OWN_PARAMETERS or name.startswith(QOS_OVERRIDES)


def provider_option_specs() -> list[tuple[str, str, ParamSpec]]:
    """(provider, option, entry) of every `model.provider_options.<provider>.<option>` entry of the table."""
    return [(*spec.name[len(PROVIDER_OPTIONS):].split(".", 1), spec)
            for spec in RIG_PARAMETERS if spec.name.startswith(PROVIDER_OPTIONS)]


def default_provider_options() -> dict[str, dict[str, Any]]:
    """provider -> ONNX Runtime option -> the table's default: a Rig's provider options when none is given."""
    options: dict[str, dict[str, Any]] = {}
    for provider, option, spec in provider_option_specs():
        options.setdefault(provider, {})[option] = spec.default
    return options


def default_of(name: str, camera: bool = False) -> Any:
    """The table's default of one parameter (a per-camera one by its entry name, with `camera`)."""
    table = CAMERA_PARAMETERS if camera else RIG_PARAMETERS
    (spec,) = (spec for spec in table if spec.name == name)
    return spec.default


_ELEMENT = {Kind.STRING_ARRAY: str, Kind.INTEGER_ARRAY: int, Kind.DOUBLE_ARRAY: float}


class ParamValues:
    """Flat parameter values read against the table: default, type and bounds from each key's spec, and
    one-line errors naming the source and the key."""

    def __init__(self, values: dict[str, Any], source: str, cameras: list[str] | tuple[str, ...] = ()):
        self.values = values
        self.source = source
        self.specs = {spec.name: spec for spec in parameter_specs(cameras)}

    def value(self, key: str) -> Any:
        """The value of `key` checked against its spec's type and bounds; its default when unset."""
        return self.checked(self.specs[key], self.values.get(key))

    def checked(self, spec: ParamSpec, value: Any) -> Any:
        """`value` checked against `spec` (the node checks a live set with it); the default when None."""
        key = spec.name
        if value is None:
            if spec.required:
                raise InputError(f"{self.source}: {key}: missing")
            return list(spec.default) if isinstance(spec.default, list) else spec.default
        if spec.kind is Kind.STRING:
            return self._string(key, value)
        if spec.kind is Kind.BOOL:
            return self._boolean(key, value)
        if spec.kind is Kind.INTEGER:
            return self._bounded(spec, self._integer(key, value))
        if spec.kind is Kind.DOUBLE:
            return self._bounded(spec, self._number(key, value))
        return self._list(key, value, _ELEMENT[spec.kind])

    def value_or_default(self, key: str) -> Any:
        """As `value`, with an empty list read as unset."""
        value = self.value(key)
        return value if value else list(self.specs[key].default)

    def vector(self, key: str, length: int) -> np.ndarray:
        value = self.value(key)
        if len(value) != length:
            raise InputError(f"{self.source}: {key}: expected {length} values, got {len(value)}")
        return np.array(value, dtype=np.float64)

    def matrix(self, key: str, shape: tuple[int, int]) -> np.ndarray | None:
        value = self.value(key)
        if value is None:
            return None
        if len(value) != shape[0] * shape[1]:
            raise InputError(
                f"{self.source}: {key}: expected a {shape[0]}x{shape[1]} matrix "
                f"({shape[0] * shape[1]} values), "
                f"got {len(value)} values"
            )
        return np.array(value, dtype=np.float64).reshape(shape)

    def fail(self, key: str, expected: str, value: Any) -> None:
        raise InputError(f"{self.source}: {key}: expected {expected}, got {value!r}")

    def _string(self, key: str, value: Any) -> str:
        if not isinstance(value, str):
            self.fail(key, "a string", value)
        choices = self.specs[key].choices
        if choices and value not in choices:
            self.fail(key, f"one of {', '.join(choices)}", value)
        return value

    def _boolean(self, key: str, value: Any) -> bool:
        if not isinstance(value, bool):
            self.fail(key, "true or false", value)
        return value

    def _integer(self, key: str, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, "an integer", value)
        return value

    def _number(self, key: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            self.fail(key, "a number", value)
        return value

    def _bounded(self, spec: ParamSpec, value: int | float) -> int | float:
        # Says the bound the value misses, as `ros2 param set` answers:
        # "sync.slop: 2.0 is above the maximum 1.0".
        if spec.minimum is not None and value < spec.minimum:
            raise InputError(f"{self.source}: {spec.name}: {value!r} is below the minimum {spec.minimum}")
        if spec.maximum is not None and value > spec.maximum:
            raise InputError(f"{self.source}: {spec.name}: {value!r} is above the maximum {spec.maximum}")
        return float(value) if spec.kind is Kind.DOUBLE else value

    def _list(self, key: str, value: Any, element: type) -> list:
        if not isinstance(value, (list, tuple)):
            self.fail(key, "a list", value)
        out = []
        for item in value:
            if element is float and isinstance(item, (int, float)) and not isinstance(item, bool):
                if not np.isfinite(item):
                    self.fail(key, "finite numbers", value)
                out.append(float(item))
            elif element is int and isinstance(item, int) and not isinstance(item, bool):
                out.append(item)
            elif element is str and isinstance(item, str):
                out.append(item)
            else:
                self.fail(key, f"a list of {element.__name__}", value)
        return out
