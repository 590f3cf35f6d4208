"""`epmf segment --overlay`: one camera's image with the points it labelled drawn in their class colours,
and a legend of the classes shown."""

from __future__ import annotations

import numpy as np

from epmf_ros.core.drawing import draw_points
from epmf_ros.core.frame import CameraView
from epmf_ros.evaluation.prediction_files import PointPredictions

LEGEND_ROW = 18  # pixels per legend entry
LEGEND_COLUMN = 170  # pixels per legend column


def label_overlay(points: np.ndarray, view: CameraView, camera: int, predictions: PointPredictions,
                  classes: tuple[str, ...], palette: tuple[tuple[int, int, int], ...]) -> np.ndarray:
    """The image (black where the camera sent none) with the points camera `camera` labelled, far ones
    drawn first, and below it the legend of their classes."""
    intrinsics = view.intrinsics
    image = view.image
    if image is None:
        image = np.zeros((intrinsics.height, intrinsics.width, 3), np.uint8)
    mine = np.flatnonzero((predictions.camera == camera) & (predictions.row >= 0))
    order = mine[np.argsort(-np.linalg.norm(points[mine, :3], axis=1))]
    colors = np.asarray(palette, dtype=np.uint8)[predictions.label[order]]
    drawn = draw_points(image, predictions.row[order], predictions.col[order], colors)
    present = np.unique(predictions.label[mine])
    return np.vstack([drawn, legend([(classes[c], palette[c]) for c in present], drawn.shape[1])])


def legend(entries: list[tuple[str, tuple[int, int, int]]], width: int) -> np.ndarray:
    """A white strip `width` wide with a colour swatch and the name of each entry, in columns."""
    import cv2

    per_column = max(1, width // LEGEND_COLUMN)
    lines = max(1, -(-len(entries) // per_column))
    strip = np.full((lines * LEGEND_ROW + 6, width, 3), 255, np.uint8)
    for k, (name, color) in enumerate(entries):
        top, left = 3 + (k // per_column) * LEGEND_ROW, 4 + (k % per_column) * LEGEND_COLUMN
        cv2.rectangle(strip, (left, top + 2), (left + 12, top + 14), tuple(int(c) for c in color), -1)
        cv2.rectangle(strip, (left, top + 2), (left + 12, top + 14), (0, 0, 0), 1)
        cv2.putText(strip, name, (left + 18, top + 13), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1,
                    cv2.LINE_AA)
    if not entries:
        cv2.putText(strip, "no point labelled in this camera", (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (0, 0, 0), 1, cv2.LINE_AA)
    return strip
