"""What an exported model file says about itself: the one schema the exporter writes into the ONNX
metadata and the engine reads back. Plain data, no torch, no onnxruntime."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

METADATA_KEY = "epmf_ros"  # metadata_props key holding the JSON below
# 2: the graph labels the pixels it is given (input `pixel`) instead of returning full label maps.
FORMAT_VERSION = 2
OUTPUT_NAMES = ("label", "confidence")
CONFIDENCE_DEFINITION = "maximum softmax probability of the LiDAR stream's prediction, in (1/classes, 1]"


def input_names(kind: str) -> tuple[str, ...]:
    """The LiDAR-only baseline has no camera input; `pixel` lists the flat pixels to label."""
    return ("lidar", "pixel") if kind == "lidar_only" else ("lidar", "rgb", "pixel")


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
    feature_frame: str = "lidar"  # frame of the x, y, z channels: lidar or camera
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

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> ModelInfo:
        """Raises ValueError (or KeyError/TypeError) on anything that is not this schema."""
        values = json.loads(text)
        if not isinstance(values, dict):
            raise ValueError("metadata is not a JSON object")
        if values.get("format") != FORMAT_VERSION:
            raise ValueError(f"metadata format {values.get('format')!r}, expected {FORMAT_VERSION}: "
                             "re-export the model with this version's `epmf export`")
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
        if len(info.lidar_mean) != len(info.lidar_channels) or len(info.lidar_std) != len(info.lidar_channels):
            raise ValueError("LiDAR normalisation does not have one mean and std per channel")
        return info
