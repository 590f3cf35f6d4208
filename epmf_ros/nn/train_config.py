"""The training config: `TrainConfig` and its reader (`epmf train --config FILE`, keys in nn/train.py's
docstring). Every problem is an InputError naming the file and the key, before any data is read."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from epmf_ros.base.errors import InputError
from epmf_ros.base.input_files import existing_file
from epmf_ros.core.model_info import MODEL_KINDS, ModelKind
from epmf_ros.nn.dataset import Augment
from epmf_ros.nn.losses import RECIPES, LossSettings
from epmf_ros.nn.presets import NetConfig, with_settings
from epmf_ros.nn.sampling import Sampling
from epmf_ros.nn.schedule import Schedule

DEFAULT_CROP = (256, 1248)
SPLIT_KEYS = {"root", "sequences", "max_frames", "repeat"}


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
    model: str = ModelKind.EPMF.value  # ModelKind
    preset: str = "small"
    dropout: float | None = None  # the network's dropout during training; None: the preset's
    net: dict = field(default_factory=dict)  # NetConfig fields over the preset's, e.g. {lidar_width: 16}
    epochs: int = 20
    time_limit_minutes: float | None = None  # a guard: no epoch starts that would end past it
    batch_size: int = 2
    crop: tuple[int, int] = DEFAULT_CROP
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
    recipe: str = "epmf_ros"  # epmf_ros | authors (nn/train.py's docstring)
    schedule: Schedule = field(default_factory=Schedule)
    sampling: Sampling = field(default_factory=Sampling)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def load_config(path: str | Path) -> TrainConfig:
    """Read and validate a training config; every problem is an InputError naming the file and key."""
    path = existing_file(path, "config file")
    try:
        values = yaml.safe_load(path.read_text())  # JSON is YAML
    except yaml.YAMLError as error:
        raise InputError(f"{path}: not valid YAML or JSON ({str(error).splitlines()[0]})") from None
    if not isinstance(values, dict):
        raise InputError(f"{path}: expected a mapping of settings")
    return config_from_dict(values, path.parent, str(path))


def config_from_dict(values: dict[str, Any], base: Path, source: str = "<config>") -> TrainConfig:
    """A TrainConfig from a config's mapping.

    Args:
        values: the config's top-level keys (TrainConfig's fields, `data` holding the splits).
        base: the folder relative paths (rig, out, the splits' roots) are resolved against.
        source: the name errors give (the file).

    Returns:
        The validated config, paths absolute.
    """
    values = dict(values)

    def where(path: str) -> str:
        return str(Path(path) if Path(path).is_absolute() else (base / path).resolve())

    data = values.pop("data", None)
    if not isinstance(data, dict) or "train" not in data:
        raise InputError(f"{source}: data.train: missing")
    for key in ("rig", "out"):
        if not isinstance(values.get(key), str):
            raise InputError(f"{source}: {key}: missing (a path)")
    unknown = set(values) - {f.name for f in dataclasses.fields(TrainConfig)}
    if unknown:
        raise InputError(f"{source}: unknown keys {', '.join(sorted(unknown))}")
    sections = _sections(values, source)
    config = TrainConfig(
        **{**values, "rig": where(values["rig"]), "out": where(values["out"]),
           "crop": tuple(int(v) for v in values.get("crop", DEFAULT_CROP))},
        train=_split("train", data["train"], where, source),
        val=_split("val", data["val"], where, source) if data.get("val") else None,
        **sections)
    _check(config, source)
    return config


def _split(name: str, item: Any, where, source: str) -> DataSplit:
    """data.<name>: {root, sequences, max_frames, repeat}, root resolved by `where`."""
    if not isinstance(item, dict) or "root" not in item:
        raise InputError(f"{source}: data.{name}: expected {{root: FOLDER, sequences: [...]}}")
    unknown = set(item) - SPLIT_KEYS
    if unknown:
        raise InputError(f"{source}: data.{name}: unknown keys {', '.join(sorted(unknown))}")
    sequences = item.get("sequences")
    return DataSplit(where(str(item["root"])), tuple(str(s) for s in sequences) if sequences else None,
                     item.get("max_frames"), int(item.get("repeat", 1)))


def _sections(values: dict[str, Any], source: str) -> dict[str, Any]:
    """Pops the nested settings (loss, augment, schedule, sampling) from `values` as their dataclasses."""
    try:
        augment = values.pop("augment", None) or {}
        return {
            "loss": LossSettings(**(values.pop("loss", None) or {})),
            "augment": Augment(**{k: tuple(v) if isinstance(v, list) else v for k, v in augment.items()}),
            "schedule": Schedule(**(values.pop("schedule", None) or {})),
            "sampling": Sampling(**(values.pop("sampling", None) or {})),
        }
    except (TypeError, ValueError) as error:
        raise InputError(f"{source}: {error}") from None


def _check(config: TrainConfig, source: str) -> None:
    """The checks a field's type does not make: closed sets, counts, the network settings' names."""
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
