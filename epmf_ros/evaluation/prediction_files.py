"""Per-frame prediction files, index-aligned with the input cloud: what `epmf segment` writes (npz, label,
pcd, ply) and what `epmf eval --save-predictions` writes (npz, with the ground truth beside it). One writer
per format, so the two commands write the same fields."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.fusion import Segmentation
from epmf_ros.core.labels import inverse_learning_lut

FORMATS = ("npz", "label", "pcd", "ply")
# A PCD label is uint32, as PCL reads it; "no camera saw it" is its largest value, the bytes of int32 -1.
UNSEEN_PCD_LABEL = np.iinfo(np.uint32).max
UNSEEN_RGB = (128, 128, 128)  # grey, not class 0's black: a point no camera saw stays visible in a viewer


@dataclass(frozen=True)
class PointPredictions:
    """One frame's result per point, as the files hold it."""

    label: np.ndarray  # int32 training id; -1 where no camera sees the point (class 0 is a class)
    confidence: np.ndarray  # float32; 0 where no camera sees the point
    camera: np.ndarray  # int16 index into the rig's cameras of the view that gave the label; -1
    row: np.ndarray  # int32 pixel of the point in that camera's image (not the model's canvas); -1
    col: np.ndarray

    @property
    def scored(self) -> np.ndarray:
        """The labels as the metrics score them: training ids, 0 (a miss) where no camera sees the point."""
        return np.where(self.label >= 0, self.label, 0).astype(np.uint16)

    def fields(self) -> dict[str, np.ndarray]:
        return {"label": self.label, "confidence": self.confidence, "camera": self.camera, "row": self.row,
                "col": self.col}


def from_segmentation(segmentation: Segmentation) -> PointPredictions:
    """The pipeline's result as PointPredictions: labels where the merge gave one, -1 elsewhere."""
    seen = segmentation.seen
    return PointPredictions(
        label=np.where(seen, segmentation.labels.astype(np.int32), np.int32(-1)),
        confidence=np.where(seen, segmentation.confidence, 0).astype(np.float32),
        camera=segmentation.camera.astype(np.int16),
        row=segmentation.row.astype(np.int32),
        col=segmentation.col.astype(np.int32),
    )


def from_recorded(labels: np.ndarray) -> PointPredictions:
    """Labels a live node recorded: its cloud says neither which camera nor where (0 stays 0: the node's
    output cannot tell a point out of view from class 0)."""
    n = len(labels)
    minus = np.full(n, -1, dtype=np.int32)
    return PointPredictions(np.asarray(labels).astype(np.int32), np.zeros(n, np.float32),
                            np.full(n, -1, dtype=np.int16), minus, minus.copy())


def write_npz(path: Path, predictions: PointPredictions, **extra: np.ndarray) -> Path:
    """label, confidence, camera, row, col (and `extra`, e.g. eval's gt and range_m) in one .npz."""
    np.savez(path, **predictions.fields(), **extra)
    return path


def label_lut(classes: tuple[str, ...]) -> np.ndarray:
    """The inverse learning map for `--format label`, or an InputError for a model of another class set."""
    lut = inverse_learning_lut(classes)
    if lut is None:
        raise InputError("--format label writes SemanticKITTI raw ids, "
                         f"but the model's {len(classes)} classes are "
                         "not SemanticKITTI's (use --format npz, pcd or ply)")
    return lut


def write_label(path: Path, predictions: PointPredictions, lut: np.ndarray) -> Path:
    """A SemanticKITTI .label file: one little-endian uint32 raw id per point (instance 0), 0 where unseen."""
    raw = np.where(predictions.label >= 0, lut[np.clip(predictions.label, 0, len(lut) - 1)], 0)
    raw.astype("<u4").tofile(path)
    return path


def point_colors(predictions: PointPredictions, palette: tuple[tuple[int, int, int], ...]) -> np.ndarray:
    """N x 3 uint8 RGB: the class colour, grey where no camera sees the point."""
    table = np.array([*palette, UNSEEN_RGB], dtype=np.uint8)
    label = predictions.label
    return table[np.where((label >= 0) & (label < len(palette)), label, len(palette))]


def _cloud_fields(points: np.ndarray, predictions: PointPredictions) -> list[tuple[str, np.ndarray]]:
    return [("x", points[:, 0]), ("y", points[:, 1]), ("z", points[:, 2]), ("intensity", points[:, 3]),
            ("label", predictions.label), ("confidence", predictions.confidence)]


def write_pcd(path: Path, points: np.ndarray, predictions: PointPredictions,
              palette: tuple[tuple[int, int, int], ...]) -> Path:
    """A binary PCD v0.7 (PCL, Open3D, CloudCompare, Foxglove): x y z intensity label confidence rgb, with
    rgb packed into a float32 as PCL does. The label is PCL's uint32 (`PointXYZL`), UNSEEN_PCD_LABEL where no
    camera sees the point."""
    rgb = point_colors(predictions, palette).astype(np.uint32)
    packed = ((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]).view(np.float32)
    columns = [*_cloud_fields(points, predictions), ("rgb", packed)]
    record = np.empty(len(points), dtype=[(name, "<u4" if name == "label" else "<f4") for name, _ in columns])
    for name, values in columns:
        record[name] = np.where(values < 0, UNSEEN_PCD_LABEL, values) if name == "label" else values
    header = (
        "# .PCD v0.7 - Point Cloud Data file format (epmf segment)\nVERSION 0.7\n"
        f"FIELDS {' '.join(name for name, _ in columns)}\nSIZE {' '.join('4' for _ in columns)}\n"
        f"TYPE {' '.join('U' if name == 'label' else 'F' for name, _ in columns)}\n"
        f"COUNT {' '.join('1' for _ in columns)}\nWIDTH {len(points)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {len(points)}\nDATA binary\n"
    )
    with open(path, "wb") as handle:
        handle.write(header.encode("ascii"))
        handle.write(record.tobytes())
    return path


def write_ply(path: Path, points: np.ndarray, predictions: PointPredictions,
              palette: tuple[tuple[int, int, int], ...]) -> Path:
    """A binary little-endian PLY: x y z intensity (float), label (int), confidence (float) and red green
    blue (uchar), the colour properties every PLY reader knows."""
    rgb = point_colors(predictions, palette)
    columns = [*_cloud_fields(points, predictions),
               ("red", rgb[:, 0]), ("green", rgb[:, 1]), ("blue", rgb[:, 2])]
    types = {"label": ("<i4", "int"),
             "red": ("u1", "uchar"), "green": ("u1", "uchar"), "blue": ("u1", "uchar")}
    record = np.empty(len(points), dtype=[(name, types.get(name, ("<f4",))[0]) for name, _ in columns])
    for name, values in columns:
        record[name] = values
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment epmf segment\n" f"element vertex {len(points)}\n"
        + "".join(f"property {types.get(name, (None, 'float'))[1]} {name}\n" for name, _ in columns)
        + "end_header\n"
    )
    with open(path, "wb") as handle:
        handle.write(header.encode("ascii"))
        handle.write(record.tobytes())
    return path
