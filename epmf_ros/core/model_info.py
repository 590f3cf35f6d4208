"""What an exported model file says about itself: the one schema the exporter writes into the ONNX
metadata and the engine reads back. Plain data, no torch, no onnxruntime."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import Literal, get_args

METADATA_KEY = "epmf_ros"  # metadata_props key holding the JSON below
# 2: the graph labels the pixels it is given (input `pixel`) instead of returning full label maps.
# 3: the input contract (`contract`); a format-2 file reads as the default contract, its behaviour then.
# 4: a batch dimension: lidar (B, 5, h, w), rgb (B, 3, h, w), pixel (B, N) -> label, confidence (B, N); the
#    engine runs views of equal shape in one call. Files of format 2 and 3 take one view, pixel (N,).
# 5: a fixed-canvas contract (InputContract.fixed_canvas) adds the input `extent` (B, 2) int64, the (height,
#    width) of each view's own canvas at the top left of the fixed one (zeros beyond it): the graph labels
#    as on that canvas alone (epmf_ros.nn.extent). Files without a fixed canvas are still written as format
#    4, unchanged; a format-4 file with a fixed canvas has no `extent` and sees the padding, as before.
FORMAT_VERSION = 5
READABLE_FORMATS = (2, 3, 4, 5)
EXTENT_FORMAT = 5
OUTPUT_NAMES = ("label", "confidence")
CONFIDENCE_DEFINITION = "maximum softmax probability of the LiDAR stream's prediction, in (1/classes, 1]"


class ModelKind(str, Enum):
    """The networks `epmf train` and `epmf export` build, and the metadata's `kind`. str-valued: configs,
    checkpoints and the metadata JSON keep the plain strings."""

    EPMF = "epmf"
    PMF = "pmf"  # the authors' earlier version
    LIDAR_ONLY = "lidar_only"  # EPMF's LiDAR stream without fusion blocks

    def __str__(self) -> str:
        return self.value


MODEL_KINDS = tuple(kind.value for kind in ModelKind)


class FeatureFrame(str, Enum):
    """The frame of the LiDAR image's x, y, z channels: the LiDAR's (SemanticKITTI models) or each camera's
    (x right, y down, z forward; the authors' nuScenes model, so that six views look alike to one net)."""

    LIDAR = "lidar"
    CAMERA = "camera"

    def __str__(self) -> str:
        return self.value


def input_names(kind: str, extent: bool = False) -> tuple[str, ...]:
    """The LiDAR-only baseline has no camera input; `pixel` lists the flat pixels to label; `extent` (format
    5, fixed canvas) each view's own canvas inside the fixed one."""
    names = ("lidar", "pixel") if kind == ModelKind.LIDAR_ONLY else ("lidar", "rgb", "pixel")
    return (*names, "extent") if extent else names


def written_format(contract: InputContract) -> int:
    """The format `epmf export` and `epmf import` write: 5 where the graph takes `extent`, else 4 (what
    engines older than format 5 run too)."""
    return EXTENT_FORMAT if contract.fixed_canvas else 4


ImageScaling = Literal["imagenet", "unit"]  # RGB / 255 then ImageNet-standardised, or RGB / 255 alone
DepthOrigin = Literal["lidar", "camera"]  # where the d channel is measured from
KeepRule = Literal["image", "sector", "kitti"]
Canvas = Literal["cac", "points", "image"]
PixelWinner = Literal["nearest", "last"]  # which of several points sharing a pixel is shown there
PixelRounding = Literal["floor", "trunc"]
CLOSED_SETS = {"image_scaling": ImageScaling, "depth_origin": DepthOrigin, "keep": KeepRule, "canvas": Canvas,
               "pixel_winner": PixelWinner, "pixel_rounding": PixelRounding}


@dataclass(frozen=True)
class CameraContract:
    """What the model expects of one camera, by its name (nuScenes names CAM_FRONT, ... for the authors').

    `resize` (row scale, column scale) resizes the image to (int(rows * H), int(cols * W)) with antialiased
    bilinear filtering and scales K and P alike, so points project into the resized image. `half_angle`
    (degrees) is the sector of the `sector` keep rule: |atan2(x_cam, z_cam)| <= half_angle."""

    name: str
    resize: tuple[float, float] = (1.0, 1.0)
    half_angle: float | None = None


@dataclass(frozen=True)
class InputContract:
    """How a model's inputs are built from sensor data; the defaults are epmf_ros's own conventions (and
    what every model exported before the contract existed gets).

    - image_scaling: `imagenet` standardises RGB / 255 with ModelInfo.image_mean/std; `unit` feeds RGB / 255
      (black outside the image).
    - depth_origin: d is the range from the LiDAR, or (`camera`, with camera-frame features) from the camera.
    - keep: `image` keeps points that project into the image (rows above it up to the rig's
      crop.extend_above); `sector` keeps camera depth > min_depth and |horizontal angle| <= the camera's
      half_angle, inside the image or not; `kitti` keeps LiDAR x > min_lidar_x and 0 < u < W, 0 < v < H
      strictly.
    - canvas: `cac` is the CAC window over the points, padded centred to pad_multiple and clamped into the
      image; `points` is the points' bounding box padded at the bottom (rows) and floor(p / 2) on the left
      (columns), never clamped, with image content only inside the box; `image` is the whole image padded
      centred (floor(p / 2) before) to the smallest multiple that covers it.
    - pad_multiple: the canvas's height and width are multiples of this; 0: the model's stride, or the rig's
      crop.stride where larger.
    - pixel_winner: `nearest` shows the nearest point of a pixel, `last` the last in cloud order.
    - pixel_rounding: how a projected (u, v) becomes a pixel: floor, or truncation toward zero.
    - cameras: per-camera entries; when given, every rig camera must be one of them.
    - fixed_canvas: place each camera's canvas, at its origin, into one size computed once from the rig (the
      largest canvas that camera's intrinsics and keep rule can give, padded to pad_multiple), zero (masked)
      beyond it: one input shape per camera, for engines that build per shape (TensorRT, CUDA graphs).
    """

    image_scaling: ImageScaling = "imagenet"
    depth_origin: DepthOrigin = "lidar"
    keep: KeepRule = "image"
    canvas: Canvas = "cac"
    pad_multiple: int = 0
    pixel_winner: PixelWinner = "nearest"
    pixel_rounding: PixelRounding = "floor"
    min_lidar_x: float = 0.5
    cameras: tuple[CameraContract, ...] = ()
    fixed_canvas: bool = False

    def __post_init__(self) -> None:
        for name, closed_set in CLOSED_SETS.items():
            allowed = get_args(closed_set)
            if getattr(self, name) not in allowed:
                raise ValueError(f"contract {name}: {getattr(self, name)!r} "
                                 f"is not one of {', '.join(allowed)}")
        if self.pad_multiple < 0:
            raise ValueError(f"contract pad_multiple: {self.pad_multiple} is negative")
        names = [camera.name for camera in self.cameras]
        if len(set(names)) != len(names):
            raise ValueError("contract cameras: names repeat")
        for camera in self.cameras:
            if len(camera.resize) != 2 or not all(0 < s <= 8 for s in camera.resize):
                raise ValueError(f"contract camera {camera.name}: resize {camera.resize} "
                                 "is not two scales in (0, 8]")
        if self.keep == "sector":
            missing = [camera.name for camera in self.cameras if camera.half_angle is None]
            if not self.cameras or missing:
                raise ValueError("contract keep 'sector' needs a half_angle for every camera"
                                 + (f" ({', '.join(missing)} has none)" if missing else ""))

    def camera(self, name: str) -> CameraContract:
        """The entry of a camera; a camera the contract does not name gets the defaults."""
        for camera in self.cameras:
            if camera.name == name:
                return camera
        return CameraContract(name)

    def unfit_camera(self, names: tuple[str, ...] | list[str]) -> str | None:
        """The first of a rig's cameras this contract does not name (None when all fit, or none are named)."""
        known = {camera.name for camera in self.cameras}
        return next((name for name in names if known and name not in known), None)

    @classmethod
    def from_dict(cls, values: dict) -> InputContract:
        values = dict(values)
        cameras = tuple(
            CameraContract(name=str(c["name"]), resize=tuple(float(s) for s in c.get("resize", (1.0, 1.0))),
                           half_angle=None if c.get("half_angle") is None else float(c["half_angle"]))
            for c in values.pop("cameras", ()))
        return cls(**values, cameras=cameras)


@dataclass(frozen=True)
class ModelInfo:
    kind: str  # epmf | pmf | lidar_only
    classes: tuple[str, ...]  # training class names, index 0 unlabelled
    palette: tuple[tuple[int, int, int], ...]  # RGB 0-255 per class
    lidar_mean: tuple[float, ...]  # per channel of lidar_channels
    lidar_std: tuple[float, ...]
    image_mean: tuple[float, ...]  # RGB in [0, 1], then (x - mean) / std
    image_std: tuple[float, ...]
    fixed_size: tuple[int, int] | None  # (height, width) the graph was exported for; None if dynamic
    stride: int = 32  # height and width must be multiples of this
    preset: str = "custom"
    feature_frame: FeatureFrame = FeatureFrame.LIDAR
    trained_on: str = ""
    lidar_channels: tuple[str, ...] = ("d", "x", "y", "z", "r")
    image_channels: str = "RGB"
    input_names: tuple[str, ...] = ("lidar", "rgb", "pixel")
    output_names: tuple[str, ...] = OUTPUT_NAMES
    confidence: str = CONFIDENCE_DEFINITION
    net_config: dict = field(default_factory=dict)  # epmf_ros.nn.presets.NetConfig fields
    exporter: str = "epmf_ros"
    exporter_version: str = ""
    opset: int = 17
    format: int = FORMAT_VERSION
    contract: InputContract = InputContract()

    @property
    def takes_extent(self) -> bool:
        """Whether the graph takes `extent` (format 5 with a fixed canvas)."""
        return self.format >= EXTENT_FORMAT and self.contract.fixed_canvas

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> ModelInfo:
        """Raises ValueError (or KeyError/TypeError) on anything that is not this schema."""
        values = json.loads(text)
        if not isinstance(values, dict):
            raise ValueError("metadata is not a JSON object")
        if values.get("format") not in READABLE_FORMATS:
            raise ValueError(f"metadata format {values.get('format')!r}, expected one of "
                             f"{', '.join(map(str, READABLE_FORMATS))}: "
                             "re-export the model with this version's `epmf export`")
        values["contract"] = InputContract.from_dict(values.get("contract") or {})
        values["feature_frame"] = FeatureFrame(values.get("feature_frame", FeatureFrame.LIDAR))
        tuples = ("classes", "lidar_mean", "lidar_std", "image_mean", "image_std", "lidar_channels",
                  "input_names", "output_names")
        for key in tuples:
            values[key] = tuple(values[key])
        values["palette"] = tuple(tuple(int(c) for c in rgb) for rgb in values["palette"])
        if values.get("fixed_size") is not None:
            values["fixed_size"] = tuple(int(v) for v in values["fixed_size"])
        info = cls(**values)
        if len(info.palette) != len(info.classes):
            raise ValueError(f"{len(info.classes)} classes but {len(info.palette)} palette colours")
        channels = len(info.lidar_channels)
        if len(info.lidar_mean) != channels or len(info.lidar_std) != channels:
            raise ValueError("LiDAR normalisation does not have one mean and std per channel")
        standardised = any(info.image_mean) or any(v != 1 for v in info.image_std)
        if info.contract.image_scaling == "unit" and standardised:
            raise ValueError("contract image_scaling 'unit' but image_mean/std are not 0 and 1")
        if info.contract.depth_origin == "camera" and info.feature_frame != FeatureFrame.CAMERA:
            raise ValueError("contract depth_origin 'camera' needs camera-frame features "
                             "(feature_frame camera)")
        return info
