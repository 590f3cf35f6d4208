"""Perspective projection (Eq. 1), lens distortion, field-of-view masks and the CAC crop window.

Pixel coordinates follow OpenCV and CameraInfo: u is the column, v the row, the centre of the top-left
pixel at (0.5, 0.5) being inside pixel (row 0, col 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.model_info import Canvas, KeepRule, PixelRounding

DISTORTION_MODELS = ("plumb_bob", "rational_polynomial", "equidistant", "none", "")
# The D lengths OpenCV's projectPoints takes (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]]); the fisheye
# model takes k1-k4. An empty D means no distortion, for any model.
D_LENGTHS = {"equidistant": (4,)}
OPENCV_D_LENGTHS = (4, 5, 8, 12, 14)


@dataclass(frozen=True)
class Intrinsics:
    """What a CameraInfo says: image size, K, D, distortion model, rectification R and projection P."""

    width: int
    height: int
    K: np.ndarray  # 3 x 3
    P: np.ndarray  # 3 x 4
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    D: np.ndarray = field(default_factory=lambda: np.zeros(0))
    distortion_model: str = "plumb_bob"

    @classmethod
    def from_k(cls, K: np.ndarray, width: int, height: int) -> Intrinsics:
        """A rectified pinhole camera: P = [K | 0], R = I, no distortion."""
        K = np.asarray(K, dtype=np.float64).reshape(3, 3)
        return cls(width=width, height=height, K=K, P=np.hstack([K, np.zeros((3, 1))]))

    def validate(self, where: str) -> None:
        """Raise InputError, naming `where`, unless the image size is positive and K, R, P have their shapes."""
        if self.width <= 0 or self.height <= 0:
            raise InputError(f"{where}: image size {self.width} x {self.height} is not positive")
        if self.P.shape != (3, 4) or self.K.shape != (3, 3) or self.R.shape != (3, 3):
            raise InputError(f"{where}: K must be 3x3, R 3x3 and P 3x4")
        if not (np.all(np.isfinite(self.P)) and np.all(np.isfinite(self.K)) and np.all(np.isfinite(self.R))):
            raise InputError(f"{where}: calibration holds NaN or inf")
        if self.P[0, 0] == 0 or self.P[1, 1] == 0 or self.P[2, 2] == 0:
            raise InputError(f"{where}: projection matrix P has a zero focal length (all-zero CameraInfo?)")
        if self.distortion_model not in DISTORTION_MODELS:
            raise InputError(f"{where}: unknown distortion model {self.distortion_model!r}")
        self._validate_distortion(where)

    def _validate_distortion(self, where: str) -> None:
        """D must be what OpenCV can use for the model: a wrong length would fail (or be misread) at the
        first projection, and a NaN would put every point nowhere."""
        if not np.all(np.isfinite(self.D)):
            raise InputError(f"{where}: D holds NaN or inf")
        lengths = D_LENGTHS.get(self.distortion_model, OPENCV_D_LENGTHS)
        if self.D.size and self.D.size not in lengths:
            model = self.distortion_model or "an empty distortion model"
            allowed = " or ".join(", ".join(map(str, lengths)).rsplit(", ", 1))
            raise InputError(f"{where}: D has {self.D.size} values; {model} takes {allowed}")


@dataclass(frozen=True)
class Projection:
    """Where each point lands in one camera: u (column), v (row), camera depth, and depth > min_depth."""

    u: np.ndarray
    v: np.ndarray
    depth: np.ndarray
    in_front: np.ndarray


@dataclass(frozen=True)
class CropWindow:
    """An explicit window in image pixel coordinates; it may reach outside the image (blank there)."""

    row: int
    col: int
    height: int
    width: int

    def as_dict(self) -> dict[str, int]:
        return {"row": self.row, "col": self.col, "height": self.height, "width": self.width}


# Every H x W image here (the LiDAR image, the network's maps, ModelInputs.pixel) is indexed row-major: the
# flat pixel of (row, col) is row * width + col. Both directions work on numpy arrays and torch tensors.
def flat_pixel(rows, cols, width: int):
    """(row, col) -> flat pixel, row * width + col."""
    return rows * width + cols


def unflat_pixel(flat, width: int):
    """Flat pixel -> (row, col), for pixels >= 0."""
    return flat // width, flat % width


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
    fixed_canvas: tuple[int, int] | None = None  # (height, width) every window is placed into (largest_canvas)


def homogeneous(matrix: np.ndarray) -> np.ndarray:
    """A 3x3 rotation or 3x4 transform expanded to 4x4 (the paper's R with R(4,4) = 1)."""
    out = np.eye(4)
    rows, cols = matrix.shape
    out[:rows, :cols] = matrix
    return out


def lidar_to_pixel_matrix(T_cam_lidar: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """P . R_rect . T_cam_lidar as one 3x4 matrix (Eq. 1)."""
    return intrinsics.P @ homogeneous(intrinsics.R) @ T_cam_lidar


def project_points(
    xyz: np.ndarray,
    T_cam_lidar: np.ndarray,
    intrinsics: Intrinsics,
    rectified: bool = True,
    min_depth: float = 0.1,
) -> Projection:
    """Project LiDAR points (N x 3, or N x C with x, y, z first; LiDAR frame) into one camera image.

    A rectified image uses pixel ~ P . R . T . [x y z 1]^T (Eq. 1). An image that is not rectified is
    projected through K and the lens distortion D, which is what its pixels really show.
    """
    xyz = np.asarray(xyz)
    if rectified or not np.any(intrinsics.D):
        M = lidar_to_pixel_matrix(T_cam_lidar, intrinsics) if rectified else intrinsics.K @ T_cam_lidar[:3]
        # One fused affine transform per point (OpenCV): no copy beyond x, y, z and no BLAS threads.
        # In float64, as the authors compute it: float32's relative error (~1e-7, 1e-4 px) moves a point that
        # lies a hair left of a pixel boundary into the next pixel (three points of the shared nuScenes frame).
        # Only x, y, z are converted: OpenCV's transform of 4-channel float64 was 4x slower than of 3.
        source = np.ascontiguousarray(xyz[:, :3], dtype=np.float64)
        p = cv2.transform(source.reshape(-1, 1, 3), M).reshape(-1, 3)  # Eq. (1)
        depth = p[:, 2]
        in_front = depth > min_depth
        # Divide only where the point is in front: most of a 360-degree sweep is behind any one camera.
        front = np.flatnonzero(in_front)
        u = np.full(len(depth), np.nan)
        v = np.full(len(depth), np.nan)
        inverse = 1.0 / depth[front]
        u[front] = p[front, 0] * inverse
        v[front] = p[front, 1] * inverse
        return Projection(u=u, v=v, depth=depth, in_front=in_front)
    return _project_distorted(xyz, T_cam_lidar, intrinsics, min_depth)


def _project_distorted(
    xyz: np.ndarray, T_cam_lidar: np.ndarray, intrinsics: Intrinsics, min_depth: float
) -> Projection:
    cam = xyz[:, :3] @ T_cam_lidar[:3, :3].T + T_cam_lidar[:3, 3]
    depth = cam[:, 2]
    in_front = depth > min_depth
    u = np.full(len(xyz), np.nan)
    v = np.full(len(xyz), np.nan)
    front = cam[in_front]
    if len(front):
        # Far off-axis rays fold back inside the image under polynomial distortion; beyond the
        # undistorted image border the model is not valid, so such points are not projected.
        x, y = front[:, 0] / front[:, 2], front[:, 1] / front[:, 2]
        K = intrinsics.K
        margin = 0.25
        x_lim = (np.array([-K[0, 2], intrinsics.width - K[0, 2]]) / K[0, 0]) * (1 + margin)
        y_lim = (np.array([-K[1, 2], intrinsics.height - K[1, 2]]) / K[1, 1]) * (1 + margin)
        valid = (x > x_lim[0]) & (x < x_lim[1]) & (y > y_lim[0]) & (y < y_lim[1])
        if intrinsics.distortion_model == "equidistant":
            pts, _ = cv2.fisheye.projectPoints(
                front.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, intrinsics.D[:4].astype(np.float64)
            )
        else:
            pts, _ = cv2.projectPoints(front, np.zeros(3), np.zeros(3), K, intrinsics.D.astype(np.float64))
        pts = pts.reshape(-1, 2)
        idx = np.flatnonzero(in_front)
        u[idx[valid]] = pts[valid, 0]
        v[idx[valid]] = pts[valid, 1]
        in_front = in_front.copy()
        in_front[idx[~valid]] = False
    return Projection(u=u, v=v, depth=depth, in_front=in_front)


def fov_mask(projection: Projection, width: int, height: int, extend_above: int = 0) -> np.ndarray:
    """CAC's alignment: points inside the camera's horizontal field of view, in the image rows, or up to
    `extend_above` rows above them."""
    with np.errstate(invalid="ignore"):
        return (
            projection.in_front
            & (projection.u >= 0)
            & (projection.u < width)
            & (projection.v >= -extend_above)
            & (projection.v < height)
        )


def keep_mask(points: np.ndarray, projection: Projection, T_cam_lidar: np.ndarray, width: int, height: int,
              policy: CropPolicy) -> np.ndarray:
    """The points a view keeps under the policy's keep rule (InputContract.keep)."""
    if policy.keep == "image":
        return fov_mask(projection, width, height, policy.extend_above)
    if policy.keep == "kitti":
        # The authors' SemanticKITTI rule: in front of the LiDAR, then strictly inside the image.
        with np.errstate(invalid="ignore"):
            return (projection.in_front & (points[:, 0] > policy.min_lidar_x) & (projection.u > 0)
                    & (projection.u < width) & (projection.v > 0) & (projection.v < height))
    if policy.keep == "sector":
        # The authors' nuScenes rule: a horizontal sector around the optical axis, above or below the image
        # or beside it alike (the canvas reaches there, black).
        R, t = T_cam_lidar[:3, :3], T_cam_lidar[:3, 3]
        x_cam = points[:, :3] @ R[0] + t[0]
        z_cam = points[:, :3] @ R[2] + t[2]
        angle = np.degrees(np.arctan2(x_cam, z_cam))
        return projection.in_front & (np.abs(angle) <= policy.half_angle)
    raise InputError(f"unknown keep rule {policy.keep!r}")


def _cover(rows: np.ndarray, cols: np.ndarray, width: int, height: int) -> tuple[int, int, int, int]:
    """[r0, r1) x [c0, c1) covered by the points' pixels; the whole image when there is none."""
    if len(rows):
        return int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1
    return 0, height, 0, width


def _ceil_to(n: int, multiple: int) -> int:
    return -(-n // multiple) * multiple


def crop_window(rows: np.ndarray, cols: np.ndarray, width: int, height: int, policy: CropPolicy) -> CropWindow:
    """The view's window under the policy's canvas rule (see CropPolicy); for `cac`, CAC's cropping: the
    rows and columns covered by projected points, padded to a multiple of the stride (or padded or cut to
    the fixed model size). With no point in view, the bottom of the image."""
    s = policy.stride
    if policy.canvas == "image":
        h, w = _ceil_to(height, s), _ceil_to(width, s)
        return CropWindow(row=-((h - height) // 2), col=-((w - width) // 2), height=h, width=w)
    r0, r1, c0, c1 = _cover(rows, cols, width, height)
    if policy.canvas == "points":
        # The authors' nuScenes canvas: rows padded at the bottom only, columns floor(p / 2) on the left.
        h, w = _ceil_to(r1 - r0, s), _ceil_to(c1 - c0, s)
        return CropWindow(row=r0, col=c0 - (w - (c1 - c0)) // 2, height=h, width=w)
    top_limit = -policy.extend_above
    if policy.size is not None:
        h, w = policy.size
    else:
        h, w = _ceil_to(r1 - r0, s), _ceil_to(c1 - c0, s)
    return CropWindow(
        row=_place(r0, r1, h, top_limit, height),
        col=_place(c0, c1, w, 0, width),
        height=h,
        width=w,
    )


def _place(lo: int, hi: int, size: int, limit_lo: int, limit_hi: int) -> int:
    """Start of a window of `size` centred on [lo, hi), shifted to stay inside [limit_lo, limit_hi) where it
    fits (a window larger than the limits overhangs at the high end)."""
    start = lo + ((hi - lo) - size) // 2
    start = min(start, limit_hi - size)
    return max(start, limit_lo)


def largest_canvas(intrinsics: Intrinsics, policy: CropPolicy) -> tuple[int, int]:
    """The largest window the policy's canvas and keep rules can give in this camera, padded to the stride:
    (height, width). For the `points` canvas under the `sector` rule, the sector's columns (|x / z| <= tan of
    the half-angle through P) and as many rows, the same angle vertically: points beyond that (closer than a
    metre or so, steeply above or below the camera) fall outside it."""
    s = policy.stride
    if policy.size is not None:
        return policy.size
    if policy.canvas == "image":
        return _ceil_to(intrinsics.height, s), _ceil_to(intrinsics.width, s)
    if policy.canvas == "points" and policy.keep == "sector":
        reach = np.tan(np.radians(policy.half_angle))
        P = intrinsics.P
        # +2: truncation can put the edge pixels of [c - f t, c + f t] one further out on either side.
        return _ceil_to(int(np.ceil(2 * P[1, 1] * reach)) + 2, s), _ceil_to(int(np.ceil(2 * P[0, 0] * reach)) + 2, s)
    return _ceil_to(intrinsics.height + policy.extend_above, s), _ceil_to(intrinsics.width, s)


def place_in_canvas(geometry: ViewGeometry, size: tuple[int, int]) -> tuple[ViewGeometry, int]:
    """The view's window grown (or cut) to `size` at its origin, image content only where the window was;
    the points beyond `size` dropped. Returns the placed view, whose `extent` is the window's part inside
    `size`, and how many points were dropped."""
    window = geometry.window
    placed = CropWindow(row=window.row, col=window.col, height=size[0], width=size[1])
    shown = geometry.content or window
    r0, c0 = max(shown.row, placed.row), max(shown.col, placed.col)
    r1 = min(shown.row + shown.height, placed.row + placed.height)
    c1 = min(shown.col + shown.width, placed.col + placed.width)
    content = CropWindow(row=r0, col=c0, height=max(r1 - r0, 0), width=max(c1 - c0, 0))
    inside = (geometry.rows < size[0]) & (geometry.cols < size[1])
    dropped = int(len(inside) - inside.sum())
    index, rows, cols = geometry.index, geometry.rows, geometry.cols
    if dropped:
        index, rows, cols = index[inside], rows[inside], cols[inside]
    extent = (min(window.height, size[0]), min(window.width, size[1]))
    return ViewGeometry(index=index, rows=rows, cols=cols, window=placed, content=content, extent=extent), dropped


@dataclass(frozen=True)
class ViewGeometry:
    """The points one camera keeps after CAC, their pixels in window coordinates, and the window."""

    index: np.ndarray  # indices into the cloud, ascending
    rows: np.ndarray
    cols: np.ndarray
    window: CropWindow
    content: CropWindow | None = None  # the part of the window showing the image; None: all of it
    outside: int = 0  # kept points beyond the policy's fixed canvas (dropped: a calibration that changed?)
    # (height, width) of the view's own canvas at the top left of a fixed one; None: the whole window.
    extent: tuple[int, int] | None = None


def cac(projection: Projection, width: int, height: int, policy: CropPolicy, keep: np.ndarray | None = None
        ) -> ViewGeometry:
    """Cross-modal alignment and cropping (Sec. 3.1): keep the points in the camera's view (`keep`, else
    those in the image) and the window they cover. A fixed-size window smaller than that cover drops the
    points it cuts off."""
    index = np.flatnonzero(fov_mask(projection, width, height, policy.extend_above) if keep is None else keep)
    round_down = np.trunc if policy.rounding == "trunc" else np.floor
    v = round_down(projection.v[index]).astype(np.int64)
    u = round_down(projection.u[index]).astype(np.int64)
    window = crop_window(v, u, width, height, policy)
    content = None
    if policy.canvas == "points":
        r0, r1, c0, c1 = _cover(v, u, width, height)
        content = CropWindow(row=r0, col=c0, height=r1 - r0, width=c1 - c0)
    rows, cols = v - window.row, u - window.col
    inside = (rows >= 0) & (rows < window.height) & (cols >= 0) & (cols < window.width)
    if not inside.all():
        index, rows, cols = index[inside], rows[inside], cols[inside]
    geometry = ViewGeometry(index=index, rows=rows, cols=cols, window=window, content=content)
    if policy.fixed_canvas is None:
        return geometry
    placed, dropped = place_in_canvas(geometry, policy.fixed_canvas)
    return replace(placed, outside=dropped)
