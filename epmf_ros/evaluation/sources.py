"""Where `epmf eval` reads its frames: rosbag2 files (through epmf_ros.ros.bags, imported only when a bag
is opened, so this module imports no ROS), SemanticKITTI-layout dataset folders and nuScenes dataroots
(epmf_ros.datasets). Each yields Samples, and `make_tasks` cuts the run into Tasks for the workers.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from dataclasses import dataclass, replace
from enum import Enum
from pathlib import Path
from typing import NamedTuple

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.image_files import read_image
from epmf_ros.base.input_files import existing_file
from epmf_ros.core.frame import Frame
from epmf_ros.core.plausibility import check_point_file
from epmf_ros.core.rig import Rig
from epmf_ros.core.topics import ground_truth_topic
from epmf_ros.datasets import nuscenes
from epmf_ros.datasets.semantickitti import (
    frame_stamp_ns,
    load_frame,
    load_labels,
    open_sequence,
    read_times,
    sequence_dirs,
)
from epmf_ros.evaluation.calibration import with_rig_calibration
from epmf_ros.evaluation.settings import Settings


class Source(str, Enum):
    """What a Task reads. str-valued: a Task pickles to the workers and compares as the plain string."""

    BAG = "bag"
    DATASET = "dataset"  # a SemanticKITTI-layout folder or a nuScenes dataroot

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class Sample:
    """One synchronised frame with its ground truth (training ids, index-aligned with the points)."""

    frame: Frame
    gt: np.ndarray
    recorded: np.ndarray | None = None  # training ids a live node published for this cloud
    source: str = ""  # the bag, or the dataset's sequence or scene, the frame came from


@dataclass(frozen=True)
class Task:
    """One worker's share of the run: a whole bag, or frames [start, stop) of a dataset folder or of a bag
    (a bag's frames counted as its scored Samples)."""

    kind: Source
    path: str
    start: int = 0
    stop: int | None = None


def to_training(raw: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Raw ids (SemanticKITTI packs the instance id in the upper 16 bits) through the lookup table."""
    return lut[np.asarray(raw).astype(np.uint32) & 0xFFFF]


def read_point_file(path: Path, columns: int) -> np.ndarray:
    """A flat float32 point file (x, y, z, intensity, ... per point) as N x 4, checked as plausible."""
    if columns < 4:
        raise InputError(f"--point-columns must be at least 4 (x, y, z, intensity), got {columns}")
    existing_file(path, "points file")
    return check_point_file(path, np.fromfile(path, dtype=np.float32), columns)[:, :4]


def read_camera_images(rig: Rig, items: list[str]) -> dict[str, np.ndarray]:
    """--image CAMERA=FILE arguments, each camera a camera of the rig, as RGB images by camera name."""
    images: dict[str, np.ndarray] = {}
    for item in items:
        name, sep, file = item.partition("=")
        if not sep:
            raise InputError(f"--image {item!r}: expected CAMERA=FILE")
        rig.camera(name)
        images[name] = read_image(Path(file), rig.max_image_pixels)
    return images


class NotScored(NamedTuple):
    """A frame the run saw and did not score, and why (report.json and report.md list them)."""

    reason: str
    stamp_ns: int
    source: str  # the bag, sequence or scene


def open_samples(task: Task, settings: Settings, rig: Rig, lut: np.ndarray,
                 skipped: list[NotScored]) -> Iterator[Sample]:
    """The Samples of one task, in stamp (or file) order; frames that cannot be scored go to `skipped`."""
    if task.kind == Source.BAG and (task.start, task.stop) == (0, None):
        return bag_samples(task.path, settings, rig, lut, skipped)
    if task.kind == Source.BAG:
        return bag_chunk(task, settings, rig, lut, skipped)
    return dataset_samples(task, rig, lut, skipped, settings)


def bag_chunk(task: Task, settings: Settings, rig: Rig, lut: np.ndarray,
              skipped: list[NotScored]) -> Iterator[Sample]:
    """Samples [start, stop) of a bag, read from its start (the synchroniser must see what came before).
    Frames not scored count where they fall: before Sample `start` they are the chunk before's, so the
    chunks of a bag count each once, as the whole bag does (`undecodable` at the bag's end: the last chunk)."""
    seen: list[NotScored] = []
    position = 0
    for sample in bag_samples(task.path, settings, rig, lut, seen):
        if position >= task.start:
            skipped.extend(seen)
            yield sample
        seen.clear()
        position += 1
        if task.stop is not None and position >= task.stop:
            return
    if position >= task.start:
        skipped.extend(seen)


def bag_samples(path: str, settings: Settings, rig: Rig, lut: np.ndarray,
                skipped: list[NotScored]) -> Iterator[Sample]:
    """A bag through the node's sync and frame assembly (epmf_ros.ros.bags); ground truth and recorded
    labels are joined to clouds by stamp. Frames without either are skipped, so that every predictor is
    scored on the same frames; a bag where no ground truth meets a cloud is an error."""
    from epmf_ros.ros.bags import ReadStats, read_frames  # rosbags: only when a bag is read

    gt_topic = settings.gt_topic or ground_truth_topic(rig.lidar_topic)
    stats = ReadStats()
    scored = 0
    name = Path(path).name
    for item in read_frames([path], rig, gt_topic, settings.predictions_topic, stats, warn):
        if item.labels is None:
            skipped.append(NotScored("without ground truth", item.frame.stamp_ns, name))
            continue
        if settings.predictions_topic and item.predictions is None:
            skipped.append(NotScored("without recorded prediction", item.frame.stamp_ns, name))
            continue
        scored += 1
        yield Sample(item.frame, to_training(item.labels, lut), item.predictions, Path(path).name)
    skipped += [NotScored("undecodable", stamp, name) for stamp in stats.skipped_stamps]
    if scored == 0 and stats.without_gt:
        raise InputError(f"{path}: ground truth on {gt_topic} matches no cloud on {rig.lidar_topic} "
                         f"({stats.without_gt} clouds, none with a ground-truth cloud of the same stamp)")
    if scored == 0 and settings.predictions_topic and stats.frames:
        raise InputError(f"{path}: predictions on {settings.predictions_topic} match no cloud with ground truth")


def warn(line: str) -> None:
    """A warning of the evaluator: one line on stderr, beside the progress bar."""
    print(line, file=sys.stderr)


def dataset_frames(root: str, settings: Settings | None = None) -> list:
    """Every frame of a dataset: (sequence, position) of a SemanticKITTI-layout folder, sequences in name
    order; or the keyframes of a nuScenes dataroot, scenes in the order given (or by name)."""
    if nuscenes.is_dataroot(root):
        version = settings.version if settings and settings.version else nuscenes.find_version(root)
        dataset = nuscenes.NuScenes(root, version)
        scenes = list(settings.scenes) if settings and settings.scenes else sorted(dataset.scenes)
        return [key for scene in scenes for key in dataset.keyframes(scene)]
    if settings is not None and settings.scenes:
        if not sequence_folder_layout(root):
            raise InputError(f"{root}: neither a nuScenes dataroot (no v1.0-*/sample_data.json) nor a "
                             "SemanticKITTI-layout folder (no sequences/ and no velodyne/)")
        raise InputError(f"{root}: --scene is for nuScenes; this is a SemanticKITTI-layout folder")
    return [(sequence, i) for path in sequence_dirs(root)
            for sequence in [open_sequence(path)] for i in range(len(sequence.frame_ids))]


def sequence_folder_layout(root: str | Path) -> bool:
    """A SemanticKITTI-layout folder: one sequence (velodyne/) or a dataset of them (sequences/)."""
    return (Path(root) / "velodyne").is_dir() or (Path(root) / "sequences").is_dir()


def dataset_length(root: str, settings: Settings | None = None) -> int:
    return len(dataset_frames(root, settings))


class DatasetFrame(NamedTuple):
    """One frame of a dataset as read, ground truth or not (`epmf segment` labels frames without any)."""

    frame: Frame
    raw: np.ndarray | None  # raw label ids, index-aligned with the points; None: the frame has none
    source: str  # the sequence or scene
    name: str  # the frame's file stem (SemanticKITTI) or LiDAR sample_data token (nuScenes)


def dataset_items(task: Task, rig: Rig, settings: Settings | None = None) -> Iterator[DatasetFrame]:
    """Frames [start, stop) of a dataset, in order, with their raw labels where the dataset has them."""
    times: dict[Path, np.ndarray | None] = {}
    for item in dataset_frames(task.path, settings)[task.start:task.stop]:
        if isinstance(item, nuscenes.Keyframe):
            frame = nuscenes.load_frame(item, rig.camera_names, rig.max_image_pixels)
            raw = None if item.labels is None else nuscenes.read_labels(item.labels, len(frame.points))
            yield DatasetFrame(frame, raw, item.scene, item.lidar.token)
            continue
        sequence, position = item
        frame_id = sequence.frame_ids[position]
        frame = load_frame(sequence, frame_id, rig)
        raw = load_labels(sequence, frame_id, len(frame.points))
        if sequence.path not in times:
            times[sequence.path] = read_times(sequence)
        frame = replace(frame, stamp_ns=frame_stamp_ns(times[sequence.path], position))
        if settings is not None and settings.calibration == "rig":
            frame = with_rig_calibration(frame, rig)
        yield DatasetFrame(frame, raw, sequence.name, frame_id)


def dataset_samples(task: Task, rig: Rig, lut: np.ndarray, skipped: list[NotScored],
                    settings: Settings | None = None) -> Iterator[Sample]:
    """Frames [start, stop) of a dataset; frames without ground truth (labels/, lidarseg) are skipped."""
    for item in dataset_items(task, rig, settings):
        if item.raw is None:
            skipped.append(NotScored("without ground truth", item.frame.stamp_ns, item.source))
            continue
        yield Sample(item.frame, to_training(item.raw, lut), source=item.source)


def bag_clouds(path: str, lidar_topic: str) -> int:
    """Clouds recorded on the LiDAR topic (from the bag's index; 0 when the topic is absent)."""
    from epmf_ros.ros.bags import open_bag

    reader = open_bag(Path(path))
    try:
        topic = reader.topics.get(lidar_topic)
        return int(topic.msgcount) if topic is not None else 0
    finally:
        reader.close()


def make_tasks(
    bags: list[str] | None, dataset: str | None, workers: int, max_frames: int | None, lidar_topic: str = "",
    settings: Settings | None = None,
) -> tuple[list[Task], int]:
    """One task per bag, or the dataset's first `max_frames` frames cut into one slice per worker; and the
    number of frames to expect (for the progress bar)."""
    limit = max_frames if max_frames is not None else float("inf")
    if bags:
        total = sum(min(bag_clouds(bag, lidar_topic), limit) for bag in bags)
        return [Task(Source.BAG, str(bag)) for bag in bags], int(total)
    n = dataset_length(dataset, settings)
    if max_frames is not None:
        n = min(n, max_frames)
    bounds = np.linspace(0, n, max(1, min(workers, n)) + 1).round().astype(int)
    return [Task(Source.DATASET, str(dataset), int(a), int(b)) for a, b in zip(bounds, bounds[1:], strict=False)], n
