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
`last.pt` (and `best.pt` on a new best), one JSON line in `metrics.jsonl` and `curves.png`.
Under torchrun (WORLD_SIZE > 1) the same loop runs with DistributedDataParallel; rank 0 writes.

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
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from torch import nn
from torch.utils.data import DataLoader, Subset

from epmf_ros.errors import InputError
from epmf_ros.metrics import confusion_matrix, iou_per_class, mean_iou
from epmf_ros.nn.dataset import Augment, FolderDataset, collate, model_info_for
from epmf_ros.nn.losses import AUTHORS_CLASS_EPS, RECIPES, EPMFLoss, LossSettings, class_weights
from epmf_ros.nn.models import InferenceNet, LidarOnlyNet, TwoStreamNet, build_model
from epmf_ros.nn.presets import MODEL_KINDS, NetConfig, preset, with_settings
from epmf_ros.nn.sampling import Sampling, repeat_factors, weighted_epoch
from epmf_ros.nn.schedule import Schedule, lr_factor
from epmf_ros.rig import load_rig

CAMERA_MODULES = ("camera_stream_encoder", "camera_stream_decoder")


@dataclass(frozen=True)
class DataSplit:
    root: str
    sequences: tuple[str, ...] | None = None
    max_frames: int | None = None  # per sequence (quick runs)
    repeat: int = 1  # passes over the split per epoch (tiny data sets: fewer, longer epochs)


@dataclass(frozen=True)
class TrainConfig:
    rig: str
    train: DataSplit
    out: str
    val: DataSplit | None = None
    model: str = "epmf"
    preset: str = "small"
    dropout: float | None = None  # the network's dropout during training; None: the preset's
    net: dict = field(default_factory=dict)  # NetConfig fields over the preset's, e.g. {lidar_width: 16}
    epochs: int = 20
    time_limit_minutes: float | None = None  # a guard: no epoch starts that would end past it
    batch_size: int = 2
    crop: tuple[int, int] = (256, 1248)
    lr: float = 0.001
    camera_lr: float | None = None
    weight_decay: float = 1e-5
    momentum: float = 0.9
    warmup_epochs: float = 1.0
    workers: int = 1
    threads: int = 0
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda
    loss: LossSettings = field(default_factory=LossSettings)
    augment: Augment = field(default_factory=Augment)
    trained_on: str = ""
    recipe: str = "epmf_ros"  # epmf_ros | authors (the module docstring)
    schedule: Schedule = field(default_factory=Schedule)
    sampling: Sampling = field(default_factory=Sampling)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def load_config(path: str | Path) -> TrainConfig:
    """Read and validate a training config; every problem is an InputError naming the file and key."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: config file not found")
    try:
        values = yaml.safe_load(path.read_text())  # JSON is YAML
    except yaml.YAMLError as error:
        raise InputError(f"{path}: not valid YAML or JSON ({str(error).splitlines()[0]})") from None
    if not isinstance(values, dict):
        raise InputError(f"{path}: expected a mapping of settings")
    return config_from_dict(values, path.parent, str(path))


def config_from_dict(values: dict[str, Any], base: Path, source: str = "<config>") -> TrainConfig:
    values = dict(values)

    def where(path: str) -> str:
        return str(Path(path) if Path(path).is_absolute() else (base / path).resolve())

    def split(name: str, item: Any) -> DataSplit:
        if not isinstance(item, dict) or "root" not in item:
            raise InputError(f"{source}: data.{name}: expected {{root: FOLDER, sequences: [...]}}")
        unknown = set(item) - {"root", "sequences", "max_frames", "repeat"}
        if unknown:
            raise InputError(f"{source}: data.{name}: unknown keys {', '.join(sorted(unknown))}")
        sequences = item.get("sequences")
        return DataSplit(where(str(item["root"])), tuple(str(s) for s in sequences) if sequences else None,
                         item.get("max_frames"), int(item.get("repeat", 1)))

    data = values.pop("data", None)
    if not isinstance(data, dict) or "train" not in data:
        raise InputError(f"{source}: data.train: missing")
    for key in ("rig", "out"):
        if not isinstance(values.get(key), str):
            raise InputError(f"{source}: {key}: missing (a path)")
    fields = {f.name: f for f in dataclasses.fields(TrainConfig)}
    unknown = set(values) - set(fields)
    if unknown:
        raise InputError(f"{source}: unknown keys {', '.join(sorted(unknown))}")
    try:
        loss = LossSettings(**(values.pop("loss", None) or {}))
        augment = values.pop("augment", None) or {}
        augment = Augment(**{k: tuple(v) if isinstance(v, list) else v for k, v in augment.items()})
        schedule_ = Schedule(**(values.pop("schedule", None) or {}))
        sampling = Sampling(**(values.pop("sampling", None) or {}))
    except (TypeError, ValueError) as error:
        raise InputError(f"{source}: {error}") from None
    config = TrainConfig(
        **{**values, "rig": where(values["rig"]), "out": where(values["out"]),
           "crop": tuple(int(v) for v in values.get("crop", (256, 1248)))},
        train=split("train", data["train"]), val=split("val", data["val"]) if data.get("val") else None,
        loss=loss, augment=augment, schedule=schedule_, sampling=sampling)
    if not isinstance(config.net, dict):
        raise InputError(f"{source}: net: expected a mapping of network settings")
    try:
        with_settings(NetConfig(), config.net)  # names and values, before any data is read
    except InputError as error:
        raise InputError(f"{source}: net: {error}") from None
    if config.recipe not in RECIPES:
        raise InputError(f"{source}: recipe: {config.recipe!r} is not one of {', '.join(RECIPES)}")
    if config.model not in MODEL_KINDS:
        raise InputError(f"{source}: model: {config.model!r} is not one of {', '.join(MODEL_KINDS)}")
    for key in ("epochs", "batch_size"):
        if not isinstance(getattr(config, key), int) or getattr(config, key) < 1:
            raise InputError(f"{source}: {key}: expected a positive integer")
    if len(config.crop) != 2 or min(config.crop) <= 0:
        raise InputError(f"{source}: crop: expected [height, width]")
    return config


def schedule(step: int, steps_per_epoch: int, config: TrainConfig) -> float:
    """Learning-rate factor at a global step: linear warm-up, then the config's cosine (nn/schedule.py)."""
    return lr_factor(step, steps_per_epoch, config.epochs, config.warmup_epochs, config.schedule)


def optimizers(model: nn.Module, criterion: nn.Module, config: TrainConfig) -> list[torch.optim.Optimizer]:
    """The hybrid optimiser: SGD + Nesterov for the camera stream, Adam for the rest (Sec. 4.2); the authors'
    recipe: AdamW, its weight decay on the loss's uncertainty weights too (one group in their code)."""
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


def set_lr(optimizers_: list[torch.optim.Optimizer], factor: float) -> None:
    for optimizer in optimizers_:
        for group in optimizer.param_groups:
            group["lr"] = group["base_lr"] * factor


@dataclass
class Distributed:
    world: int = 1
    rank: int = 0
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup_distributed(device_kind: str) -> Distributed:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Distributed()
    import torch.distributed as dist

    dist.init_process_group("nccl" if device_kind == "cuda" else "gloo")
    return Distributed(world, dist.get_rank(), int(os.environ.get("LOCAL_RANK", "0")))


def pick_device(config: TrainConfig, dist_info: Distributed | None = None) -> torch.device:
    kind = config.device
    if kind == "auto":
        kind = "cuda" if torch.cuda.is_available() else "cpu"
    if kind == "cuda":
        if not torch.cuda.is_available():
            raise InputError("device: cuda requested but no CUDA device is available")
        return torch.device("cuda", dist_info.local_rank if dist_info else 0)
    return torch.device("cpu")


def cpu_threads(config: TrainConfig, world: int) -> int:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return config.threads or max(1, cores // world)


def average_gradients(module: nn.Module, world: int) -> None:
    import torch.distributed as dist

    for parameter in module.parameters():
        if parameter.grad is not None:
            dist.all_reduce(parameter.grad)
            parameter.grad /= world


def over_time(mine: bool, dist_info: Distributed, device: torch.device) -> bool:
    """One decision for all processes (any over the limit stops them all), so none waits on the others."""
    if dist_info.world == 1:
        return mine
    import torch.distributed as dist

    flag = torch.tensor([float(mine)], device=device)
    dist.all_reduce(flag, op=dist.ReduceOp.MAX)
    return bool(flag.item())


def use_channel_dropout(model: nn.Module) -> None:
    """The authors' recipe: the camera stream drops whole channels (Dropout2d) at the same rate. Training only:
    inference has no dropout, so the exported graph is the same."""
    encoder = getattr(model, "camera_stream_encoder", None)
    if encoder is not None and isinstance(encoder.dropout, nn.Dropout):
        encoder.dropout = nn.Dropout2d(encoder.dropout.p)


def _worker_init(_: int) -> None:
    torch.set_num_threads(1)  # the main process's threads do the convolutions


def checkpoint_entries(model: nn.Module, config: TrainConfig, rig, info) -> dict:
    """What `epmf export` reads from a checkpoint besides the weights."""
    return {
        "kind": model.kind, "net_config": model.config.to_dict(), "preset": config.preset,
        "classes": list(info.classes), "palette": [list(c) for c in info.palette],
        "lidar_mean": list(info.lidar_mean), "lidar_std": list(info.lidar_std),
        "image_mean": list(info.image_mean), "image_std": list(info.image_std),
        "feature_frame": info.feature_frame,
        "trained_on": config.trained_on or f"{config.train.root} {list(config.train.sequences or [])}",
    }


def save_checkpoint(path: Path, state: dict) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    tmp.replace(path)  # never a half-written last.pt


@torch.no_grad()
def validate(model: TwoStreamNet | LidarOnlyNet, loader: DataLoader, n_classes: int, device: torch.device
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


def read_history(path: Path, before_epoch: int) -> list[dict]:
    if not path.is_file():
        return []
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return [row for row in rows if row["epoch"] < before_epoch]


def plot_curves(history: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [row["epoch"] + 1 for row in history]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    axes[0].plot(epochs, [row["train"]["task"] for row in history], marker="o", label="Eq. (17) sum")
    axes[0].plot(epochs, [row["train"]["lidar_focal"] for row in history], marker=".", label="LiDAR focal")
    axes[0].set_title("training loss")
    axes[0].legend()
    if any(row.get("val_miou") is not None for row in history):
        miou = [row.get("val_miou") for row in history]
        axes[1].plot(epochs, [float("nan") if v is None else 100 * v for v in miou], marker="o")
    axes[1].set_title("validation mIoU (%)")
    axes[2].plot(epochs, [row["lr"] for row in history], marker=".")
    axes[2].set_title("learning rate (end of epoch)")
    for ax in axes:
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(args) -> int:
    config = load_config(args.config)
    resume = getattr(args, "resume", None)
    if resume is True:
        resume = Path(config.out) / "last.pt"
    return train(config, Path(resume) if resume else None)


def train(config: TrainConfig, resume: Path | None = None, stop_after: int | None = None) -> int:
    """Run (or continue) one training; returns 0. `stop_after` ends this process after that many epochs
    (of the whole run) as an interruption would, leaving the schedule of `config.epochs` in place."""
    dist_info = setup_distributed("cuda" if config.device != "cpu" and torch.cuda.is_available() else "cpu")
    device = pick_device(config, dist_info)
    torch.set_num_threads(cpu_threads(config, dist_info.world))
    rig = load_rig(config.rig)
    net_config = with_settings(preset(config.preset, classes=len(rig.classes)), config.net)
    if config.dropout is not None:
        net_config = dataclasses.replace(net_config, dropout=float(config.dropout))
    info = model_info_for(rig, config.model, config.preset, net_config.to_dict())
    train_set = FolderDataset(config.train.root, config.train.sequences, rig, info, crop=config.crop,
                              augment=config.augment, seed=config.seed, max_frames=config.train.max_frames)
    val_set = None
    if config.val is not None:
        val_set = FolderDataset(config.val.root, config.val.sequences, rig, info,
                                max_frames=config.val.max_frames)
    if len(train_set) < config.batch_size * dist_info.world:
        raise InputError(f"{len(train_set)} training samples, fewer than one batch of {config.batch_size}"
                         + (f" per each of {dist_info.world} processes" if dist_info.world > 1 else ""))

    torch.manual_seed(config.seed)
    model = build_model(config.model, net_config).to(device)
    authors = config.recipe == "authors"
    if authors:
        use_channel_dropout(model)
    alpha = class_weights(train_set.class_counts(), **({"eps": AUTHORS_CLASS_EPS} if authors else {}))
    criterion = EPMFLoss(config.loss, alpha, camera=config.model != "lidar_only", recipe=config.recipe).to(device)
    opts = optimizers(model, criterion, config)
    out = Path(config.out)
    start_epoch, step, best = 0, 0, -math.inf
    if resume is not None:
        if not resume.is_file():
            raise InputError(f"{resume}: checkpoint to resume from not found")
        state = torch.load(resume, map_location=device, weights_only=False)
        if state.get("kind") != config.model or state.get("net_config") != net_config.to_dict():
            raise InputError(f"{resume}: a {state.get('kind')} network of another size than this config's")
        model.load_state_dict(state["model"])
        criterion.load_state_dict(state["criterion"])
        for optimizer, saved in zip(opts, state["optimizers"], strict=True):
            optimizer.load_state_dict(saved)
        start_epoch, step, best = state["epoch"], state["step"], state["best"]
        if start_epoch >= config.epochs:
            print(f"{resume}: already trained for {start_epoch} of {config.epochs} epochs; nothing to do")
            return 0
    trained = model
    if dist_info.world > 1:
        trained = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None)

    shard = list(range(dist_info.rank, len(train_set) * config.train.repeat, dist_info.world))
    per_epoch = len(shard) // config.batch_size
    weights = None
    if config.sampling.kind == "class_aware":
        weights = repeat_factors(train_set.view_class_counts(), config.sampling)
        if dist_info.main:
            print(f"class-aware sampling: {int((weights > 1).sum())} of {len(weights)} items repeated, "
                  f"weights up to {weights.max():.2f}")
    if dist_info.main:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps(config.to_dict(), indent=1, default=list))
    history = read_history(out / "metrics.jsonl", start_epoch) if dist_info.main else []
    entries = checkpoint_entries(model, config, rig, info)
    from tqdm import tqdm

    process_started = time.perf_counter()
    for epoch in range(start_epoch, min(config.epochs, stop_after or config.epochs)):
        started = time.perf_counter()
        train_set.set_epoch(epoch)
        # Every draw of the epoch (order, augmentation, dropout) hangs on (seed, epoch): a resumed run
        # repeats exactly what an uninterrupted one would have done.
        generator = torch.Generator().manual_seed(config.seed * 100_003 + epoch)
        torch.manual_seed(config.seed * 100_003 + epoch)
        if weights is None:
            subset, shuffle = Subset(train_set, shard), True
        else:  # one draw for all processes (same generator), each takes its share
            order = weighted_epoch(weights, len(train_set) * config.train.repeat, generator)
            subset, shuffle = Subset(train_set, order[dist_info.rank::dist_info.world]), False
        loader = DataLoader(subset, batch_size=config.batch_size, shuffle=shuffle, drop_last=True,
                            num_workers=config.workers, generator=generator, collate_fn=collate,
                            worker_init_fn=_worker_init, pin_memory=device.type == "cuda")
        trained.train()
        sums: dict[str, float] = {}
        bar = tqdm(loader, desc=f"epoch {epoch + 1}/{config.epochs}", disable=None if dist_info.main else True,
                   dynamic_ncols=True, leave=False)
        for batch in bar:
            set_lr(opts, schedule(step, per_epoch, config))
            lidar = batch["lidar"].to(device, non_blocking=True)
            rgb = batch["rgb"].to(device, non_blocking=True)
            target = batch["label"].to(device, non_blocking=True)
            output = trained(lidar, rgb) if config.model != "lidar_only" else trained(lidar)
            total, terms = criterion(output.lidar, output.camera, target)
            if not torch.isfinite(total):
                raise RuntimeError(f"loss is {float(total)} at step {step} (epoch {epoch + 1}): lower lr or camera_lr")
            for optimizer in opts:
                optimizer.zero_grad(set_to_none=True)
            total.backward()
            if dist_info.world > 1:
                average_gradients(criterion, dist_info.world)  # DDP averages only the network's
            for optimizer in opts:
                optimizer.step()
            step += 1
            for key, value in {"total": total.detach(), **terms}.items():
                sums[key] = sums.get(key, 0.0) + value  # tensors: no device sync per step
            if step % 10 == 0:
                bar.set_postfix(loss=f"{float(terms['task']):.3f}", refresh=False)
        bar.close()
        train_seconds = time.perf_counter() - started
        row: dict[str, Any] = {
            "epoch": epoch, "step": step, "lr": opts[0].param_groups[0]["lr"],
            "lr_camera": opts[1].param_groups[0]["lr"] if len(opts) > 1 else None,
            "train": {key: float(value) / max(per_epoch, 1) for key, value in sums.items()},
            "train_seconds": round(train_seconds, 2),
            "samples_per_second": round(per_epoch * config.batch_size / max(train_seconds, 1e-9), 3),
        }
        if criterion.log_vars is not None or criterion.sigmas is not None:
            row["loss_weights"] = dict(zip(criterion.names, criterion.weights().tolist(), strict=True))
        score = -row["train"]["task"]
        if val_set is not None:
            mine = Subset(val_set, range(dist_info.rank, len(val_set), dist_info.world))
            confusion = validate(model, DataLoader(mine, batch_size=1, num_workers=config.workers,
                                                   collate_fn=collate, worker_init_fn=_worker_init),
                                 len(rig.classes), device)
            if dist_info.world > 1:
                import torch.distributed as dist

                reduced = torch.from_numpy(confusion).to(device)
                dist.all_reduce(reduced)
                confusion = reduced.cpu().numpy()
            miou = mean_iou(confusion)
            row["val_miou"] = None if math.isnan(miou) else miou
            row["val_iou"] = {name: (None if math.isnan(v) else v)
                              for name, v in zip(rig.classes, iou_per_class(confusion).tolist(), strict=True)}
            score = miou if not math.isnan(miou) else -math.inf
        row["seconds"] = round(time.perf_counter() - started, 2)
        if dist_info.main:
            improved = score > best
            best = max(best, score)
            state = {**entries, "model": model.state_dict(), "criterion": criterion.state_dict(),
                     "optimizers": [o.state_dict() for o in opts], "epoch": epoch + 1, "step": step,
                     "best": best, "config": config.to_dict(), "metrics": row}
            save_checkpoint(out / "last.pt", state)
            if improved:
                save_checkpoint(out / "best.pt", state)
            history.append(row)
            (out / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in history))
            plot_curves(history, out / "curves.png")
            shown = f"val mIoU {100 * row['val_miou']:.1f} %" if row.get("val_miou") is not None else ""
            tqdm.write(f"epoch {epoch + 1}/{config.epochs}: loss {row['train']['task']:.4f} {shown} "
                       f"({row['seconds']:.0f} s)")
        if config.time_limit_minutes is not None and epoch + 1 < config.epochs:
            elapsed = time.perf_counter() - process_started
            if over_time(elapsed + row["seconds"] > 60 * config.time_limit_minutes, dist_info, device):
                if dist_info.main:
                    tqdm.write(f"stopping after epoch {epoch + 1} of {config.epochs}: another would end past "
                               f"time_limit_minutes {config.time_limit_minutes:g} (--resume continues)")
                break
    if dist_info.world > 1:
        import torch.distributed as dist

        dist.destroy_process_group()
    return 0
