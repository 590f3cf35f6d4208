"""What one view's two input tensors are painted from, and their painting on the CPU. The same ViewCanvas
feeds the engine's own preparation graph instead (epmf_ros.core.prepare_graph), which paints them on the
accelerator from the camera's uint8 image and the view's few thousand points: a six-camera nuScenes frame's
float32 canvases are about 250 MB, its images 26 MB."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from epmf_ros.core.canvases import CameraCanvases
from epmf_ros.core.features import IMAGE_MEAN, IMAGE_STD, camera_tensor, standardized
from epmf_ros.core.geometry import CropWindow


@dataclass(frozen=True)
class Normalization:
    lidar_mean: np.ndarray
    lidar_std: np.ndarray
    image_mean: tuple[float, ...] = IMAGE_MEAN
    image_std: tuple[float, ...] = IMAGE_STD

    @property
    def key(self) -> tuple[tuple[float, ...], ...]:
        """The four statistics as tuples: what a preparation graph is made for."""
        return (tuple(map(float, self.lidar_mean)), tuple(map(float, self.lidar_std)),
                tuple(map(float, self.image_mean)), tuple(map(float, self.image_std)))


@dataclass(frozen=True)
class ViewCanvas:
    window: CropWindow
    content: CropWindow | None  # the part of the window that shows the image; None: all of it
    lidar_target: np.ndarray  # int64 flat pixels (row * width + col) of the window holding a point
    lidar_values: np.ndarray  # M x 5 float32: the raw (d, x, y, z, r) at those pixels
    image: np.ndarray | None  # the camera's own H x W x 3 uint8 image; None: a silent camera (blank)
    # (rows, cols) of the image the window lies in: `image` as the contract resizes it
    image_size: tuple[int, int]
    normalization: Normalization  # the model's statistics, which both tensors are standardised by

    @property
    def resized(self) -> bool:
        return self.image is not None and self.image.shape[:2] != tuple(self.image_size)


def resized_image(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """`image` at (rows, cols) `size` with antialiased bilinear filtering: PIL's, as torchvision's Resize on
    the authors' PIL images."""
    from PIL import Image

    return np.asarray(Image.fromarray(image).resize((size[1], size[0]), Image.Resampling.BILINEAR))


def lidar_tensor(canvas: ViewCanvas, canvases: CameraCanvases | None = None) -> np.ndarray:
    """The 1 x 5 x h x w LiDAR tensor: the values at their pixels, exactly 0 elsewhere (Sec. 3.1
    zero-initialises empty pixels). `canvases`: the camera's reused tensors, else a fresh one."""
    h, w = canvas.window.height, canvas.window.width
    if canvases is None:
        dense = np.zeros((5, h, w), dtype=np.float32)
    else:
        dense = canvases.lidar(5, h, w, canvas.lidar_target)
    norm = canvas.normalization
    dense.reshape(5, -1)[:, canvas.lidar_target] = standardized(canvas.lidar_values, norm.lidar_mean,
                                                                norm.lidar_std).T
    return dense[None]


def rgb_tensor(canvas: ViewCanvas, canvases: CameraCanvases | None = None) -> np.ndarray:
    """The 1 x 3 x h x w standardised camera tensor (features.camera_tensor) of the image resized as the
    contract says, by PIL on this CPU."""
    image = canvas.image
    if canvas.resized:
        image = resized_image(image, canvas.image_size)
    out = None if canvases is None else canvases.rgb(canvas.window.height, canvas.window.width)
    norm = canvas.normalization
    return camera_tensor(image, canvas.window, norm.image_mean, norm.image_std, canvas.content, out)[None]
