"""The hybrid optimiser (Sec. 4.2) and the learning rate it follows at each step (nn/schedule.py).

SGD with Nesterov momentum for the camera stream, Adam for the LiDAR stream (its fusion blocks included)
and the loss's uncertainty weights; the authors' recipe uses AdamW, which decays those weights too. Each
parameter group keeps its peak rate as `base_lr`, so the schedule's factor sets every group's rate.
"""

from __future__ import annotations

import torch
from torch import nn

from epmf_ros.nn.schedule import lr_factor
from epmf_ros.nn.train_config import TrainConfig

CAMERA_MODULES = ("camera_stream_encoder", "camera_stream_decoder")


def schedule(step: int, steps_per_epoch: int, config: TrainConfig) -> float:
    """Learning-rate factor at a global step: linear warm-up, then the config's cosine (nn/schedule.py)."""
    return lr_factor(step, steps_per_epoch, config.epochs, config.warmup_epochs, config.schedule)


def optimizers(model: nn.Module, criterion: nn.Module, config: TrainConfig) -> list[torch.optim.Optimizer]:
    """The hybrid optimiser: SGD + Nesterov for the camera stream, Adam for the rest (Sec. 4.2); the authors'
    recipe: AdamW, its weight decay on the loss's uncertainty weights too (one group in their code).

    Returns:
        [Adam or AdamW, SGD] (no SGD for the LiDAR-only network), each group's peak rate in `base_lr`.
    """
    camera = [p for name, p in model.named_parameters() if name.split(".")[0] in CAMERA_MODULES]
    lidar = [p for name, p in model.named_parameters() if name.split(".")[0] not in CAMERA_MODULES]
    adam_groups = [{"params": lidar, "weight_decay": config.weight_decay}]
    extra = list(criterion.parameters())
    authors = config.recipe == "authors"
    if extra:  # epmf_ros: the uncertainty weights are not decayed
        adam_groups.append({"params": extra, "weight_decay": config.weight_decay if authors else 0.0})
    result = [(torch.optim.AdamW if authors else torch.optim.Adam)(adam_groups, lr=config.lr)]
    if camera:
        result.append(torch.optim.SGD(camera, lr=config.camera_lr or config.lr, momentum=config.momentum,
                                      nesterov=True, weight_decay=config.weight_decay))
    for optimizer in result:
        for group in optimizer.param_groups:
            group["base_lr"] = group["lr"]
    return result


def set_lr(optimizers_of_run: list[torch.optim.Optimizer], factor: float) -> None:
    """Every group's rate to `factor` times its peak (`base_lr`)."""
    for optimizer in optimizers_of_run:
        for group in optimizer.param_groups:
            group["lr"] = group["base_lr"] * factor
