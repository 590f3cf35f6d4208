"""`epmf train --config FILE [--resume]`: EPMF, PMF or the LiDAR-only baseline on SemanticKITTI-layout data
(paper Sec. 4.2).

The hybrid optimiser: SGD with Nesterov momentum 0.9 for the camera stream, Adam for the LiDAR stream (its
fusion blocks included) and the loss's uncertainty weights; weight decay 1e-5; one learning-rate schedule,
a function of the global step only (linear warm-up over the first epoch, then cosine to 0, or cosine cycles
with warm restarts: nn/schedule.py), so a resumed run continues it exactly. `best.pt` is the epoch of the
highest validation mIoU (the lowest training loss without a validation split).

Two recipes: `epmf_ros` (the shipped models') and `authors`, the authors' public training code: their loss
variants (nn/losses.py), class weights with eps 1e-8, AdamW in place of Adam (the uncertainty weights decay
with the LiDAR stream there), and channel dropout (Dropout2d) after the camera stream's last two stages.

Each epoch: train, validate (mIoU per point over the view's points, as the evaluator counts), write
`last.pt` (and `best.pt` on a new best), one JSON line in `metrics.jsonl`; `curves.png` at most every 30 s
and at the end (nn/curves.py).
Under torchrun (WORLD_SIZE > 1) the same loop runs with DistributedDataParallel; rank 0 writes.

This module is the loop; the config is nn/train_config.py, the optimisers nn/optim.py, the process group
nn/distributed.py, checkpoints nn/checkpoints.py, `metrics.jsonl` and the plot nn/curves.py.

Config (YAML or JSON; paths relative to the config file's folder):

    rig: synthetic.yaml                 # rig YAML: calibration fallback, normalisation, CAC policy, classes
    model: epmf                         # epmf | pmf | lidar_only
    preset: small                       # paper | small
    data:
      train: {root: ../data/synthetic, sequences: ["00", "01"]}
      val: {root: ../data/synthetic, sequences: ["02"]}   # optional
    epochs: 20
    time_limit_minutes: 90              # optional: start no epoch that would end past it
    batch_size: 2
    crop: [256, 1248]                   # training crop (h, w), multiples of 32
    lr: 0.001                           # both streams' peak learning rate; camera_lr overrides the camera's
    dropout: 0.0                        # optional: the network's dropout in training (default: the preset's)
    net: {lidar_width: 16}              # optional: network settings over the preset's (nn/presets.py)
    workers: 1                          # DataLoader worker processes
    threads: 0                          # torch intra-op threads; 0: the cores this process may use
    out: ../runs/synthetic_small
    seed: 0
    recipe: epmf_ros                    # epmf_ros | authors
    loss: {tau: 0.7, lovasz: 1.0, perception: 0.5, focal_gamma: 2.0, learned_weights: true}
    augment: {flip: true, scale: [1.0, 1.2], jitter: [0.4, 0.4, 0.4], rotation: 15.0}
    schedule: {kind: cosine}            # or {kind: restarts, cycle_epochs: 5, cycle_mult: 2, min_factor: 0}
    sampling: {kind: uniform}           # or {kind: class_aware, threshold: 0.1, power: 0.5, min_points: 10}
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Subset

from epmf_ros.base.errors import InputError
from epmf_ros.core.metrics import confusion_matrix, iou_per_class, mean_iou
from epmf_ros.core.model_info import ModelInfo, ModelKind
from epmf_ros.core.rig import Rig, load_rig
from epmf_ros.nn.checkpoints import Progress, checkpoint_entries, checkpoint_state, restore, save_checkpoint
from epmf_ros.nn.curves import Curves, read_history, write_history
from epmf_ros.nn.dataset import FolderDataset, collate, model_info_for
from epmf_ros.nn.distributed import (
    Distributed,
    any_process,
    average_gradients,
    cpu_threads,
    end_distributed,
    pick_device,
    setup_distributed,
    sum_over_processes,
)
from epmf_ros.nn.losses import AUTHORS_CLASS_EPS, EPMFLoss, class_weights
from epmf_ros.nn.models import InferenceNet, LidarOnlyNet, TwoStreamNet, build_model
from epmf_ros.nn.optim import optimizers, schedule, set_lr
from epmf_ros.nn.presets import NetConfig, preset, with_settings
from epmf_ros.nn.sampling import repeat_factors, weighted_epoch
from epmf_ros.nn.train_config import TrainConfig, load_config


@dataclass
class Run:
    """One training process's state: what `prepare_run` builds, then what the epochs advance."""

    config: TrainConfig
    processes: Distributed
    device: torch.device
    rig: Rig
    info: ModelInfo
    net_config: NetConfig
    train_set: FolderDataset
    val_set: FolderDataset | None
    model: TwoStreamNet | LidarOnlyNet
    criterion: EPMFLoss
    optimizers: list[torch.optim.Optimizer]
    progress: Progress = dataclasses.field(default_factory=Progress)
    trained: nn.Module | None = None  # the model, or its DistributedDataParallel wrapper
    shard: list[int] = dataclasses.field(default_factory=list)  # this process's items of a uniform epoch
    per_epoch: int = 0  # optimiser steps per epoch
    weights: np.ndarray | None = None  # class-aware sampling's weight per item; None: uniform
    history: list[dict] = dataclasses.field(default_factory=list)  # metrics rows (rank 0)
    show_progress: bool = True  # bars on stderr (rank 0), as every long command has
    curves: Curves | None = None  # rank 0's curves.png

    @property
    def out(self) -> Path:
        return Path(self.config.out)


def main(args) -> int:
    config = load_config(args.config)
    resume = getattr(args, "resume", None)
    if resume is True:
        resume = Path(config.out) / "last.pt"
    try:
        return train(config, Path(resume) if resume else None,
                     progress=not getattr(args, "no_progress", False))
    except KeyboardInterrupt:
        print(f"epmf train: {interrupted_line(config, args.config)}", file=sys.stderr)
        return 130


def interrupted_line(config: TrainConfig, config_path: str) -> str:
    """What an interrupted run left and how to go on: every finished epoch is in last.pt."""
    last = Path(config.out) / "last.pt"
    if not last.is_file():
        return f"interrupted before the first epoch ended; nothing saved in {config.out}"
    history = Path(config.out) / "metrics.jsonl"
    done = len(history.read_text().splitlines()) if history.is_file() else "the last finished"
    return (f"interrupted: {last} holds epoch {done} of {config.epochs}; "
            f"`epmf train --config {config_path} --resume` continues from there")


def train(config: TrainConfig, resume: Path | None = None, stop_after: int | None = None,
          progress: bool = True) -> int:
    """Run (or continue) one training; returns 0. `stop_after` ends this process after that many epochs
    (of the whole run) as an interruption would, leaving the schedule of `config.epochs` in place;
    `progress`: a bar per epoch and per validation on stderr."""
    run = prepare_run(config)
    run.show_progress = progress
    if resume is not None:
        run.progress = restore(resume, run.model, run.criterion, run.optimizers, config.model, run.net_config,
                               run.device)
        if run.progress.epoch >= config.epochs:
            print(f"{resume}: already trained for {run.progress.epoch} of {config.epochs} epochs; "
                  "nothing to do")
            return 0
    begin_epochs(run)
    process_started = time.perf_counter()
    for epoch in range(run.progress.epoch, min(config.epochs, stop_after or config.epochs)):
        started = time.perf_counter()
        row = train_epoch(run, epoch)
        score = validate_epoch(run, row)
        row["seconds"] = round(time.perf_counter() - started, 2)
        save_epoch(run, epoch, row, score)
        if out_of_time(run, epoch, time.perf_counter() - process_started + row["seconds"]):
            break
    if run.curves is not None:
        run.curves.update(run.history, final=True)
    end_distributed(run.processes)
    return 0


def network_config(config: TrainConfig, classes: int) -> NetConfig:
    """The network a training config builds: its preset, with the config's `net` settings and dropout
    over it."""
    net_config = with_settings(preset(config.preset, classes=classes), config.net)
    if config.dropout is not None:
        net_config = dataclasses.replace(net_config, dropout=float(config.dropout))
    return net_config


def prepare_run(config: TrainConfig) -> Run:
    """The process group, device and threads; the rig, the data sets, the network, the loss, the
    optimisers."""
    processes = setup_distributed("cuda" if config.device != "cpu" and torch.cuda.is_available() else "cpu")
    device = pick_device(config.device, processes)
    torch.set_num_threads(cpu_threads(config.threads, processes.world))
    rig = load_rig(config.rig)
    net_config = network_config(config, classes=len(rig.classes))
    info = model_info_for(rig, config.model, config.preset, net_config.to_dict())
    train_set = FolderDataset(config.train.root, config.train.sequences, rig, info, crop=config.crop,
                              augment=config.augment, seed=config.seed, max_frames=config.train.max_frames)
    val_set = None
    if config.val is not None:
        val_set = FolderDataset(config.val.root, config.val.sequences, rig, info,
                                max_frames=config.val.max_frames)
    if len(train_set) < config.batch_size * processes.world:
        raise InputError(f"{len(train_set)} training samples, fewer than one batch of {config.batch_size}"
                         + (f" per each of {processes.world} processes" if processes.world > 1 else ""))

    torch.manual_seed(config.seed)
    model = build_model(config.model, net_config).to(device)
    authors = config.recipe == "authors"
    if authors:
        use_channel_dropout(model)
    alpha = class_weights(train_set.class_counts(), **({"eps": AUTHORS_CLASS_EPS} if authors else {}))
    camera = config.model != ModelKind.LIDAR_ONLY
    criterion = EPMFLoss(config.loss, alpha, camera=camera, recipe=config.recipe).to(device)
    return Run(config, processes, device, rig, info, net_config, train_set, val_set, model, criterion,
               optimizers(model, criterion, config))


def begin_epochs(run: Run) -> None:
    """What the epochs share: the DDP wrapper, this process's shard, the sampling weights, the out folder
    (with config.json) and the history so far."""
    config, processes = run.config, run.processes
    run.trained = run.model
    if processes.world > 1:
        run.trained = nn.parallel.DistributedDataParallel(
            run.model, device_ids=[run.device.index] if run.device.type == "cuda" else None)
    run.shard = list(range(processes.rank, len(run.train_set) * config.train.repeat, processes.world))
    run.per_epoch = len(run.shard) // config.batch_size
    if config.sampling.kind == "class_aware":
        run.weights = repeat_factors(run.train_set.view_class_counts(), config.sampling)
        if processes.main:
            print(f"class-aware sampling: {int((run.weights > 1).sum())} of {len(run.weights)} items "
                  f"repeated, weights up to {run.weights.max():.2f}")
    if processes.main:
        run.out.mkdir(parents=True, exist_ok=True)
        (run.out / "config.json").write_text(json.dumps(config.to_dict(), indent=1, default=list))
        run.history = read_history(run.out / "metrics.jsonl", run.progress.epoch)
        run.curves = Curves(run.out / "curves.png")


def epoch_loader(run: Run, epoch: int) -> DataLoader:
    """This process's batches of the epoch, uniform or class-aware."""
    config, processes = run.config, run.processes
    run.train_set.set_epoch(epoch)
    # Every draw of the epoch (order, augmentation, dropout) hangs on (seed, epoch): a resumed run
    # repeats exactly what an uninterrupted one would have done.
    generator = torch.Generator().manual_seed(config.seed * 100_003 + epoch)
    torch.manual_seed(config.seed * 100_003 + epoch)
    if run.weights is None:
        subset, shuffle = Subset(run.train_set, run.shard), True
    else:  # one draw for all processes (same generator), each takes its share
        order = weighted_epoch(run.weights, len(run.train_set) * config.train.repeat, generator)
        subset, shuffle = Subset(run.train_set, order[processes.rank::processes.world]), False
    return DataLoader(subset, batch_size=config.batch_size, shuffle=shuffle, drop_last=True,
                      num_workers=config.workers, generator=generator, collate_fn=collate,
                      worker_init_fn=_worker_init, pin_memory=run.device.type == "cuda")


def train_epoch(run: Run, epoch: int) -> dict[str, Any]:
    """One pass of optimiser steps; returns the epoch's metrics row so far (losses averaged per step)."""
    from tqdm import tqdm

    config = run.config
    started = time.perf_counter()
    loader = epoch_loader(run, epoch)
    run.trained.train()
    sums: dict[str, float] = {}
    bar = tqdm(loader, desc=f"epoch {epoch + 1}/{config.epochs}", unit="batch", file=sys.stderr,
               disable=not (run.show_progress and run.processes.main), dynamic_ncols=True, leave=False)
    for batch in bar:
        set_lr(run.optimizers, schedule(run.progress.step, run.per_epoch, config))
        total, terms = train_step(run, batch, epoch)
        run.progress.step += 1
        for key, value in {"total": total.detach(), **terms}.items():
            sums[key] = sums.get(key, 0.0) + value  # tensors: no device sync per step
        if run.progress.step % 10 == 0:
            bar.set_postfix(loss=f"{float(terms['task']):.3f}", refresh=False)
    bar.close()
    seconds = time.perf_counter() - started
    opts = run.optimizers
    row: dict[str, Any] = {
        "epoch": epoch, "step": run.progress.step, "lr": opts[0].param_groups[0]["lr"],
        "lr_camera": opts[1].param_groups[0]["lr"] if len(opts) > 1 else None,
        "train": {key: float(value) / max(run.per_epoch, 1) for key, value in sums.items()},
        "train_seconds": round(seconds, 2),
        "samples_per_second": round(run.per_epoch * config.batch_size / max(seconds, 1e-9), 3),
    }
    criterion = run.criterion
    if criterion.log_vars is not None or criterion.sigmas is not None:
        row["loss_weights"] = dict(zip(criterion.names, criterion.weights().tolist(), strict=True))
    return row


def train_step(run: Run, batch: dict, epoch: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Forward, the loss (Eq. 17), backward and one step of every optimiser; returns (total, terms)."""
    lidar = batch["lidar"].to(run.device, non_blocking=True)
    rgb = batch["rgb"].to(run.device, non_blocking=True)
    target = batch["label"].to(run.device, non_blocking=True)
    output = run.trained(lidar, rgb) if run.config.model != ModelKind.LIDAR_ONLY else run.trained(lidar)
    total, terms = run.criterion(output.lidar, output.camera, target)
    if not torch.isfinite(total):
        raise RuntimeError(f"loss is {float(total)} at step {run.progress.step} (epoch {epoch + 1}): "
                           "lower lr or camera_lr")
    for optimizer in run.optimizers:
        optimizer.zero_grad(set_to_none=True)
    total.backward()
    if run.processes.world > 1:
        average_gradients(run.criterion, run.processes.world)  # DDP averages only the network's
    for optimizer in run.optimizers:
        optimizer.step()
    return total, terms


def validate_epoch(run: Run, row: dict[str, Any]) -> float:
    """Adds the validation mIoU and IoUs to `row`; returns the epoch's score for `best.pt` (the mIoU, or
    minus the training loss without a validation split)."""
    if run.val_set is None:
        return -row["train"]["task"]
    processes = run.processes
    mine = Subset(run.val_set, range(processes.rank, len(run.val_set), processes.world))
    loader = DataLoader(mine, batch_size=1, num_workers=run.config.workers, collate_fn=collate,
                        worker_init_fn=_worker_init)
    from tqdm import tqdm

    bar = tqdm(loader, desc="validate", unit="frame", file=sys.stderr, dynamic_ncols=True, leave=False,
               disable=not (run.show_progress and processes.main))
    confusion = validate(run.model, bar, len(run.rig.classes), run.device)
    bar.close()
    confusion = sum_over_processes(confusion, processes, run.device)
    miou = mean_iou(confusion)
    row["val_miou"] = None if math.isnan(miou) else miou
    row["val_iou"] = {name: (None if math.isnan(v) else v)
                      for name, v in zip(run.rig.classes, iou_per_class(confusion).tolist(), strict=True)}
    return miou if not math.isnan(miou) else -math.inf


@torch.no_grad()
def validate(model: TwoStreamNet | LidarOnlyNet, loader: Iterable[dict], n_classes: int, device: torch.device
             ) -> np.ndarray:
    """Confusion matrix over the views' points: each point takes its pixel's prediction (Sec. 3.5)."""
    net = InferenceNet(model).eval()
    confusion = np.zeros((n_classes, n_classes), dtype=np.int64)
    for batch in loader:
        rgb = batch["rgb"].to(device) if net.camera_stream_encoder is not None else None
        # The views' point counts differ: pad each to the longest, and score only its own points.
        pixels = nn.utils.rnn.pad_sequence(list(batch["point_pixel"]), batch_first=True)
        labels, _ = net(batch["lidar"].to(device), rgb, pixels.to(device))
        for pred, gt in zip(labels.cpu(), batch["point_label"], strict=True):
            confusion += confusion_matrix(pred[: len(gt)].numpy(), gt.numpy(), n_classes)
    return confusion


def save_epoch(run: Run, epoch: int, row: dict[str, Any], score: float) -> None:
    """Rank 0: `last.pt`, `best.pt` on a new best, the metrics line, the curves and one line of progress."""
    run.progress.epoch = epoch + 1
    if not run.processes.main:
        return
    from tqdm import tqdm

    progress = run.progress
    improved = score > progress.best
    progress.best = max(progress.best, score)
    state = checkpoint_state(checkpoint_entries(run.model, run.config, run.rig, run.info), run.model,
                             run.criterion, run.optimizers, progress, run.config, row)
    save_checkpoint(run.out / "last.pt", state, copy=run.out / "best.pt" if improved else None)
    run.history.append(row)
    write_history(run.history, run.out / "metrics.jsonl")
    run.curves.update(run.history)
    shown = f"val mIoU {100 * row['val_miou']:.1f} %" if row.get("val_miou") is not None else ""
    tqdm.write(f"epoch {epoch + 1}/{run.config.epochs}: loss {row['train']['task']:.4f} {shown} "
               f"({row['seconds']:.0f} s)")


def out_of_time(run: Run, epoch: int, end_of_next: float) -> bool:
    """Whether another epoch, ending `end_of_next` seconds after the process started (if it takes as long
    as this one), would end past `time_limit_minutes`; one answer for all processes."""
    config = run.config
    if config.time_limit_minutes is None or epoch + 1 >= config.epochs:
        return False
    if not any_process(end_of_next > 60 * config.time_limit_minutes, run.processes, run.device):
        return False
    if run.processes.main:
        from tqdm import tqdm

        tqdm.write(f"stopping after epoch {epoch + 1} of {config.epochs}: another would end past "
                   f"time_limit_minutes {config.time_limit_minutes:g} (--resume continues)")
    return True


def use_channel_dropout(model: nn.Module) -> None:
    """The authors' recipe: the camera stream drops whole channels (Dropout2d) at the same rate. Training
    only: inference has no dropout, so the exported graph is the same."""
    encoder = getattr(model, "camera_stream_encoder", None)
    if encoder is not None and isinstance(encoder.dropout, nn.Dropout):
        encoder.dropout = nn.Dropout2d(encoder.dropout.p)


def _worker_init(_: int) -> None:
    torch.set_num_threads(1)  # the main process's threads do the convolutions
