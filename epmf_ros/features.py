"""The network inputs for one CAC window: the 5-channel (d, x, y, z, r) sparse LiDAR image (Sec. 3.1) and
the camera tensor."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from epmf_ros.geometry import CropWindow, ViewGeometry

# ImageNet statistics: the camera stream's input convention (RGB in [0, 1], then standardised).
IMAGE_MEAN = (0.485, 0.456, 0.406)
IMAGE_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class LidarImage:
    """Raw features (5 x h x w, zero where no point landed), the validity mask, and per kept point its flat
    pixel index and whether it is the nearest point of that pixel (the one the features show)."""

    features: np.ndarray
    mask: np.ndarray
    pixel: np.ndarray
    winner: np.ndarray


def lidar_image(points: np.ndarray, view: ViewGeometry, xyz: np.ndarray | None = None) -> LidarImage:
    """Scatter the view's points into the window, the nearest point winning each pixel.

    `xyz` replaces the points' own coordinates as the x, y, z channels (camera-frame features); the
    range d is always measured from the LiDAR.
    """
    h, w = view.window.height, view.window.width
    pts = points[view.index]
    coords = pts[:, :3] if xyz is None else xyz[view.index]
    rng = np.sqrt(np.einsum("ij,ij->i", pts[:, :3], pts[:, :3], dtype=np.float64))
    pixel = view.rows * w + view.cols
    # Sort by pixel, then by range: the first point of each run of equal pixels is the nearest.
    order = np.lexsort((rng, pixel))
    sorted_pixel = pixel[order]
    first = np.empty(len(order), dtype=bool)
    first[:1] = True
    np.not_equal(sorted_pixel[1:], sorted_pixel[:-1], out=first[1:])
    won = order[first]
    winner = np.zeros(len(pixel), dtype=bool)
    winner[won] = True

    features = np.zeros((5, h * w), dtype=np.float32)
    target = pixel[won]
    features[0, target] = rng[won]
    features[1:4, target] = coords[won].T
    features[4, target] = pts[won, 3]
    mask = np.zeros(h * w, dtype=bool)
    mask[target] = True
    return LidarImage(features.reshape(5, h, w), mask.reshape(h, w), pixel, winner)


def normalize_lidar(image: LidarImage, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """Standardise the features per channel; empty pixels stay exactly 0 (Sec. 3.1 zero-initialises them)."""
    mean = np.asarray(mean, dtype=np.float32).reshape(5, 1, 1)
    std = np.asarray(std, dtype=np.float32).reshape(5, 1, 1)
    return ((image.features - mean) / std * image.mask).astype(np.float32)


def crop_image(image: np.ndarray | None, window: CropWindow) -> tuple[np.ndarray, np.ndarray]:
    """The window's pixels of an H x W x 3 image and a mask of those that lie inside it (the rest blank)."""
    out = np.zeros((window.height, window.width, 3), dtype=np.uint8)
    inside = np.zeros((window.height, window.width), dtype=bool)
    if image is None:
        return out, inside
    H, W = image.shape[:2]
    r0, r1 = max(window.row, 0), min(window.row + window.height, H)
    c0, c1 = max(window.col, 0), min(window.col + window.width, W)
    if r1 > r0 and c1 > c0:
        dst = (slice(r0 - window.row, r1 - window.row), slice(c0 - window.col, c1 - window.col))
        out[dst] = image[r0:r1, c0:c1]
        inside[dst] = True
    return out, inside


def camera_tensor(
    image: np.ndarray | None,
    window: CropWindow,
    mean: tuple[float, ...] = IMAGE_MEAN,
    std: tuple[float, ...] = IMAGE_STD,
) -> np.ndarray:
    """The 3 x h x w standardised RGB tensor of the window; outside the image, and for a silent camera
    (`image` None), 0: the dataset mean colour, i.e. a blank image."""
    pixels, inside = crop_image(image, window)
    scale = (1.0 / (255.0 * np.asarray(std, dtype=np.float32))).reshape(1, 1, 3)
    offset = (np.asarray(mean, dtype=np.float32) / np.asarray(std, dtype=np.float32)).reshape(1, 1, 3)
    tensor = pixels.astype(np.float32) * scale - offset
    tensor *= inside[:, :, None]
    return np.ascontiguousarray(tensor.transpose(2, 0, 1))
