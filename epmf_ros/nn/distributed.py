"""Training under torchrun (WORLD_SIZE > 1): the process group, this process's device and threads, and the
few collective steps the loop needs beyond DistributedDataParallel's. With one process every helper is a
no-op, and torch.distributed is never imported."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import available_cores


@dataclass
class Distributed:
    world: int = 1
    rank: int = 0
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup_distributed(device_kind: str) -> Distributed:
    """Joins torchrun's process group (NCCL on CUDA, else Gloo); one process: no group."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Distributed()
    import torch.distributed as dist

    dist.init_process_group("nccl" if device_kind == "cuda" else "gloo")
    return Distributed(world, dist.get_rank(), int(os.environ.get("LOCAL_RANK", "0")))


def end_distributed(processes: Distributed) -> None:
    if processes.world > 1:
        import torch.distributed as dist

        dist.destroy_process_group()


def pick_device(kind: str, processes: Distributed | None = None) -> torch.device:
    """`kind` auto | cpu | cuda; under torchrun each process takes the GPU of its local rank."""
    if kind == "auto":
        kind = "cuda" if torch.cuda.is_available() else "cpu"
    if kind == "cuda":
        if not torch.cuda.is_available():
            raise InputError("device: cuda requested but no CUDA device is available")
        return torch.device("cuda", processes.local_rank if processes else 0)
    return torch.device("cpu")


def cpu_threads(threads: int, world: int) -> int:
    """torch's intra-op threads: `threads`, or 0 for this process's share of the cores it may use."""
    return threads or max(1, available_cores() // world)


def average_gradients(module: nn.Module, world: int) -> None:
    import torch.distributed as dist

    for parameter in module.parameters():
        if parameter.grad is not None:
            dist.all_reduce(parameter.grad)
            parameter.grad /= world


def any_process(flag: bool, processes: Distributed, device: torch.device) -> bool:
    """One decision for all processes (true if it is true in any), so none waits on the others."""
    if processes.world == 1:
        return flag
    import torch.distributed as dist

    reduced = torch.tensor([float(flag)], device=device)
    dist.all_reduce(reduced, op=dist.ReduceOp.MAX)
    return bool(reduced.item())


def sum_over_processes(counts: np.ndarray, processes: Distributed, device: torch.device) -> np.ndarray:
    """The element-wise sum of every process's `counts` (each scored its share of the validation set)."""
    if processes.world == 1:
        return counts
    import torch.distributed as dist

    reduced = torch.from_numpy(counts).to(device)
    dist.all_reduce(reduced)
    return reduced.cpu().numpy()
