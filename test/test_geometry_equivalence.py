"""The geometry of a view (projection, keep rule, CAC, camera-frame coordinates, LiDAR image) is byte-equal to
the straightforward full-array formulas it was first written as (kept here as the reference): the same kept
points, rows, columns, window, pixels, winners and LiDAR values bit for bit, on random frames of the shipped
rigs under the authors' contracts and the default one, with non-finite points and points behind the camera."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from epmf_ros.core.bench_frames import random_frame
from epmf_ros.core.features import LidarImage, camera_frame_xyz, lidar_image, squared_norm
from epmf_ros.core.fusion import FusionPipeline, resize_view, usable_points, validate_points, view_geometry
from epmf_ros.core.geometry import (
    CropPolicy,
    CropWindow,
    ViewGeometry,
    crop_window,
    flat_pixel,
    in_sector,
    keep_mask,
    lidar_to_pixel_matrix,
    place_in_canvas,
    project_points,
)
from epmf_ros.core.geometry.windows import _cover
from epmf_ros.core.model_info import InputContract
from epmf_ros.core.profiles import PROFILES, profile_info
from epmf_ros.core.rig import load_rig
from epmf_ros.tools.preprocess_bench import ContractOnly

from .conftest import CONFIG

# (rig, the authors' profile or None for the default contract)
CASES = [("nuscenes", "nuscenes-epmf"), ("kitti", "semantickitti-pmf"), ("synthetic", None), ("nuscenes", None),
         ("kitti", None)]


# ---- The reference: the full-array formulas, as they were before the geometry worked on subsets. ----

def _ref_usable(points):
    return np.isfinite(points).all(axis=1) & (np.abs(points[:, :3]) <= 1e5).all(axis=1)


def _ref_project(xyz, T, intrinsics, rectified, min_depth):
    if not (rectified or not np.any(intrinsics.D)):
        p = project_points(xyz, T, intrinsics, rectified, min_depth)  # the distorted path is unchanged
        return p.u, p.v, p.in_front
    M = lidar_to_pixel_matrix(T, intrinsics) if rectified else intrinsics.K @ T[:3]
    p = cv2.transform(np.ascontiguousarray(xyz[:, :3], dtype=np.float64).reshape(-1, 1, 3), M).reshape(-1, 3)
    depth = p[:, 2]
    in_front = depth > min_depth
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = 1.0 / depth
        u, v = p[:, 0] * inverse, p[:, 1] * inverse
    u[~in_front] = np.nan
    v[~in_front] = np.nan
    return u, v, in_front


def _ref_keep(points, u, v, in_front, T, width, height, policy):
    with np.errstate(invalid="ignore"):
        if policy.keep == "image":
            return in_front & (u >= 0) & (u < width) & (v >= -policy.extend_above) & (v < height)
        if policy.keep == "kitti":
            return (in_front & (points[:, 0] > policy.min_lidar_x) & (u > 0) & (u < width) & (v > 0)
                    & (v < height))
    R, t = T[:3, :3], T[:3, 3]
    x_cam = points[:, :3] @ R[0] + t[0]
    z_cam = points[:, :3] @ R[2] + t[2]
    return in_front & (np.abs(np.degrees(np.arctan2(x_cam, z_cam))) <= policy.half_angle)


def _ref_cac(u, v, keep, width, height, policy):
    index = np.flatnonzero(keep)
    round_down = np.trunc if policy.rounding == "trunc" else np.floor
    v = round_down(v[index]).astype(np.int64)
    u = round_down(u[index]).astype(np.int64)
    window = crop_window(v, u, width, height, policy)
    content = None
    if policy.canvas == "points":
        r0, r1, c0, c1 = _cover(v, u, width, height)
        content = CropWindow(row=r0, col=c0, height=r1 - r0, width=c1 - c0)
    rows, cols = v - window.row, u - window.col
    inside = (rows >= 0) & (rows < window.height) & (cols >= 0) & (cols < window.width)
    geometry = ViewGeometry(index=index[inside], rows=rows[inside], cols=cols[inside], window=window, content=content)
    if policy.fixed_canvas is None:
        return geometry
    placed, dropped = place_in_canvas(geometry, policy.fixed_canvas)
    return replace(placed, outside=dropped)


def _ref_view_geometry(points, view, policy, min_depth):
    finite = _ref_usable(points)
    points = np.where(finite[:, None], points, np.float32(0.0))
    intrinsics = view.intrinsics
    u, v, in_front = _ref_project(points[:, :3], view.T_cam_lidar, intrinsics, view.rectified, min_depth)
    in_front = in_front & finite
    keep = _ref_keep(points, u, v, in_front, view.T_cam_lidar, intrinsics.width, intrinsics.height, policy)
    return points, _ref_cac(u, v, keep, intrinsics.width, intrinsics.height, policy)


def _ref_lidar_image(points, view, xyz, depth_from_xyz, winner):
    pts = points[view.index]
    coords = pts[:, :3] if xyz is None else xyz[view.index]
    ranged = coords if depth_from_xyz else pts[:, :3]
    rng = np.sqrt(np.einsum("ij,ij->i", ranged, ranged))
    pixel = flat_pixel(view.rows, view.cols, view.window.width)
    if winner == "last":
        reverse = np.arange(len(pixel))[::-1]
        order = reverse[np.argsort(pixel[::-1], kind="stable")]
    else:
        key = pixel * (1 << 24) + np.minimum(rng * 1000, (1 << 24) - 1).astype(np.int64)
        order = np.argsort(key, kind="stable")
    sorted_pixel = pixel[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = sorted_pixel[1:] != sorted_pixel[:-1]
    won = order[first]
    is_winner = np.zeros(len(pixel), dtype=bool)
    is_winner[won] = True
    values = np.c_[rng[won], coords[won], pts[won, 3]].astype(np.float32)
    return LidarImage(view.window.height, view.window.width, pixel[won], values, pixel, is_winner)


def _ref_coords(points, T):
    return (points[:, :3] @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


# ---- Helpers ----

def _spoil(points: np.ndarray, seed: int) -> np.ndarray:
    """Some points non-finite or absurdly far, some a hair in front of the LiDAR's origin."""
    points = points.copy()
    rng = np.random.default_rng(seed)
    rows = rng.choice(len(points), 40, replace=False)
    points[rows[:10], rng.integers(0, 4, 10)] = np.nan
    points[rows[10:20], rng.integers(0, 3, 10)] = np.inf
    points[rows[20:30], rng.integers(0, 3, 10)] = -3e5
    points[rows[30:], :3] = rng.normal(0, 0.05, (10, 3))
    return points


def _pipeline(rig_name: str, profile: str | None, fixed: bool = False):
    rig = load_rig(CONFIG / f"{rig_name}.yaml")
    if profile is not None:
        info = profile_info(PROFILES[profile])
    else:  # the default contract, with the features (camera frame for nuScenes) of the rig's authors' model
        authors = "nuscenes-epmf" if rig_name == "nuscenes" else "semantickitti-pmf"
        info = replace(profile_info(PROFILES[authors]), contract=InputContract())
    if fixed:
        info = replace(info, contract=replace(info.contract, fixed_canvas=True))
    return rig, FusionPipeline(rig, ContractOnly(info))


def _assert_geometry_equal(new: ViewGeometry, ref: ViewGeometry) -> None:
    for name in ("index", "rows", "cols"):
        a, b = getattr(new, name), getattr(ref, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert (new.window, new.content, new.outside) == (ref.window, ref.content, ref.outside)


def _assert_image_equal(new: LidarImage, ref: LidarImage) -> None:
    assert (new.height, new.width) == (ref.height, ref.width)
    for name in ("target", "pixel", "winner", "values"):
        a, b = getattr(new, name), getattr(ref, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert a.tobytes() == b.tobytes(), name


def _check_frame(rig, pipeline, points, views) -> None:
    points = validate_points(points)
    prepared = {inputs.camera: inputs for inputs in pipeline.prepare(replace_points(views, points))}
    for name, view in views.items():
        rules = pipeline.rules[name]
        view = resize_view(replace(view, image=None), rules.resize)
        ref_points, ref = _ref_view_geometry(points, view, rules.policy, rig.min_depth)
        new_points, new = view_geometry(points, view, rules.policy, rig.min_depth)
        assert new_points.tobytes() == ref_points.tobytes()
        _assert_geometry_equal(new, ref)
        ref_xyz = new_xyz = None
        if rules.camera_frame_features:
            ref_xyz = _ref_coords(ref_points, view.T_cam_lidar)
            new_xyz = camera_frame_xyz(new_points, new.index, view.T_cam_lidar)
        from_xyz = rules.camera_frame_features and rules.depth_origin == "camera"
        _assert_image_equal(lidar_image(new_points, new, new_xyz, from_xyz, rules.winner),
                            _ref_lidar_image(ref_points, ref, ref_xyz, from_xyz, rules.winner))
        inputs = prepared[name]
        assert inputs.window == ref.window and np.array_equal(inputs.index, ref.index)
        scan = _ref_lidar_image(ref_points, ref, ref_xyz, from_xyz, rules.winner)
        assert np.array_equal(inputs.pixel, scan.pixel) and np.array_equal(inputs.winner, scan.winner)


def replace_points(views, points):
    from epmf_ros.core.frame import Frame

    return Frame(points=points, views=views)


# ---- Tests ----

@pytest.mark.parametrize(("rig_name", "profile"), CASES)
@pytest.mark.parametrize("spoiled", [False, True])
def test_views_of_random_frames_equal_the_reference(rig_name, profile, spoiled):
    rig, pipeline = _pipeline(rig_name, profile)
    for seed in range(2):
        frame = random_frame(rig, seed)
        points = _spoil(frame.points, seed) if spoiled else frame.points
        _check_frame(rig, pipeline, points, frame.views)


@pytest.mark.parametrize(("rig_name", "profile"), [("nuscenes", "nuscenes-epmf"), ("kitti", "semantickitti-pmf")])
def test_fixed_canvas_views_equal_the_reference(rig_name, profile):
    rig, pipeline = _pipeline(rig_name, profile, fixed=True)
    frame = random_frame(rig, 3)
    _check_frame(rig, pipeline, frame.points, frame.views)


@pytest.mark.parametrize(("rig_name", "profile"), CASES)
@pytest.mark.parametrize("kept", [0, 1, 2, 3])
def test_views_that_keep_almost_nothing_equal_the_reference(rig_name, profile, kept):
    """A large cloud of which only a few points are in a camera's view: subsets of one or two rows take other
    code paths in numpy and BLAS than whole clouds."""
    rig, pipeline = _pipeline(rig_name, profile)
    frame = random_frame(rig, 5)
    name = rig.camera_names[0]
    view = frame.views[name]
    points = frame.points.copy()
    # Move every point behind the first camera (its own frame: z < 0), then bring `kept` back onto its axis.
    T_lidar_cam = np.linalg.inv(view.T_cam_lidar)
    behind = np.c_[points[:, :2] * 0.1, -np.abs(points[:, 2]) - 1.0, np.ones(len(points))] @ T_lidar_cam.T
    points[:, :3] = behind[:, :3]
    ahead = np.array([[0.3 * i, 0.2 * i, 10.0 + i, 1.0] for i in range(kept)]).reshape(-1, 4) @ T_lidar_cam.T
    rows = np.random.default_rng(kept).choice(len(points), kept, replace=False)
    points[rows, :3] = ahead[:, :3]
    _check_frame(rig, pipeline, points, {name: view})


@pytest.mark.parametrize("half_angle", [35.0, 40.0, 55.0, 80.0])
def test_sector_keep_at_its_border_equals_the_reference(half_angle):
    """Points a few ulps either side of the sector's border decide as the full-array arctan2 does."""
    rig, _ = _pipeline("kitti", None)
    view = random_frame(rig, 0).views[rig.camera_names[0]]
    T_lidar_cam = np.linalg.inv(view.T_cam_lidar)
    rng = np.random.default_rng(int(half_angle))
    depth = rng.uniform(1.0, 60.0, 4000)
    angle = np.radians(half_angle) * (1 + rng.normal(0, 1e-7, len(depth))) * rng.choice([-1, 1], len(depth))
    cam = np.c_[depth * np.tan(angle), rng.uniform(-2, 2, len(depth)), depth, np.ones(len(depth))]
    points = (cam @ T_lidar_cam.T).astype(np.float32)
    points[:, 3] = 0.5
    policy = CropPolicy(keep="sector", canvas="points", half_angle=half_angle, rounding="trunc")
    ref_points, ref = _ref_view_geometry(points, view, policy, rig.min_depth)
    new_points, new = view_geometry(points, view, policy, rig.min_depth)
    _assert_geometry_equal(new, ref)
    assert 0 < len(ref.index) < len(points)  # both sides of the border are there
    projection = project_points(points, view.T_cam_lidar, view.intrinsics)
    u, v, in_front = _ref_project(points, view.T_cam_lidar, view.intrinsics, True, rig.min_depth)
    width, height = view.intrinsics.width, view.intrinsics.height
    assert np.array_equal(keep_mask(points, projection, view.T_cam_lidar, width, height, policy),
                          _ref_keep(points, u, v, in_front, view.T_cam_lidar, width, height, policy))


def test_unrectified_distorted_views_equal_the_reference():
    rig, pipeline = _pipeline("kitti", None)
    frame = random_frame(rig, 1)
    name = rig.camera_names[0]
    view = frame.views[name]
    distorted = replace(view.intrinsics, D=np.array([-0.1, 0.02, 0.001, -0.001, 0.0]))
    view = replace(view, intrinsics=distorted, rectified=False)
    _check_frame(rig, pipeline, _spoil(frame.points, 1), {name: view})


def test_project_points_equals_the_reference():
    rig, _ = _pipeline("nuscenes", None)
    frame = random_frame(rig, 2)
    for view in frame.views.values():
        p = project_points(frame.points, view.T_cam_lidar, view.intrinsics)
        u, v, in_front = _ref_project(frame.points, view.T_cam_lidar, view.intrinsics, True, rig.min_depth)
        assert p.u.tobytes() == u.tobytes() and p.v.tobytes() == v.tobytes()
        assert np.array_equal(p.in_front, in_front)


@pytest.mark.parametrize("half_angle", [0.5, 35.0, 40.0, 55.0, 80.0, 89.0, 89.5])
def test_sector_decisions_a_few_ulps_from_the_border_equal_arctan2(half_angle):
    """in_sector decides as |degrees(arctan2(x, z))| <= half-angle for every point, those within
    SECTOR_MARGIN of the border (decided by arctan2) and those just outside it (by |x| / z) alike."""
    rng = np.random.default_rng(int(half_angle * 10))
    z = rng.uniform(0.1, 80.0, 20000)
    steps = np.r_[np.arange(-3000, 3001), rng.integers(-10**8, 10**8, 14000)][rng.permutation(20001)[:20000]]
    x = z * np.tan(np.radians(half_angle)) * (1 + steps * 2.0**-52) * rng.choice([-1, 1], len(z))
    x[:50], z[50:100], z[100:150] = 0.0, -z[50:100], 0.0  # on the axis, behind the camera, beside it
    reference = np.abs(np.degrees(np.arctan2(x, z))) <= half_angle
    assert np.array_equal(in_sector(x, z, half_angle), reference)
    assert 0 < reference.sum() < len(reference)


def test_usable_points_equals_the_reference_with_large_intensities():
    """The whole-array check settles clouds within the coordinate limit; intensities beyond it (a 2e5 scale)
    or non-finite ones fall to the per-column checks."""
    points = random_frame(load_rig(CONFIG / "kitti.yaml"), 0).points.copy()
    assert usable_points(points) is None
    points[::7, 3] = 2e5
    assert usable_points(points) is None
    points[3, 3] = np.nan
    points[5, 1] = -2e5
    assert np.array_equal(usable_points(points), _ref_usable(points))


@pytest.mark.parametrize("scale", [0.01, 1.0, 80.0, 1e5])
def test_squared_norm_equals_einsum(scale):
    """The range's sums are einsum's, in float32 and in order, for contiguous rows and strided ones."""
    xyz = (np.random.default_rng(int(scale * 100)).normal(size=(200_000, 4)) * scale).astype(np.float32)
    for rows in (xyz[:, :3], np.ascontiguousarray(xyz[:, :3])):
        assert squared_norm(rows).tobytes() == np.einsum("ij,ij->i", rows, rows).tobytes()


def test_the_pipelines_reused_memory_changes_nothing_across_clouds_of_other_sizes():
    # FusionPipeline keeps its whole-cloud float64 arrays (geometry.Scratch) from frame to frame.
    rig, pipeline = _pipeline("kitti", "semantickitti-pmf")
    frame = random_frame(rig, 0)
    for n in (len(frame.points), 50_000, 90_000, len(frame.points)):
        _check_frame(rig, pipeline, frame.points[:n], frame.views)
