"""What `bench-gpu` measures: its rigs, providers and agreement bars (plain Python: the GPU check imports it
before anything but the standard library is known to be there)."""

from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
RIGS = {  # rig name: (rig file, model source)
    "kitti": ("config/semantickitti.yaml", "semantickitti-pmf"),
    "nuscenes": ("config/nuscenes.yaml", "nuscenes-epmf"),
    "synthetic": ("config/synthetic.yaml", "models/epmf_synthetic.onnx"),
}
PROVIDERS = ("cpu", "cuda", "trt32", "trt16")
CPU, CUDA, TRT = "CPUExecutionProvider", "CUDAExecutionProvider", "TensorrtExecutionProvider"
FP32_AGREEMENT, FP16_AGREEMENT = 0.999, 0.99  # the bars against the CPU's labels


def progress(message: str) -> None:
    print(f"bench-gpu: {message}", file=sys.stderr, flush=True)
