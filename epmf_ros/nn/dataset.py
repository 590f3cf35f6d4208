"""Training and validation samples from SemanticKITTI-layout folders, built by the node's own code.

Every sample is one camera view of one frame. Its inputs come from epmf_ros.core.fusion.prepare_view with the
policy, normalisation and feature frame a FusionPipeline derives for the model (one implementation: what
the network learns on is what the node feeds it). The label image holds, per pixel, the training id of the
point the LiDAR image shows there (the nearest, Eq. 18's Y). The augmentations of Sec. 4.2 then act on the
dense tensors: colour jitter on the image only; flip, scale, rotation and crop as one resampling shared by
both modalities and the labels, nearest-neighbour for the sparse LiDAR image and the labels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from epmf_ros.base.errors import InputError
from epmf_ros.core.features import IMAGE_MEAN, IMAGE_STD
from epmf_ros.core.fusion import FusionPipeline, ModelInputs, validate_points
from epmf_ros.core.labels import CLASS_COLORS, learning_lut
from epmf_ros.core.model_info import FeatureFrame, ModelInfo
from epmf_ros.core.rig import Rig
from epmf_ros.datasets.semantickitti import (
    Sequence,
    image_path,
    load_frame,
    load_labels,
    open_sequence,
    sequence_dirs,
)


@dataclass(frozen=True)
class Augment:
    """Sec. 4.2's augmentations; `Augment.none()` for validation."""

    flip: bool = True  # random horizontal flip, p = 0.5
    scale: tuple[float, float] = (1.0, 1.2)
    jitter: tuple[float, float, float] = (0.4, 0.4, 0.4)  # brightness, contrast, saturation
    rotation: float = 15.0  # degrees, uniform in [-rotation, rotation]

    @classmethod
    def none(cls) -> Augment:
        return cls(flip=False, scale=(1.0, 1.0), jitter=(0.0, 0.0, 0.0), rotation=0.0)


def model_info_for(rig: Rig, kind: str, preset: str = "custom", net_config: dict | None = None) -> ModelInfo:
    """The metadata a model trained on this rig carries: its normalisation and feature frame."""
    return ModelInfo(
        kind=kind, classes=tuple(rig.classes), palette=tuple(CLASS_COLORS[: len(rig.classes)]),
        lidar_mean=tuple(float(v) for v in rig.lidar_mean), lidar_std=tuple(float(v) for v in rig.lidar_std),
        image_mean=IMAGE_MEAN, image_std=IMAGE_STD, fixed_size=None, stride=32, preset=preset,
        feature_frame=FeatureFrame(rig.feature_frame), net_config=net_config or {},
    )


def input_pipeline(rig: Rig, info: ModelInfo) -> FusionPipeline:
    """A FusionPipeline without an engine: only its input side (policy, normalisation) is used."""
    return FusionPipeline(rig, SimpleNamespace(info=info))


def label_image(inputs: ModelInputs, labels: np.ndarray) -> np.ndarray:
    """h x w training ids: each pixel the label of the point shown there, 0 where no point landed."""
    image = np.zeros(inputs.window.height * inputs.window.width, dtype=np.int64)
    image[inputs.pixel[inputs.winner]] = labels[inputs.index[inputs.winner]]
    return image.reshape(inputs.window.height, inputs.window.width)


class FolderDataset(Dataset):
    """One item per (frame, camera) of the given sequences that has an image and a labels file.

    Train items (`crop` set) are augmented and cropped to `crop` (h, w), so they batch. Validation items
    (`crop` None, no augmentation) keep the node's CAC window and add each view point's flat pixel and label
    (`point_pixel`, `point_label`), so metrics can be taken per point as the evaluator does.
    Augmentation is drawn from (seed, epoch, index): reproducible across workers and resumed runs. An index
    past the end is item index % len (a split repeated within an epoch), with its own augmentation.
    """

    def __init__(self, root: str, sequences: list[str] | None, rig: Rig, info: ModelInfo,
                 crop: tuple[int, int] | None = None, augment: Augment | None = None, seed: int = 0,
                 max_frames: int | None = None) -> None:
        self.rig = rig
        self.pipeline = input_pipeline(rig, info)
        self.crop = tuple(crop) if crop is not None else None
        self.augment = augment or Augment.none()
        self.seed = seed
        self.epoch = 0
        self.lut = learning_lut()
        self.sequences: list[Sequence] = [open_sequence(d) for d in sequence_dirs(root, sequences)]
        self.items: list[tuple[int, str, str]] = []
        for s, sequence in enumerate(self.sequences):
            ids = sequence.frame_ids[:max_frames] if max_frames else sequence.frame_ids
            for frame_id in ids:
                if not (sequence.path / "labels" / f"{frame_id}.label").is_file():
                    continue
                self.items += [(s, frame_id, cam) for cam in rig.camera_names
                               if image_path(sequence, cam, frame_id) is not None]
        if not self.items:
            raise InputError(f"{root}: no labelled frame with an image of camera(s) "
                             f"{', '.join(rig.camera_names)} in sequences {[q.name for q in self.sequences]}")
        if self.crop is not None and (self.crop[0] % info.stride or self.crop[1] % info.stride):
            raise InputError(f"crop {list(self.crop)} is not a multiple of the network stride {info.stride}")

    def __len__(self) -> int:
        return len(self.items)

    def __iter__(self):
        # Indexing wraps (repeated splits), so the default iteration protocol would never end.
        return (self[i] for i in range(len(self)))

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def prepare(self, index: int) -> tuple[ModelInputs, np.ndarray]:
        """The node's inputs for item `index` and the training id of every point of the frame."""
        s, frame_id, camera = self.items[index % len(self.items)]
        sequence = self.sequences[s]
        frame = load_frame(sequence, frame_id, self.rig, cameras=(camera,))
        labels = self.lut[load_labels(sequence, frame_id, len(frame.points)) & 0xFFFF].astype(np.int64)
        p = self.pipeline
        inputs = p.prepare_view(validate_points(frame.points), frame.views[camera])
        return inputs, labels

    def class_counts(self) -> np.ndarray:
        """Labelled points per training class over the items' whole clouds (for the focal loss's alpha)."""
        counts = np.zeros(len(self.rig.classes), dtype=np.int64)
        for s, frame_id in dict.fromkeys((s, f) for s, f, _ in self.items):
            ids = self.lut[load_labels(self.sequences[s], frame_id) & 0xFFFF]
            counts += np.bincount(ids, minlength=len(counts))[: len(counts)]
        return counts

    def view_class_counts(self) -> np.ndarray:
        """(items, classes) labelled points per training class in each item's view (its CAC window), what
        class-aware sampling weighs the items by."""
        counts = np.zeros((len(self.items), len(self.rig.classes)), dtype=np.int64)
        for index in range(len(self.items)):
            inputs, labels = self.prepare(index)
            counts[index] = np.bincount(labels[inputs.index], minlength=counts.shape[1])[: counts.shape[1]]
        return counts

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        inputs, labels = self.prepare(index)
        lidar = torch.from_numpy(inputs.lidar[0])
        rgb = torch.from_numpy(inputs.rgb[0])
        label = torch.from_numpy(label_image(inputs, labels))
        if self.crop is None:
            return {"lidar": lidar, "rgb": rgb, "label": label,
                    "point_pixel": torch.from_numpy(inputs.pixel.astype(np.int64)),
                    "point_label": torch.from_numpy(labels[inputs.index])}
        rng = np.random.default_rng([self.seed, self.epoch, index])
        if not inputs.blank and any(self.augment.jitter):
            rgb = color_jitter(rgb, self.augment.jitter, rng, self.pipeline.normalization)
        lidar, rgb, label = random_transform(lidar, rgb, label, self.crop, self.augment, rng, self.lateral)
        return {"lidar": lidar, "rgb": rgb, "label": label}

    @property
    def lateral(self) -> tuple[int, float]:
        """The LiDAR image's lateral coordinate (camera x or LiDAR y) and 2 mean / std, so a mirrored
        normalised value is -v - 2 mean / std."""
        channel = 1 if self.pipeline.camera_frame_features else 2
        norm = self.pipeline.normalization
        return channel, float(2 * norm.lidar_mean[channel] / norm.lidar_std[channel])


def color_jitter(rgb: torch.Tensor, strength: tuple[float, float, float], rng: np.random.Generator,
                 normalization) -> torch.Tensor:
    """Brightness, contrast and saturation factors uniform in [1 - s, 1 + s] (torchvision's ColorJitter),
    in [0, 1] RGB; pixels outside the image (exactly 0, the blank mean colour) stay blank."""
    mean = torch.tensor(normalization.image_mean, dtype=rgb.dtype).view(3, 1, 1)
    std = torch.tensor(normalization.image_std, dtype=rgb.dtype).view(3, 1, 1)
    inside = rgb.ne(0).any(0, keepdim=True)
    x = rgb * std + mean
    brightness, contrast, saturation = (rng.uniform(max(0.0, 1 - s), 1 + s) for s in strength)
    gray_weights = torch.tensor((0.299, 0.587, 0.114), dtype=rgb.dtype).view(3, 1, 1)
    x = (x * brightness).clamp(0, 1)
    gray_mean = (x * gray_weights).sum(0)[inside[0]].mean() if inside.any() else x.new_zeros(())
    x = ((x - gray_mean) * contrast + gray_mean).clamp(0, 1)
    gray = (x * gray_weights).sum(0, keepdim=True)
    x = ((x - gray) * saturation + gray).clamp(0, 1)
    return (x - mean) / std * inside


def random_transform(lidar: torch.Tensor, rgb: torch.Tensor, label: torch.Tensor, crop: tuple[int, int],
                     augment: Augment, rng: np.random.Generator, lateral: tuple[int, float] | None = None,
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Flip, scale about the centre, rotate about the centre, then a random `crop` of the scaled window (or
    the centred window padded with blanks where the crop is larger); one sampling grid for all three.

    A flip mirrors the scene, so the lateral coordinate `lateral = (channel, 2 mean / std)` changes sign
    too: otherwise a flipped car on the left would carry the coordinates of one on the right."""
    h, w = label.shape
    out_h, out_w = crop
    flip = augment.flip and rng.random() < 0.5
    scale = rng.uniform(*augment.scale)
    angle = math.radians(rng.uniform(-augment.rotation, augment.rotation)) if augment.rotation else 0.0
    offset = []
    for size, out in ((w, out_w), (h, out_h)):
        room = scale * size - out
        offset.append(rng.uniform(0.0, room) if room > 0 else room / 2)
    grid = sampling_grid(h, w, out_h, out_w, scale, angle, flip, offset[0], offset[1])
    sparse = torch.cat((lidar, label[None].to(lidar.dtype)), 0)[None]
    sparse = F.grid_sample(sparse, grid, mode="nearest", padding_mode="zeros", align_corners=False)[0]
    rgb = F.grid_sample(rgb[None], grid, mode="bilinear", padding_mode="zeros", align_corners=False)[0]
    lidar = sparse[:-1].contiguous()
    if flip and lateral is not None:
        channel, offset_2 = lateral
        lidar[channel] = torch.where(lidar.ne(0).any(0), -lidar[channel] - offset_2, 0.0)
    return lidar, rgb, sparse[-1].round().long()


def sampling_grid(h: int, w: int, out_h: int, out_w: int, scale: float, angle: float, flip: bool,
                  offset_x: float, offset_y: float) -> torch.Tensor:
    """(1, out_h, out_w, 2) grid_sample coordinates: output pixel centre p maps to the source point
    c + R(-angle) (p + offset - scale c) / scale, mirrored in x when flipping; c is the source centre."""
    ys = torch.arange(out_h, dtype=torch.float32) + 0.5 + offset_y
    xs = torch.arange(out_w, dtype=torch.float32) + 0.5 + offset_x
    y, x = torch.meshgrid((ys - scale * h / 2) / scale, (xs - scale * w / 2) / scale, indexing="ij")
    cos, sin = math.cos(angle), math.sin(angle)
    src_x = cos * x + sin * y + w / 2
    src_y = -sin * x + cos * y + h / 2
    if flip:
        src_x = w - src_x
    return torch.stack((2 * src_x / w - 1, 2 * src_y / h - 1), dim=-1)[None]


def collate(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor | list[torch.Tensor]]:
    """Stack the image tensors; per-point entries (different lengths) stay lists."""
    out: dict[str, torch.Tensor | list[torch.Tensor]] = {}
    for key in items[0]:
        values = [item[key] for item in items]
        out[key] = values if key.startswith("point_") else torch.stack(values)
    return out
