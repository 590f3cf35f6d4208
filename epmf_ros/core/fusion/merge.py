"""The multi-camera merge (Sec. 3.5): each view's labels to one label per point, the most confident view
winning where views overlap; and the Segmentation it makes, which can also say where each point's
winning pixel lies in its camera's own image."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from epmf_ros.core.fusion.inference import ViewLabels
from epmf_ros.core.fusion.view_inputs import ModelInputs
from epmf_ros.core.fusion.view_resize import image_pixels


def merge_views(n_points: int, views: Sequence[ViewLabels]) -> tuple[np.ndarray, np.ndarray]:
    """Each view's labels to one label per point: where views overlap, the most confident wins (Sec. 3.5);
    points outside every view keep label 0 and confidence 0."""
    labels, confidence, _ = merge_views_with_source(n_points, views)
    return labels, confidence


def merge_views_with_source(n_points: int, views: Sequence[ViewLabels]
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """merge_views, and per point the position in `views` of the view that won it (int16, -1: none)."""
    labels = np.zeros(n_points, dtype=np.uint16)
    confidence = np.zeros(n_points, dtype=np.float32)
    source = np.full(n_points, -1, dtype=np.int16)
    for k, (index, view_labels, view_confidence) in enumerate(views):
        better = view_confidence > confidence[index]
        chosen = index[better]
        labels[chosen] = view_labels[better]
        confidence[chosen] = view_confidence[better]
        source[chosen] = k
    return labels, confidence, source


def winning_pixels(views: Sequence[ModelInputs], source: np.ndarray, rig_cameras: Sequence[str]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point, the rig camera whose view won the merge (`source`: position in `views`) and the point's
    row and column in that camera's image; -1 for each where there is none."""
    camera = np.full(len(source), -1, dtype=np.int16)
    row = np.full(len(source), -1, dtype=np.int32)
    col = np.full(len(source), -1, dtype=np.int32)
    for k, inputs in enumerate(views):
        won = source[inputs.index] == k
        points = inputs.index[won]
        height, width = inputs.image_size
        row[points], col[points] = image_pixels(inputs.window, inputs.pixel[won], inputs.resize, width,
                                                height)
        camera[points] = list(rig_cameras).index(inputs.camera)
    return camera, row, col


@dataclass(frozen=True)
class Segmentation:
    """Index-aligned with the input cloud: label 0 and confidence 0 where no camera sees the point."""

    labels: np.ndarray  # N, uint16
    confidence: np.ndarray  # N, float32
    views: tuple[ModelInputs, ...]
    # Which view labelled each point, as the merge decided it: N int16 positions in `views`, -1 where no
    # view labels the point; and the rig's camera names, which `camera` indexes.
    source: np.ndarray | None = None
    rig_cameras: tuple[str, ...] = ()
    # N bool: the points that are measurements (fusion.usable_points, found once for the frame); None
    # where every point is. The others are in no view: label 0, confidence 0.
    usable: np.ndarray | None = None

    @property
    def seen(self) -> np.ndarray:
        """The points some camera labelled (label 0 alone cannot say: 0 is also a class id)."""
        return self.source >= 0

    @cached_property
    def camera(self) -> np.ndarray:
        """N int16: index into the rig's cameras of the view that labelled the point; -1 where none did."""
        return self._pixels[0]

    @cached_property
    def row(self) -> np.ndarray:
        """N int32: the point's row in that camera's own image (not the model's canvas); -1 where none
        labelled it or the pixel lies outside the image (a canvas may reach beyond it)."""
        return self._pixels[1]

    @cached_property
    def col(self) -> np.ndarray:
        """N int32: the column, as `row`."""
        return self._pixels[2]

    @cached_property
    def _pixels(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # Computed on first use: the node publishes labels only and does not pay for this.
        return winning_pixels(self.views, self.source, self.rig_cameras)

    @property
    def degraded(self) -> bool:
        return any(view.blank for view in self.views)
