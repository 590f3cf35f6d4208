"""What `epmf segment` writes and of which frames: a frame and its file name (NamedFrame), the frames of a
dataset or of a bag (whole, or a chunk [start, stop) for a Ray worker), and FrameWriter, which writes each
frame's files whole or not at all. The serial command (epmf_ros.evaluation.segment) and its Ray workers
(epmf_ros.evaluation.ray_jobs) share them."""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

    from epmf_ros.core.frame import Frame
    from epmf_ros.core.fusion import Segmentation
    from epmf_ros.core.model_info import ModelInfo
    from epmf_ros.core.rig import Rig
    from epmf_ros.evaluation.prediction_files import PointPredictions
    from epmf_ros.evaluation.settings import Settings
    from epmf_ros.evaluation.sources import Task


@dataclass(frozen=True)
class NamedFrame:
    """A frame and where its files go: OUT/<name>.<ext>."""

    frame: Frame
    name: str


def named_dataset_frames(task: Task, rig: Rig, settings: Settings) -> Iterator[NamedFrame]:
    """Frames [start, stop) of a dataset, named by sequence and frame id, or by scene and sample token."""
    from epmf_ros.datasets import nuscenes
    from epmf_ros.evaluation.sources import dataset_items

    kitti = not nuscenes.is_dataroot(task.path)
    for item in dataset_items(task, rig, settings):
        name = f"sequences/{item.source}/predictions/{item.name}" if kitti else f"{item.source}/{item.name}"
        yield NamedFrame(item.frame, name)


def named_bag_frames(bag: str, rig: Rig, start: int = 0, stop: int | None = None) -> Iterator[NamedFrame]:
    """Frames [start, stop) of a bag, named <bag>/<NNNNNN>_<stamp ns>, read from its start (the sync must see
    what came before); a frame skipped as undecodable is named by the chunk it falls in only."""
    from epmf_ros.evaluation.sources import warn
    from epmf_ros.ros.bags import read_frames

    stem = Path(bag).name
    position = 0

    def on_skip(line: str) -> None:
        if position >= start:
            warn(line)

    for k, item in enumerate(read_frames([bag], rig, on_skip=on_skip)):
        if k >= start:
            yield NamedFrame(item.frame, f"{stem}/{k:06d}_{item.frame.stamp_ns}")
        position = k + 1
        if stop is not None and position >= stop:
            return


class FrameWriter:
    """Writes each frame's files (whole or not at all: a Ctrl-C leaves no half-written file) and warns, at the
    first frame, of cameras the model keeps no point of."""

    def __init__(self, out: Path, fmt: str, overlay: bool, rig: Rig, info: ModelInfo, lut: np.ndarray | None):
        self.out, self.format, self.overlay, self.rig, self.info, self.lut = out, fmt, overlay, rig, info, lut
        self.frames = self.points = self.labelled = 0

    def write(self, named: NamedFrame, segmentation: Segmentation) -> None:
        from epmf_ros.base.image_files import write_image
        from epmf_ros.core.plausibility import empty_views_warning, extrinsic_warning
        from epmf_ros.evaluation import prediction_files as files
        from epmf_ros.evaluation.label_overlay import label_overlay
        from epmf_ros.evaluation.sources import warn

        frame = named.frame
        if self.frames == 0:
            for view in frame.views.values():
                if warning := extrinsic_warning(frame.points, view, self.rig.min_depth):
                    warn(f"epmf segment: warning: {warning}")
            in_view = {view.camera: len(view.index) for view in segmentation.views}
            if warning := empty_views_warning(in_view, len(frame.points)):
                warn(f"epmf segment: warning: {warning}")
        predictions = files.from_segmentation(segmentation)
        path = self.out / f"{named.name}.{self.format}"
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f".partial-{path.name}")  # same suffix: np.savez adds .npz to any other
        try:
            self._write(partial, frame, predictions)
            os.replace(partial, path)
        except BaseException:  # a full disk or a Ctrl-C mid-file: no half-written file left behind
            partial.unlink(missing_ok=True)
            raise
        if self.overlay:
            for k, name in enumerate(self.rig.camera_names):
                if name in frame.views:
                    picture = label_overlay(frame.points, frame.views[name], k, predictions, self.info.classes,
                                            self.info.palette)
                    write_image(path.with_name(f"{path.name.rsplit('.', 1)[0]}_{name}.png"), picture)
        self.frames += 1
        self.points += len(predictions.label)
        self.labelled += int((predictions.label >= 0).sum())

    def _write(self, path: Path, frame: Frame, predictions: PointPredictions) -> None:
        from epmf_ros.evaluation import prediction_files as files

        if self.format == "npz":
            files.write_npz(path, predictions)
        elif self.format == "label":
            files.write_label(path, predictions, self.lut)
        elif self.format == "pcd":
            files.write_pcd(path, frame.points, predictions, self.info.palette)
        else:
            files.write_ply(path, frame.points, predictions, self.info.palette)
