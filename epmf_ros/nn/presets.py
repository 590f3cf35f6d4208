"""Network sizes: a small dataclass and the named presets.

`paper` is the authors' EPMF (ResNet-34, LiDAR base width 32, 20 classes). `small` is sized for real time on
the 2-core development CPU at the synthetic rig's 256 x 1248 crop; `epmf bench flops --preset small` shows
what it costs, `epmf bench engine` how long it takes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import Enum

from epmf_ros.base.assignments import field_types, parse_assignments
from epmf_ros.base.errors import InputError
from epmf_ros.core.model_info import MODEL_KINDS  # noqa: F401 (nn/cli.py reads it here)


class LidarStem(str, Enum):
    """The LiDAR stream's first layer (NetConfig.lidar_stem)."""

    CONTEXT = "context"  # EPMF's first sparse-invariant contextual block
    CONV = "conv"  # one sparse-invariant conv and its activation (EPMF at input_stride 2)

    def __str__(self) -> str:
        return self.value


LIDAR_STEMS = tuple(stem.value for stem in LidarStem)


@dataclass(frozen=True)
class NetConfig:
    camera_depth: int = 34  # ResNet-18, -34 or -50
    camera_width: int = 64  # channels of the stem and the first stage (64 in a standard ResNet)
    lidar_width: int = 32  # SalsaNext's base channels
    lidar_channels: int = 5  # d, x, y, z, r
    classes: int = 20
    dropout: float = 0.2
    # 1: EPMF's full-resolution stem and first two contextual blocks. 2 (EPMF only; PMF keeps 1): both
    # streams halve the input in their first layer (the standard stride-2 ResNet stem; the first
    # sparse-invariant conv strides, and the second contextual block takes the third's down-sampling),
    # so the network runs at half EPMF's scales and the logits are repeated 2 x 2 back to full
    # resolution; inputs are still multiples of 32, outputs per pixel.
    input_stride: int = 1
    # 7: ResNet's stem. 3: the same stride at a fifth of the multiply-adds (in `small` the 7 x 7 stem alone
    # took 6 % of the inference time).
    camera_stem_kernel: int = 7
    # "context": EPMF's first sparse-invariant contextual block. "conv" (EPMF at input_stride 2): one
    # sparse-invariant conv and its activation in its place, the only layer left at half resolution; the
    # other two contextual blocks stay.
    lidar_stem: str = LidarStem.CONTEXT.value  # a plain string in to_dict(): checkpoints and metadata

    @property
    def decoder_width(self) -> int:
        """Width of the camera decoder's up stages: 16 per unit of ResNet block expansion at width 64, as
        the authors; scaled with the camera width."""
        expansion = 4 if self.camera_depth >= 50 else 1
        return max(4, self.camera_width // 4) * expansion

    def __post_init__(self) -> None:
        if self.input_stride not in (1, 2):
            raise InputError(f"input_stride must be 1 or 2, got {self.input_stride}")
        if self.camera_stem_kernel not in (3, 5, 7):
            raise InputError(f"camera_stem_kernel must be 3, 5 or 7, got {self.camera_stem_kernel}")
        if self.lidar_stem not in LIDAR_STEMS:
            raise InputError(f"lidar_stem must be 'context' or 'conv', got {self.lidar_stem!r}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> NetConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise InputError(f"unknown network settings: {', '.join(sorted(unknown))}")
        return cls(**values)


PRESETS: dict[str, NetConfig] = {
    "paper": NetConfig(),
    # 2.19 GFLOP at 256 x 1248: `epmf bench flops --preset small --height 256 --width 1248` (paper: 325).
    # Widths are multiples of 8, ONNX Runtime's AVX2 channel block: odd widths cost the same time as the next
    # multiple. Time is bound by memory traffic more than by FLOPs, so `small` moves work off the large maps:
    # input_stride 2 (at 1 the full-resolution stem and contextual blocks made it 322 ms of ONNX Runtime
    # inference on the 2-core machine), the classifier only at the points' pixels, and a 3 x 3 camera stem and
    # a one-conv LiDAR stem at half resolution (60 -> 49 ms, `epmf bench engine`, synthetic rig). A 2 x 2
    # output block rarely holds two returns of a 64-beam LiDAR at this rig's focal length.
    "small": NetConfig(camera_depth=18, camera_width=8, lidar_width=8, input_stride=2, camera_stem_kernel=3,
                       lidar_stem=LidarStem.CONV.value),
}


def with_settings(config: NetConfig, values: dict) -> NetConfig:
    """`config` with some fields replaced (a training config's `net:`, `epmf export --set`), checked as a
    whole: an unknown name or a bad value is an InputError."""
    try:
        return NetConfig.from_dict({**config.to_dict(), **values})
    except TypeError as error:
        raise InputError(f"network settings: {error}") from None


def parse_settings(items: list[str]) -> dict:
    """`--set` NAME=VALUE strings to NetConfig values of their fields' types (int, float or str)."""
    return parse_assignments(items, "--set", field_types(NetConfig))


def preset(name: str, classes: int | None = None) -> NetConfig:
    """The named preset, optionally with another class count."""
    if name not in PRESETS:
        raise InputError(f"unknown preset {name!r} (choose from {', '.join(PRESETS)})")
    config = PRESETS[name]
    return config if classes is None else dataclasses.replace(config, classes=classes)
