"""PyTorch rows of `bench-gpu --backend torch`: our paper nets, with the authors'-format weights, timed on a
CUDA GPU on the contract's input shapes (the views the pipeline builds from a frame): fp32 and fp16 (autocast),
eager and CUDA graphs, and torch.compile where it works. Labels are compared with the same net in fp32 on the
CPU, point by point over every view."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
import torch

from epmf_ros.base.errors import InputError
from epmf_ros.nn.models import InferenceNet, LidarOnlyNet, TwoStreamNet

Views = Sequence  # of epmf_ros.core.fusion.ModelInputs
MODES = ("fp32 eager", "fp16 eager", "fp32 cuda graph", "fp16 cuda graph", "fp16 compile")


def cuda_device() -> torch.device:
    if not torch.cuda.is_available():
        raise InputError(f"no CUDA device for torch {torch.__version__} (built for CUDA {torch.version.cuda})")
    return torch.device("cuda")


def bench_device(cpu_only: bool) -> torch.device:
    """The GPU (InputError for a torch without CUDA), or the CPU for `bench-gpu --cpu-only`."""
    return torch.device("cpu") if cpu_only else cuda_device()


def _tensors(views: Views, device: torch.device) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    return [(torch.from_numpy(v.lidar).to(device), torch.from_numpy(v.rgb).to(device),
             torch.from_numpy(v.pixel.astype(np.int64))[None].to(device)) for v in views]


def cpu_labels(net: InferenceNet, views: Views) -> np.ndarray:
    """The reference: fp32 on the CPU, every view's per-point labels one after the other."""
    with torch.inference_mode():
        return np.concatenate([net(*inputs)[0][0].numpy() for inputs in _tensors(views, torch.device("cpu"))])


def _eager(net: InferenceNet, inputs: list, fp16: bool) -> Callable[[], list[torch.Tensor]]:
    def run() -> list[torch.Tensor]:
        with torch.inference_mode(), torch.autocast(inputs[0][0].device.type, dtype=torch.float16, enabled=fp16):
            return [net(*view)[0][0] for view in inputs]
    return run


def _graphs(net: InferenceNet, inputs: list, fp16: bool) -> Callable[[], list[torch.Tensor]]:
    """One CUDA graph per view (its shapes are the frame's): launches replayed without Python per layer."""
    graphs, outputs = [], []
    stream = torch.cuda.Stream()
    stream.wait_stream(torch.cuda.current_stream())
    with torch.cuda.stream(stream), torch.no_grad(), torch.autocast("cuda", dtype=torch.float16, enabled=fp16):
        for view in inputs:
            for _ in range(3):  # cuDNN picks its algorithms and the allocator settles before capture
                net(*view)
    torch.cuda.current_stream().wait_stream(stream)
    for view in inputs:
        graph = torch.cuda.CUDAGraph()
        with torch.no_grad(), torch.autocast("cuda", dtype=torch.float16, enabled=fp16), torch.cuda.graph(graph):
            outputs.append(net(*view)[0][0])
        graphs.append(graph)

    def run() -> list[torch.Tensor]:
        for graph in graphs:
            graph.replay()
        return outputs
    return run


def _timed(run: Callable[[], list[torch.Tensor]], frames: int, device: torch.device
           ) -> tuple[list[float], np.ndarray]:
    """Seconds per frame (all views, labels copied back), after two untimed frames on a GPU (on the CPU the
    setup run was the warm-up: a paper net's CPU frame takes seconds)."""
    seconds = []
    untimed = 2 if device.type == "cuda" else 0
    for i in range(frames + untimed):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        labels = np.concatenate([label.cpu().numpy() for label in run()])
        if i >= untimed:
            seconds.append(time.perf_counter() - start)
    return seconds, labels


def time_modes(model: TwoStreamNet | LidarOnlyNet, views: Views, frames: int, compile_net: bool = True,
               log: Callable[[str], None] = print, device: torch.device | None = None) -> list[dict]:
    """One row per mode: setup seconds (capture, compile), per-frame p50/p99 ms and label agreement.
    `device` defaults to the GPU; on the CPU (for the tests) only the fp32 eager row is made."""
    net = InferenceNet(model.eval()).eval()
    reference = cpu_labels(net, views)
    device = device or cuda_device()
    net = net.to(device)
    inputs = _tensors(views, device)
    builders = {"fp32 eager": lambda: _eager(net, inputs, False)}
    if device.type == "cuda":
        builders |= {"fp16 eager": lambda: _eager(net, inputs, True),
                     "fp32 cuda graph": lambda: _graphs(net, inputs, False),
                     "fp16 cuda graph": lambda: _graphs(net, inputs, True)}
        if compile_net:
            # dynamic: one compile for every view's shape (six static compiles of a paper net cost minutes)
            builders["fp16 compile"] = lambda: _eager(torch.compile(net, dynamic=True), inputs, True)
    rows = []
    for mode, build in builders.items():
        log(f"torch {mode}")
        start = time.perf_counter()
        try:
            run = build()
            run()
            if device.type == "cuda":
                torch.cuda.synchronize()
            setup = time.perf_counter() - start
            seconds, labels = _timed(run, frames, device)
        except Exception as error:  # torch.compile and graph capture fail in many ways; the row says which
            rows.append({"mode": mode, "error": f"{type(error).__name__}: {str(error).splitlines()[0][:160]}"})
            continue
        ms = np.asarray(seconds) * 1000
        rows.append({"mode": mode, "setup_s": round(setup, 2), "frames": frames,
                     "inference": {"p50_ms": round(float(np.median(ms)), 2),
                                   "p99_ms": round(float(np.percentile(ms, 99)), 2)},
                     "agreement": round(float((labels == reference).mean()), 5)})
    return rows
