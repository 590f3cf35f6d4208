"""Training checkpoints: `last.pt` after every epoch, `best.pt` on a new best, and resuming from one.

A checkpoint holds the weights, the loss's state (its uncertainty weights), the optimisers', the progress
(epochs done, global step, best score) and what `epmf export` needs besides the weights
(`checkpoint_entries`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from epmf_ros.base.errors import InputError
from epmf_ros.nn.presets import NetConfig
from epmf_ros.nn.train_config import TrainConfig


@dataclass
class Progress:
    epoch: int = 0  # epochs done: the next one to run
    step: int = 0  # optimiser steps done, the schedule's clock
    best: float = -math.inf  # the best epoch's score (validation mIoU, or minus the training loss)


def checkpoint_entries(model: nn.Module, config: TrainConfig, rig, info) -> dict:
    """What `epmf export` reads from a checkpoint besides the weights."""
    return {
        "kind": model.kind, "net_config": model.config.to_dict(), "preset": config.preset,
        "classes": list(info.classes), "palette": [list(c) for c in info.palette],
        "lidar_mean": list(info.lidar_mean), "lidar_std": list(info.lidar_std),
        "image_mean": list(info.image_mean), "image_std": list(info.image_std),
        "feature_frame": str(info.feature_frame),
        "trained_on": config.trained_on or f"{config.train.root} {list(config.train.sequences or [])}",
    }


def checkpoint_state(entries: dict, model: nn.Module, criterion: nn.Module,
                     optimizers: list[torch.optim.Optimizer], progress: Progress, config: TrainConfig,
                     metrics: dict[str, Any]) -> dict:
    """Everything a checkpoint holds, at the end of an epoch (`progress.epoch` epochs done)."""
    return {**entries, "model": model.state_dict(), "criterion": criterion.state_dict(),
            "optimizers": [o.state_dict() for o in optimizers], "epoch": progress.epoch,
            "step": progress.step, "best": progress.best, "config": config.to_dict(), "metrics": metrics}


def save_checkpoint(path: Path, state: dict) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    tmp.replace(path)  # never a half-written last.pt


def restore(path: Path, model: nn.Module, criterion: nn.Module, optimizers: list[torch.optim.Optimizer],
            kind: str, net_config: NetConfig, device: torch.device) -> Progress:
    """Loads a checkpoint into the model, the loss and the optimisers.

    Args:
        path: the checkpoint (`last.pt` of the run to continue).
        kind, net_config: what the config builds; a checkpoint of another network is refused.

    Returns:
        The progress the checkpoint had reached.

    Raises:
        InputError: no such file, or a network of another kind or size.
    """
    if not path.is_file():
        raise InputError(f"{path}: checkpoint to resume from not found")
    state = torch.load(path, map_location=device, weights_only=False)
    if state.get("kind") != kind or state.get("net_config") != net_config.to_dict():
        raise InputError(f"{path}: a {state.get('kind')} network of another size than this config's")
    model.load_state_dict(state["model"])
    criterion.load_state_dict(state["criterion"])
    for optimizer, saved in zip(optimizers, state["optimizers"], strict=True):
        optimizer.load_state_dict(saved)
    return Progress(state["epoch"], state["step"], state["best"])
