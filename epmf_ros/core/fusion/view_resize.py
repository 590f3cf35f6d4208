"""A camera as a model that resizes it sees it, and the way back: the resized view and intrinsics, and the
pixel of the camera's own image that a pixel of the model's window shows."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.frame import CameraView
from epmf_ros.core.geometry import CropWindow, Intrinsics, unflat_pixel
from epmf_ros.core.view_canvas import resized_image

UNSCALED = (1.0, 1.0)


def resize_view(view: CameraView, scale: tuple[float, float]) -> CameraView:
    """The view as a model that resizes this camera sees it: the image resized to (int(rows * H),
    int(cols * W)) with antialiased bilinear filtering (PIL's, as torchvision's Resize on the authors'
    PIL images), and K and P scaled by the same factors, so points project into the resized image."""
    if tuple(scale) == UNSCALED:
        return view
    resized = resized_intrinsics(view.intrinsics, scale, view.name)
    image = None if view.image is None else resized_image(view.image, (resized.height, resized.width))
    return replace(view, image=image, intrinsics=resized)


def resized_intrinsics(intrinsics: Intrinsics, scale: tuple[float, float], camera: str) -> Intrinsics:
    """The camera as resize_view's image shows it: (int(rows * H), int(cols * W)), K and P scaled alike."""
    rows, cols = scale
    height, width = int(rows * intrinsics.height), int(cols * intrinsics.width)
    if height < 1 or width < 1:
        raise InputError(f"camera {camera}: resizing {intrinsics.width} x {intrinsics.height} by {scale} "
                         "leaves no pixel")
    to_resized = np.diag([cols, rows, 1.0])
    return Intrinsics(width=width, height=height, K=to_resized @ intrinsics.K, P=to_resized @ intrinsics.P,
                      R=intrinsics.R, D=intrinsics.D, distortion_model=intrinsics.distortion_model)


def image_pixels(window: CropWindow, pixel: np.ndarray, resize: tuple[float, float], width: int, height: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Row and column (int32) in the camera's own image (width x height) of flat pixels of the model's
    window; -1 where a pixel lies outside the image. For a model that resizes the image, the resized
    pixel's centre scaled back (exact to one resized pixel)."""
    rows, cols = unflat_pixel(pixel, window.width)
    rows = rows + window.row
    cols = cols + window.col
    if resize != UNSCALED:
        rows = np.floor((rows + 0.5) / resize[0])
        cols = np.floor((cols + 0.5) / resize[1])
    rows, cols = rows.astype(np.int32), cols.astype(np.int32)
    outside = (rows < 0) | (rows >= height) | (cols < 0) | (cols >= width)
    rows[outside] = -1
    cols[outside] = -1
    return rows, cols
