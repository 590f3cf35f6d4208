"""core.geometry: from LiDAR points to a view's pixels and window, in layers without a cycle:

- `intrinsics`: what a CameraInfo says (`Intrinsics`) and its checks;
- `pixels`: the u/v convention, `CropWindow`, the row-major flat pixel (`flat_pixel` / `unflat_pixel`);
- `crop_policy`: `CropPolicy`, a model's input contract as the geometry applies it;
- `float64_rows`: `Scratch`, `xyz_float64`, `row_products` (whole-cloud float64 rows);
- `projection`: the projection models, P . R . T (Eq. 1) and OpenCV's lens distortion (`project_points`,
  `project_front`); OpenCV loads on the first projection, not with this package;
- `keep_rules`: which points in front of a camera a view keeps (`fov_mask`, `keep_points`, `in_sector`);
- `windows`: a view's window under its canvas rule (`crop_window`, `largest_canvas`);
- `cropping`: CAC (`cac`, `crop`, `place_in_canvas`, `ViewGeometry`).

Every public name is importable from here.
"""

from epmf_ros.core.geometry.crop_policy import CropPolicy
from epmf_ros.core.geometry.cropping import ViewGeometry, cac, crop, place_in_canvas
from epmf_ros.core.geometry.float64_rows import Scratch, row_products, xyz_float64
from epmf_ros.core.geometry.intrinsics import D_LENGTHS, DISTORTION_MODELS, OPENCV_D_LENGTHS, Intrinsics
from epmf_ros.core.geometry.keep_rules import (
    SECTOR_FAST_RANGE,
    SECTOR_MARGIN,
    fov_mask,
    in_sector,
    keep_mask,
    keep_points,
)
from epmf_ros.core.geometry.pixels import CropWindow, flat_pixel, unflat_pixel
from epmf_ros.core.geometry.projection import (
    Projection,
    ViewPoints,
    homogeneous,
    lidar_to_pixel_matrix,
    project_front,
    project_points,
)
from epmf_ros.core.geometry.windows import crop_window, largest_canvas

__all__ = [
    "DISTORTION_MODELS",
    "D_LENGTHS",
    "OPENCV_D_LENGTHS",
    "SECTOR_FAST_RANGE",
    "SECTOR_MARGIN",
    "CropPolicy",
    "CropWindow",
    "Intrinsics",
    "Projection",
    "Scratch",
    "ViewGeometry",
    "ViewPoints",
    "cac",
    "crop",
    "crop_window",
    "flat_pixel",
    "fov_mask",
    "homogeneous",
    "in_sector",
    "keep_mask",
    "keep_points",
    "largest_canvas",
    "lidar_to_pixel_matrix",
    "place_in_canvas",
    "project_front",
    "project_points",
    "row_products",
    "unflat_pixel",
    "xyz_float64",
]
