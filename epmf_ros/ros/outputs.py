"""What the node publishes per frame, as messages: the labelled cloud and a camera's overlay image."""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import Image, PointCloud2

from epmf_ros.core.fusion import ModelInputs, Segmentation
from epmf_ros.core.geometry import unflat_pixel
from epmf_ros.ros.frames import AssembledFrame
from epmf_ros.ros.msgs.image import make_image
from epmf_ros.ros.msgs.pointcloud import build_cloud, make_pointcloud2, pack_rgb


class Palette:
    """The model's class colours, as RGB (overlays) and float-packed once (one lookup per point)."""

    def __init__(self, colours: list) -> None:
        self.rgb = np.array(colours, dtype=np.uint8)
        self.packed = pack_rgb(self.rgb)

    def index(self, labels: np.ndarray) -> np.ndarray:
        return np.minimum(labels, len(self.rgb) - 1)


def labelled_cloud(msg: PointCloud2, assembled: AssembledFrame, seg: Segmentation, palette: Palette) -> PointCloud2:
    """The input cloud's points, in its order and layout (width, height, is_dense) and with its header, with
    label, confidence and rgb."""
    points = assembled.frame.points
    buffer = build_cloud(
        {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "intensity": points[:, 3],
         "label": seg.labels, "confidence": seg.confidence, "rgb": palette.packed[palette.index(seg.labels)]},
        width=assembled.cloud.width, height=assembled.cloud.height,
    )
    return make_pointcloud2(buffer, msg.header, is_dense=assembled.cloud.is_dense)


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
