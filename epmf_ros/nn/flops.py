"""Parameter and FLOP counts of the networks (2 FLOPs per multiply-add, torch's FlopCounterMode).

Counting runs on the meta device: shapes only, no memory and no arithmetic, so even the paper-size
network at 320 x 1280 counts in about a second.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch.utils.flop_counter import FlopCounterMode

from epmf_ros.base.errors import InputError
from epmf_ros.nn.models import STRIDE, InferenceNet, build_model, parameter_count
from epmf_ros.nn.presets import NetConfig


@dataclass(frozen=True)
class FlopReport:
    preset: str
    model: str
    height: int
    width: int
    inference_params: int
    training_params: int
    inference_gflop: float
    per_module_gflop: dict[str, float]  # FLOPs of each module, by qualified name (all depths)

    def summary(self) -> dict:
        return {"preset": self.preset, "model": self.model, "height": self.height, "width": self.width,
                "inference_params": self.inference_params, "training_params": self.training_params,
                "inference_gflop": round(self.inference_gflop, 2)}


def count(kind: str, config: NetConfig, height: int, width: int, preset: str = "custom") -> FlopReport:
    if height <= 0 or width <= 0 or height % STRIDE or width % STRIDE:
        raise InputError(f"height and width must be positive multiples of {STRIDE}, got {height} x {width}")
    with torch.device("meta"):
        model = build_model(kind, config)
        net = InferenceNet(model).eval()
        lidar = torch.zeros(1, config.lidar_channels, height, width)
        rgb = torch.zeros(1, 3, height, width)
    counter = FlopCounterMode(display=False, depth=None)
    with counter, torch.no_grad():
        net.dense(lidar, rgb)
    per_module = {name: sum(ops.values()) / 1e9 for name, ops in counter.get_flop_counts().items()}
    return FlopReport(
        preset=preset, model=kind, height=height, width=width,
        inference_params=parameter_count(net), training_params=parameter_count(model),
        inference_gflop=counter.get_total_flops() / 1e9, per_module_gflop=per_module,
    )
