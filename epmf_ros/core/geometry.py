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


class Scratch:
    """k x 3 float64 arrays reused from frame to frame for the whole-cloud steps (x, y, z as float64 and their
    projection): a fresh 120,000 x 3 one is 2.9 MB of page faults each time, 0.4-0.7 ms of a 4 ms KITTI
    frame. Whatever a step returns is a copy (gathers of the points it keeps), never one of these."""

    def __init__(self) -> None:
        self._arrays: dict[str, np.ndarray] = {}

    def array(self, name: str, rows: int) -> np.ndarray:
        """A rows x 3 float64 array of any content, the same memory as last time where it fits."""
        array = self._arrays.get(name)
        if array is None or len(array) < rows:
            array = self._arrays[name] = np.empty((rows, 3))
        return array[:rows]


def xyz_float64(points: np.ndarray, index: np.ndarray | None = None, out: np.ndarray | None = None) -> np.ndarray:
    """x, y, z of the points (rows `index`, else all) as a contiguous k x 3 float64 array (`out`, else a
    fresh one), the exact values of the float32 ones. Column by column: numpy copies an N x 3 block with a
    loop per 3-value row, 4x slower."""
    rows = points if index is None else points.take(index, axis=0)
    out = np.empty((len(rows), 3)) if out is None else out
    for c in range(3):
        out[:, c] = rows[:, c]
    return out


def row_products(rows: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """rows @ matrix (k x 3 float64 by 3 x m or 3), each row's result bit for bit what it is in a product of
    many rows: numpy hands a one-row product to BLAS's dot or gemv, which round differently from the gemm
    (gemv with a matrix) of a whole cloud, so one row goes in twice."""
    if len(rows) != 1:
        return rows @ matrix
    return (np.concatenate([rows, rows]) @ matrix)[:1]


@dataclass(frozen=True)
class ViewPoints:
    """Some points of the cloud and where they land in one camera: `index` ascending into the cloud, u
    (column) and v (row) in float64 per index. What view_geometry works on: the points in front of the
    camera, then those the keep rule keeps, never arrays over the whole cloud."""

    index: np.ndarray
    u: np.ndarray
    v: np.ndarray

    def where(self, mask: np.ndarray) -> ViewPoints:
        """The points where `mask` (one bool per index) holds."""
        index = np.flatnonzero(mask)
        return ViewPoints(self.index.take(index), self.u.take(index), self.v.take(index))


def _homogeneous_pixels(xyz: np.ndarray, T_cam_lidar: np.ndarray, intrinsics: Intrinsics, rectified: bool,
                        out: np.ndarray | None = None) -> np.ndarray:
    """N x 3 float64 (u w, v w, w) of a camera without distortion to apply (Eq. 1), into `out` if given."""
    M = lidar_to_pixel_matrix(T_cam_lidar, intrinsics) if rectified else intrinsics.K @ T_cam_lidar[:3]
    # One fused affine transform per point (OpenCV): no copy beyond x, y, z and no BLAS threads.
    # In float64, as the authors compute it: float32's relative error (~1e-7, 1e-4 px) moves a point that
    # lies a hair left of a pixel boundary into the next pixel (three points of the shared nuScenes frame).
    # Only x, y, z are converted: OpenCV's transform of 4-channel float64 was 4x slower than of 3.
    source = xyz if xyz.dtype == np.float64 and xyz.shape[1] == 3 and xyz.flags.c_contiguous else xyz_float64(xyz)
    dst = None if out is None else out.reshape(-1, 1, 3)
    return cv2.transform(source.reshape(-1, 1, 3), M, dst=dst).reshape(-1, 3)  # Eq. (1)


def _undistorted(rectified: bool, intrinsics: Intrinsics) -> bool:
    return rectified or not np.any(intrinsics.D)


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
    if not _undistorted(rectified, intrinsics):
        return _project_distorted(xyz, T_cam_lidar, intrinsics, min_depth)
    p = _homogeneous_pixels(xyz, T_cam_lidar, intrinsics, rectified)
    depth = p[:, 2]
    in_front = depth > min_depth
    front = _divide(p, np.flatnonzero(in_front))
    u = np.full(len(depth), np.nan)
    v = np.full(len(depth), np.nan)
    u[front.index] = front.u
    v[front.index] = front.v
    return Projection(u=u, v=v, depth=depth, in_front=in_front)


def _divide(p: np.ndarray, front: np.ndarray) -> ViewPoints:
    """u = u w / w and v = v w / w of the points `front` (as u w * (1 / w)): only where the point is in
    front, most of a 360-degree sweep being behind any one camera."""
    # Gathers from the columns as views (a strided array's take copies the whole column first).
    inverse = 1.0 / p[:, 2][front]
    return ViewPoints(front, p[:, 0][front] * inverse, p[:, 1][front] * inverse)


def project_front(
    xyz: np.ndarray,
    T_cam_lidar: np.ndarray,
    intrinsics: Intrinsics,
    rectified: bool = True,
    min_depth: float = 0.1,
    scratch: Scratch | None = None,
) -> ViewPoints:
    """project_points' u and v of the points in front of the camera (depth > min_depth), bit for bit, and
    nothing of the others; the projection of every point goes into `scratch`'s memory if given."""
    xyz = np.asarray(xyz)
    if not _undistorted(rectified, intrinsics):
        projection = _project_distorted(xyz, T_cam_lidar, intrinsics, min_depth)
        front = np.flatnonzero(projection.in_front)
        return ViewPoints(front, projection.u[front], projection.v[front])
    out = None if scratch is None else scratch.array("projection", len(xyz))
    p = _homogeneous_pixels(xyz, T_cam_lidar, intrinsics, rectified, out)
    return _divide(p, np.flatnonzero(p[:, 2] > min_depth))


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
    """The points a view keeps under the policy's keep rule (InputContract.keep), as a mask over the cloud."""
    front = np.flatnonzero(projection.in_front)
    kept = keep_points(points, ViewPoints(front, projection.u[front], projection.v[front]), T_cam_lidar, width,
                       height, policy)
    mask = np.zeros(len(projection.in_front), dtype=bool)
    mask[kept.index] = True
    return mask


def keep_points(points: np.ndarray, front: ViewPoints, T_cam_lidar: np.ndarray, width: int, height: int,
                policy: CropPolicy) -> ViewPoints:
    """The points in front of the camera (`front`) that a view keeps under the policy's keep rule
    (InputContract.keep). Each rule is evaluated on those points only, with the arithmetic it has on the
    whole cloud, so it decides every point as it would there."""
    u, v = front.u, front.v
    with np.errstate(invalid="ignore"):
        if policy.keep == "image":
            # CAC's alignment: inside the camera's horizontal field of view and the image rows, or up to
            # `extend_above` rows above them (fov_mask).
            return front.where((u >= 0) & (u < width) & (v >= -policy.extend_above) & (v < height))
        if policy.keep == "kitti":
            # The authors' SemanticKITTI rule: in front of the LiDAR, then strictly inside the image.
            ahead = points[:, 0][front.index] > policy.min_lidar_x
            return front.where(ahead & (u > 0) & (u < width) & (v > 0) & (v < height))
    if policy.keep == "sector":
        # The authors' nuScenes rule: a horizontal sector around the optical axis, above or below the image
        # or beside it alike (the canvas reaches there, black).
        R, t = T_cam_lidar[:3, :3], T_cam_lidar[:3, 3]
        xyz = xyz_float64(points, front.index)
        x_cam = row_products(xyz, R[0]) + t[0]
        z_cam = row_products(xyz, R[2]) + t[2]
        return front.where(in_sector(x_cam, z_cam, policy.half_angle))
    raise InputError(f"unknown keep rule {policy.keep!r}")


# How far |x| / z may be from tan(half-angle) and still be decided by arctan2 itself. The decision the authors
# make is |degrees(arctan2(x, z))| <= half-angle. For z > 0, |x| / z (rounded: relative error 2^-53) below
# tan(half-angle) (1 - 1e-9) puts the angle more than about sin(2 h) / 2 * 1e-9 rad inside the border, a
# million times what arctan2's few ulps and the degree conversion's rounding can move it (for 1 to 89
# degrees): such points are kept by arctan2 too, and those beyond tan(half-angle) (1 + 1e-9) dropped.
SECTOR_MARGIN = 1e-9
SECTOR_FAST_RANGE = (1.0, 89.0)  # degrees: half-angles the comparison of |x| / z decides (see SECTOR_MARGIN)


def in_sector(x_cam: np.ndarray, z_cam: np.ndarray, half_angle: float) -> np.ndarray:
    """|degrees(arctan2(x, z))| <= half_angle, per point, decision for decision: arctan2 (40 ns a point here)
    only for the points whose |x| / z lies within SECTOR_MARGIN of tan(half_angle) or that are not ahead
    (z <= 0), the others decided by |x| / z alone."""
    if half_angle is None or not SECTOR_FAST_RANGE[0] <= half_angle <= SECTOR_FAST_RANGE[1]:
        return np.abs(np.degrees(np.arctan2(x_cam, z_cam))) <= half_angle
    reach = np.tan(np.radians(half_angle))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.abs(x_cam) / z_cam
    inside = ratio <= reach * (1 - SECTOR_MARGIN)
    unsure = np.flatnonzero(~(inside | (ratio >= reach * (1 + SECTOR_MARGIN))) | (z_cam <= 0))
    if len(unsure):
        angle = np.degrees(np.arctan2(x_cam.take(unsure), z_cam.take(unsure)))
        inside[unsure] = np.abs(angle) <= half_angle
    return inside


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
    return crop(ViewPoints(index, projection.u[index], projection.v[index]), width, height, policy)


def crop(kept: ViewPoints, width: int, height: int, policy: CropPolicy) -> ViewGeometry:
    """CAC's cropping of the points a view keeps: their pixels under the policy's rounding, the window they
    cover (the policy's canvas) and their rows and columns in it; the points outside a fixed-size window
    dropped."""
    index = kept.index
    round_down = np.trunc if policy.rounding == "trunc" else np.floor
    v = round_down(kept.v).astype(np.int64)
    u = round_down(kept.u).astype(np.int64)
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
