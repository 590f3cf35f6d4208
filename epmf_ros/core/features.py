"""The network inputs for one CAC window: the 5-channel (d, x, y, z, r) sparse LiDAR image (Sec. 3.1) and
the camera tensor."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from epmf_ros.core.geometry import CropWindow, ViewGeometry, flat_pixel, row_products, xyz_float64
from epmf_ros.core.model_info import PixelWinner

# ImageNet statistics: the camera stream's input convention (RGB in [0, 1], then standardised).
IMAGE_MEAN = (0.485, 0.456, 0.406)
IMAGE_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class LidarImage:
    """The points shown in a window's LiDAR image: the nearest of each pixel. `values` (M x 5, raw d, x,
    y, z, r) sit at the flat pixels `target`; `pixel` and `winner` give, per kept point of the view, its
    flat pixel and whether it is the one shown there."""

    height: int
    width: int
    target: np.ndarray
    values: np.ndarray
    pixel: np.ndarray
    winner: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        mask = np.zeros(self.height * self.width, dtype=bool)
        mask[self.target] = True
        return mask.reshape(self.height, self.width)

    @property
    def features(self) -> np.ndarray:
        """The raw 5 x h x w image, zero where no point landed."""
        dense = np.zeros((5, self.height * self.width), dtype=np.float32)
        dense[:, self.target] = self.values.T
        return dense.reshape(5, self.height, self.width)


def camera_frame_xyz(points: np.ndarray, index: np.ndarray, T_cam_lidar: np.ndarray) -> np.ndarray:
    """The x, y, z of the points `index` in the camera frame (k x 3 float32, camera-frame features): bit for
    bit the rows of (points[:, :3] @ R.T + t).astype(float32) over the whole cloud."""
    cam = row_products(xyz_float64(points, index), T_cam_lidar[:3, :3].T)
    for c in range(3):  # + t column by column: the same sums, without numpy's loop per 3-value row
        cam[:, c] += T_cam_lidar[c, 3]
    return cam.astype(np.float32)


def lidar_image(points: np.ndarray, view: ViewGeometry, xyz: np.ndarray | None = None,
                depth_from_xyz: bool = False, winner: PixelWinner = "nearest") -> LidarImage:
    """Scatter the view's points into the window, the nearest point (or, `winner="last"`, the last in
    cloud order) winning each pixel.

    `xyz` (one row per point of the view, view.index) replaces the points' own coordinates as the x, y, z
    channels (camera-frame features); the range d is measured from the LiDAR, or with `depth_from_xyz` from
    the origin of `xyz` (the camera).
    """
    pixel = flat_pixel(view.rows, view.cols, view.window.width)
    # The range of every point of the view orders the nearest; the last in cloud order needs the
    # winners' only.
    rng = None
    if winner != "last":
        rng = np.sqrt(squared_norm(_ranged(points, view.index, xyz, depth_from_xyz)))
    order, sorted_pixel = _pixel_order(pixel, rng, winner, view.window.height * view.window.width)
    first = np.empty(len(order), dtype=bool)
    first[:1] = True
    np.not_equal(sorted_pixel[1:], sorted_pixel[:-1], out=first[1:])
    shown = np.flatnonzero(first)
    won = order.take(shown)
    is_winner = np.zeros(len(pixel), dtype=bool)
    is_winner[won] = True
    # The shown points' rows only: range (row by row, the same sums as over the whole view), x, y, z, r.
    pts = points.take(view.index.take(won), axis=0)
    values = np.empty((len(won), 5), dtype=np.float32)
    for c in range(3):  # column by column: numpy copies and gathers 3-value rows with a loop per row
        values[:, 1 + c] = pts[:, c] if xyz is None else xyz[:, c][won]
    values[:, 4] = pts[:, 3]
    if rng is None:
        ranged = values[:, 1:4] if xyz is None or depth_from_xyz else pts[:, :3]
        values[:, 0] = np.sqrt(squared_norm(ranged))
    else:
        values[:, 0] = rng[won]
    return LidarImage(
        view.window.height,
        view.window.width,
        sorted_pixel.take(shown),
        values,
        pixel,
        is_winner,
    )


def _ranged(
    points: np.ndarray, index: np.ndarray, xyz: np.ndarray | None, depth_from_xyz: bool
) -> np.ndarray:
    """The x, y, z the range of the points `index` is measured on: `xyz` (theirs) with depth_from_xyz, else
    the points' own."""
    return xyz if xyz is not None and depth_from_xyz else points.take(index, axis=0)[:, :3]


def squared_norm(xyz: np.ndarray) -> np.ndarray:
    """x * x + y * y + z * z per row of a k x 3 float32 array, summed left to right in float32: bit for bit
    np.einsum("ij,ij->i", xyz, xyz) (the same sums in the same order; 12 million rows compared), 4x faster
    than einsum's loop per 3-value row."""
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    out = x * x
    out += y * y
    out += z * z
    return out


def _pixel_order(pixel: np.ndarray, rng: np.ndarray, winner: PixelWinner, pixels: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The view's points ordered by pixel, the winner of each pixel first, and their pixels in that order.
    "last": the last point in cloud order first (the authors' plain scatter: the last write of a pixel
    stays); "nearest": by range in mm steps, then cloud order.

    Each point's sort key is made unique by the point's position in it, so a plain sort of the keys (numpy's
    SIMD sort, not its stable merge sort of indices) gives the order; where the keys would not fit 63 bits,
    the stable argsort of the pixel or pixel-and-range key does."""
    n = len(pixel)
    last = winner == "last"
    if last:
        key, shift = pixel.astype(np.int64, copy=False), 0
        pixel = pixel[::-1]  # view.index ascends: reversed, the last point of each pixel comes first
    else:
        key, shift = pixel * (1 << 24) + np.minimum(rng * 1000, (1 << 24) - 1).astype(np.int64), 24
    bits = max(n - 1, 0).bit_length()
    if (pixels << shift) << bits < 1 << 63:
        keys = np.sort((key[::-1] if last else key) << bits | np.arange(n))
        order, sorted_pixel = keys & ((1 << bits) - 1), keys >> (bits + shift)
    else:
        order = np.argsort(pixel if last else key, kind="stable")
        sorted_pixel = pixel.take(order)
    return ((n - 1) - order if last else order), sorted_pixel


def standardized(values: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """M x 5 raw (d, x, y, z, r) values standardised by the model's LiDAR statistics, float32."""
    return (values - np.asarray(mean, dtype=np.float32)) / np.asarray(std, dtype=np.float32)


def image_region(shape: tuple[int, ...], window: CropWindow, content: CropWindow | None = None
                 ) -> tuple[tuple[slice, slice], tuple[slice, slice]] | None:
    """The part of the window inside an image of `shape` (and inside `content`, when given): (image
    slices, window slices), or None."""
    H, W = shape[:2]
    r0, r1 = max(window.row, 0), min(window.row + window.height, H)
    c0, c1 = max(window.col, 0), min(window.col + window.width, W)
    if content is not None:
        r0, r1 = max(r0, content.row), min(r1, content.row + content.height)
        c0, c1 = max(c0, content.col), min(c1, content.col + content.width)
    if r1 <= r0 or c1 <= c0:
        return None
    src = (slice(r0, r1), slice(c0, c1))
    dst = (slice(r0 - window.row, r1 - window.row), slice(c0 - window.col, c1 - window.col))
    return src, dst


def crop_image(image: np.ndarray | None, window: CropWindow) -> tuple[np.ndarray, np.ndarray]:
    """The window's pixels of an H x W x 3 image and a mask of those that lie inside it (the rest blank)."""
    out = np.zeros((window.height, window.width, 3), dtype=np.uint8)
    inside = np.zeros((window.height, window.width), dtype=bool)
    region = None if image is None else image_region(image.shape, window)
    if region is not None:
        src, dst = region
        out[dst] = image[src]
        inside[dst] = True
    return out, inside


def camera_tensor(
    image: np.ndarray | None,
    window: CropWindow,
    mean: tuple[float, ...] = IMAGE_MEAN,
    std: tuple[float, ...] = IMAGE_STD,
    content: CropWindow | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """The 3 x h x w standardised RGB tensor of the window; outside the image (and outside `content`,
    the part of the window that shows it, when given), and for a silent camera (`image` None), 0: the
    dataset mean colour, i.e. a blank image (black under unit scaling, mean 0 and std 1). `out`: a
    3 x h x w float32 array of any content to write every pixel of (epmf_ros.core.canvases)."""
    region = None if image is None else image_region(image.shape, window, content)
    reused = out is not None
    if not reused:
        out = np.zeros((3, window.height, window.width), dtype=np.float32)
    elif region is None:
        out.fill(0.0)
    if region is not None:
        src, dst = region
        if reused:
            _zero_outside(out, dst)
        pixels = image[src]
        for c in range(3):
            channel = out[c][dst]
            np.multiply(pixels[:, :, c], np.float32(1.0 / (255.0 * std[c])), out=channel, casting="unsafe")
            if mean[c]:  # unit scaling (the authors' models) has mean 0: no second pass over the canvas
                channel -= np.float32(mean[c] / std[c])
    return out


def _zero_outside(out: np.ndarray, inside: tuple[slice, slice]) -> None:
    """Zero the rows above and below and the columns beside the `inside` block of a C x h x w array."""
    rows, cols = inside
    out[:, : rows.start] = 0.0
    out[:, rows.stop:] = 0.0
    out[:, rows, : cols.start] = 0.0
    out[:, rows, cols.stop:] = 0.0
