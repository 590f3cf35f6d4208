"""Training checkpoints: `last.pt` after every epoch, `best.pt` on a new best, and resuming from one.

A checkpoint holds the weights, the loss's state (its uncertainty weights), the optimisers', the progress
(epochs done, global step, best score) and what `epmf export` needs besides the weights
(`checkpoint_entries`).

A checkpoint may come from a colleague or a download, so it is read weights-only (`read_checkpoint`): tensors,
containers and plain values load, any other Python object is refused before it is built, so the file runs no
code. Every entry is such a plain value (the configs as `to_dict()`'s dicts), so checkpoints written before
the weights-only reading load as they are.
"""

from __future__ import annotations

import math
import pickle
import re
import shutil
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from epmf_ros.base.errors import InputError
from epmf_ros.nn.presets import NetConfig

if TYPE_CHECKING:  # PyYAML, which the config reads, is no need of a checkpoint reader (the bare GPU bench)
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


def save_checkpoint(path: Path, state: dict, copy: Path | None = None) -> None:
    """`state` in `path`, and its bytes in `copy` too (best.pt is its epoch's last.pt: pickled once)."""
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    if copy is not None:
        shutil.copyfile(tmp, copy.with_suffix(".tmp"))
        copy.with_suffix(".tmp").replace(copy)
    tmp.replace(path)  # never a half-written last.pt


def read_checkpoint(path: Path, device: torch.device | str = "cpu", what: str = "checkpoint") -> Any:
    """What a checkpoint file holds, read weights-only (no pickled object is built, no code runs).

    Raises:
        InputError: no such file, a file torch cannot read, or one holding Python objects other than tensors
            and plain values (named: what its pickle would have called).
    """
    if not path.is_file():
        raise InputError(f"{path}: {what} not found")
    try:
        with warnings.catch_warnings():  # torch warns of pickle protocols; the error below says it all
            warnings.simplefilter("ignore")
            state = torch.load(path, map_location=device, weights_only=True)
    except pickle.UnpicklingError as error:
        called = re.search(r"GLOBAL (\S+)", str(error))
        if called:
            raise InputError(f"{path}: refused: its pickle would build {called.group(1)}, and a checkpoint "
                             "holds only tensors and plain values (it was not run)") from None
        raise InputError(f"{path}: not a {what} torch can read (pickle data a weights-only load "
                         "refuses)") from None
    except Exception as error:  # torch raises many types for a corrupt or foreign file
        raise InputError(f"{path}: not a {what} torch can read ({type(error).__name__})") from None
    return state


def read_training_checkpoint(path: Path, device: torch.device | str = "cpu",
                             what: str = "checkpoint") -> dict:
    """`read_checkpoint`, and an InputError unless it holds a mapping of entries (what epmf_ros writes)."""
    state = read_checkpoint(path, device, what)
    if not isinstance(state, dict):
        raise InputError(f"{path}: not an epmf_ros {what} (a {type(state).__name__}, expected a mapping)")
    return state


def restore(path: Path, model: nn.Module, criterion: nn.Module, optimizers: list[torch.optim.Optimizer],
            kind: str, net_config: NetConfig, device: torch.device) -> Progress:
    """Loads a checkpoint into the model, the loss and the optimisers.

    Args:
        path: the checkpoint (`last.pt` of the run to continue).
        kind, net_config: what the config builds; a checkpoint of another network is refused.

    Returns:
        The progress the checkpoint had reached.

    Raises:
        InputError: no such file, one `read_checkpoint` refuses, a network of another kind or size, or entries
            that do not fit the model, the loss or the optimisers.
    """
    state = read_training_checkpoint(path, device, "checkpoint to resume from")
    if state.get("kind") != kind or state.get("net_config") != net_config.to_dict():
        raise InputError(f"{path}: a {state.get('kind')} network of another size than this config's")
    try:
        model.load_state_dict(state["model"])
        criterion.load_state_dict(state["criterion"])
        saved = state["optimizers"]
        if not isinstance(saved, list) or len(saved) != len(optimizers):
            raise ValueError(f"{len(optimizers)} optimisers in this run, the checkpoint has other ones")
        for optimizer, values in zip(optimizers, saved, strict=True):
            optimizer.load_state_dict(values)
        return Progress(int(state["epoch"]), int(state["step"]), float(state["best"]))
    except KeyError as error:
        raise InputError(f"{path}: not a checkpoint to resume from (no {error} entry)") from None
    except (ValueError, TypeError, RuntimeError, AttributeError, IndexError) as error:
        reason = (str(error).strip().splitlines() or [type(error).__name__])[0][:200]
        raise InputError(f"{path}: does not fit this run: {reason}") from None
