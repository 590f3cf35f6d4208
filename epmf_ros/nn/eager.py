"""PyTorch eager inference of the same graph an ONNX model holds, for `epmf bench engine`'s comparison.

Built from the model's metadata (kind and network settings) with untrained weights: latency does not
depend on the weights' values.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from epmf_ros.core.model_info import ModelInfo
from epmf_ros.nn.models import InferenceNet, build_model
from epmf_ros.nn.presets import NetConfig


def eager_runner(
    info: ModelInfo,
    threads: int,
) -> Callable[[np.ndarray, np.ndarray | None, np.ndarray], None]:
    """A function running eval-mode PyTorch on (lidar, rgb, pixel) arrays with `threads` intra-op threads."""
    torch.set_num_threads(threads)
    net = InferenceNet(build_model(info.kind, NetConfig.from_dict(info.net_config))).eval()

    def run(lidar: np.ndarray, rgb: np.ndarray | None, pixel: np.ndarray) -> None:
        # Flush denormals: untrained weights drive eager PyTorch into denormal arithmetic, 10x slower here,
        # which ONNX Runtime's fused kernels avoid; flushing gives eager its best, so the ratio is
        # conservative. Only for the call: the flag is the processor's, and the caller's floats need
        # subnormals.
        torch.set_flush_denormal(True)
        try:
            with torch.inference_mode():
                net(torch.from_numpy(lidar), None if rgb is None else torch.from_numpy(rgb),
                    torch.from_numpy(pixel.astype(np.int64))[None])
        finally:
            torch.set_flush_denormal(False)

    return run
