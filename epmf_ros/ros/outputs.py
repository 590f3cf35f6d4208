"""What the node publishes per frame, as messages: the labelled cloud (whole or class-filtered) and a camera's
overlay image."""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import Image, PointCloud2

from epmf_ros.core.fusion import ModelInputs, Segmentation
from epmf_ros.core.geometry import unflat_pixel
from epmf_ros.ros.frames import AssembledFrame
from epmf_ros.ros.msgs.appended_fields import with_fields
from epmf_ros.ros.msgs.image import make_image
from epmf_ros.ros.msgs.pointcloud import pack_rgb


class Palette:
    """The model's class colours, as RGB (overlays) and float-packed once (one lookup per point)."""

    def __init__(self, colours: list) -> None:
        self.rgb = np.array(colours, dtype=np.uint8)
        self.packed = pack_rgb(self.rgb)

    def index(self, labels: np.ndarray) -> np.ndarray:
        return np.minimum(labels, len(self.rgb) - 1)


LABEL_FIELDS = ("label", "confidence", "rgb")  # appended to the input's fields, in this order


def labelled_cloud(msg: PointCloud2, seg: Segmentation, palette: Palette,
                   rows: np.ndarray | None = None) -> PointCloud2:
    """The input cloud as it came (every field, its order, padding, byte order, width and height, header)
    with label (uint16), confidence (float32) and rgb (float32-packed) appended (msgs/appended_fields.py
    says the layout and the rule for an input field of one of those names). With `rows` (a bool mask),
    only those points, as an unorganised cloud: the class-filtered output."""
    columns = {"label": seg.labels.astype(np.uint16, copy=False),
               "confidence": seg.confidence.astype(np.float32, copy=False),
               "rgb": palette.packed[palette.index(seg.labels)]}
    return with_fields(msg, columns, rows)


def overlay_image(msg: PointCloud2, assembled: AssembledFrame, view: ModelInputs, seg: Segmentation,
                  palette: Palette) -> Image:
    """The camera's image (black when it was silent) with its labelled points drawn, stamped as the cloud."""
    from epmf_ros.core.drawing import draw_points

    camera_view = assembled.frame.views[view.camera]
    intrinsics = camera_view.intrinsics
    canvas = camera_view.image
    if canvas is None:
        canvas = np.zeros((intrinsics.height, intrinsics.width, 3), np.uint8)
    rows, cols = unflat_pixel(view.pixel, view.window.width)
    rows, cols = rows + view.window.row, cols + view.window.col
    colors = palette.rgb[palette.index(seg.labels[view.index])]
    return make_image(draw_points(canvas, rows, cols, colors), msg.header)
