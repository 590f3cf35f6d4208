"""CropPolicy: a model's input contract as the geometry applies it (which points a view keeps, its window)."""

from __future__ import annotations

from dataclasses import dataclass

from epmf_ros.core.model_info import Canvas, KeepRule, PixelRounding


@dataclass(frozen=True)
class CropPolicy:
    """Which points a view keeps and the window (canvas) it shows them in, as a model's input contract says
    (epmf_ros.core.model_info.InputContract: the meaning of keep, canvas and rounding). The `cac` canvas is a
    multiple of `stride`, or exactly `size` (a fixed-size model), and may reach `extend_above` rows above
    the image when the LiDAR sees higher than the camera; the other canvases are multiples of `stride`."""

    stride: int = 32
    size: tuple[int, int] | None = None  # (height, width)
    extend_above: int = 0
    keep: KeepRule = "image"
    canvas: Canvas = "cac"
    rounding: PixelRounding = "floor"
    half_angle: float | None = None  # degrees, for keep "sector"
    min_lidar_x: float = 0.5  # metres, for keep "kitti"
    # (height, width) every window is placed into (largest_canvas)
    fixed_canvas: tuple[int, int] | None = None
