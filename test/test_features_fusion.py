import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from epmf_ros.core.features import IMAGE_MEAN, IMAGE_STD, camera_tensor, crop_image, lidar_image
from epmf_ros.core.frame import CameraView
from epmf_ros.core.fusion import Normalization, ViewLabels, ViewRules, merge_views, prepare_view
from epmf_ros.core.geometry import CropPolicy, CropWindow, Intrinsics, ViewGeometry, cac, project_points
from epmf_ros.core.view_canvas import ViewCanvas, lidar_tensor

from .test_geometry import CAMERA, T_AXES

NORM = Normalization(lidar_mean=np.zeros(5), lidar_std=np.ones(5))


def geometry_of(rows, cols, h=4, w=6) -> ViewGeometry:
    return ViewGeometry(
        index=np.arange(len(rows)), rows=np.array(rows), cols=np.array(cols), window=CropWindow(0, 0, h, w)
    )


def test_nearest_point_wins_its_pixel():
    points = np.array([[10, 0, 0, 0.1], [5, 0, 0, 0.2], [7, 0, 0, 0.3], [3, 4, 0, 0.4]], dtype=np.float32)
    image = lidar_image(points, geometry_of([1, 1, 1, 2], [2, 2, 2, 3]))
    assert image.winner.tolist() == [False, True, False, True]
    assert image.mask.sum() == 2
    assert np.allclose(image.features[:, 1, 2], [5, 5, 0, 0, 0.2])
    assert np.allclose(image.features[:, 2, 3], [5, 3, 4, 0, 0.4])  # d = |(3, 4, 0)|


def test_normalisation_leaves_empty_pixels_zero():
    points = np.array([[10, 0, 0, 1.0]], dtype=np.float32)
    image = lidar_image(points, geometry_of([0], [0]))
    norm = Normalization(lidar_mean=np.array([1.0, 2, 3, 4, 5]), lidar_std=np.array([2.0, 2, 2, 2, 2]))
    canvas = ViewCanvas(window=CropWindow(0, 0, 4, 6), content=None, lidar_target=image.target,
                        lidar_values=image.values, image=None, image_size=(4, 6), normalization=norm)
    out = lidar_tensor(canvas)[0]
    assert np.allclose(out[:, 0, 0], [4.5, 4, -1.5, -2, -2])
    assert np.count_nonzero(out[:, 1:, :]) == 0 and np.count_nonzero(out[:, 0, 1:]) == 0


def test_camera_tensor_blank_outside_the_image_and_for_a_silent_camera():
    image = np.full((10, 20, 3), 200, dtype=np.uint8)
    window = CropWindow(row=-2, col=16, height=4, width=8)  # hangs over the top and the right
    pixels, inside = crop_image(image, window)
    assert inside.sum() == 2 * 4 and inside[2:, :4].all()
    tensor = camera_tensor(image, window)
    expected = (200 / 255 - np.array(IMAGE_MEAN)) / np.array(IMAGE_STD)
    assert np.allclose(tensor[:, 2, 0], expected, atol=1e-6)
    assert np.count_nonzero(tensor[:, :2, :]) == 0 and np.count_nonzero(tensor[:, :, 4:]) == 0
    assert np.count_nonzero(camera_tensor(None, window)) == 0


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 500), st.integers(0, 2**31 - 1))
def test_each_point_maps_to_the_pixel_it_shows_in(n, seed):
    """The pixels handed to the engine: the winner of a pixel is the point whose LiDAR features are there,
    and occluded points share a winner's pixel."""
    rng = np.random.default_rng(seed)
    points = np.c_[rng.uniform([1, -20, -2], [40, 20, 3], (n, 3)), rng.uniform(0, 1, n)].astype(np.float32)
    view = CameraView("cam", None, CAMERA, T_AXES)
    inputs = prepare_view(points, view, ViewRules(CropPolicy()), NORM)
    window = inputs.window
    assert ((inputs.pixel >= 0) & (inputs.pixel < window.height * window.width)).all()
    flat_range = inputs.lidar[0, 0].reshape(-1)  # normalisation is the identity here
    shown = inputs.index[inputs.winner]
    expected_range = np.linalg.norm(points[shown, :3], axis=1)
    assert np.allclose(flat_range[inputs.pixel[inputs.winner]], expected_range, rtol=1e-5)
    assert len(np.unique(inputs.pixel[inputs.winner])) == inputs.winner.sum()
    assert np.isin(inputs.pixel[~inputs.winner], inputs.pixel[inputs.winner]).all()


def test_merge_most_confident_view_wins_and_unseen_points_stay_zero():
    views = [
        ViewLabels(np.array([0, 1, 2]), np.array([5, 6, 7]), np.array([0.9, 0.4, 0.5], dtype=np.float32)),
        ViewLabels(np.array([2, 3, 1]), np.array([8, 9, 3]), np.array([0.6, 0.7, 0.3], dtype=np.float32)),
    ]
    labels, confidence = merge_views(5, views)
    assert labels.tolist() == [5, 6, 8, 9, 0]
    assert np.allclose(confidence, [0.9, 0.4, 0.6, 0.7, 0.0])
    assert labels.dtype == np.uint16 and confidence.dtype == np.float32


def test_merge_names_the_winning_view_and_its_pixel_in_the_camera_image():
    from types import SimpleNamespace

    from epmf_ros.core.fusion import merge_views_with_source, winning_pixels
    from epmf_ros.core.geometry import CropWindow

    views = [
        ViewLabels(np.array([0, 1, 2]), np.array([5, 6, 7]), np.array([0.9, 0.4, 0.5], dtype=np.float32)),
        ViewLabels(np.array([2, 3, 1]), np.array([8, 9, 3]), np.array([0.6, 0.7, 0.3], dtype=np.float32)),
    ]
    labels, confidence, source = merge_views_with_source(5, views)
    assert source.tolist() == [0, 0, 1, 1, -1] and source.dtype == np.int16
    # View "b": a window at row 10, col -4 (4 columns left of the image) of an image resized by half.
    width = 8
    inputs = [
        SimpleNamespace(camera="a", index=views[0].index, window=CropWindow(0, 0, 4, width),
                        pixel=np.array([0, 9, 31]), image_size=(4, 8), resize=(1.0, 1.0)),
        SimpleNamespace(camera="b", index=views[1].index, window=CropWindow(10, -4, 4, width),
                        pixel=np.array([5, 1 * width + 0, 2 * width + 7]), image_size=(40, 20), resize=(0.5, 0.5)),
    ]
    camera, row, col = winning_pixels(inputs, source, ("b", "a"))
    assert camera.tolist() == [1, 1, 0, 0, -1] and camera.dtype == np.int16
    # point 2 (won by b): window pixel (0, 5) -> resized (10, 1) -> image (floor(10.5 / .5), floor(1.5 / .5))
    # point 3 (won by b): window pixel (1, 0) -> resized (11, -4): left of the image, -1
    assert row.tolist() == [0, 1, 21, -1, -1] and col.tolist() == [0, 1, 3, -1, -1]
    assert row.dtype == col.dtype == np.int32


def test_non_finite_points_stay_index_aligned_and_unseen():
    points = np.array([[10, 0, 0, 1], [np.nan, 0, 0, 1], [10, np.inf, 0, 1], [12, 1, 0, 1]], dtype=np.float32)
    view = CameraView("cam", np.zeros((480, 640, 3), np.uint8), CAMERA, T_AXES)
    inputs = prepare_view(points, view, ViewRules(CropPolicy()), NORM)
    assert inputs.index.tolist() == [0, 3]
    assert np.isfinite(inputs.lidar).all()


def test_camera_frame_features_are_the_points_in_the_camera_frame():
    points = np.array([[10, 1, 0.5, 0.3]], dtype=np.float32)
    view = CameraView("cam", None, CAMERA, T_AXES)
    inputs = prepare_view(points, view, ViewRules(CropPolicy(), camera_frame_features=True), NORM)
    r, c = divmod(int(inputs.pixel[0]), inputs.window.width)
    assert np.allclose(inputs.lidar[0, :, r, c], [np.linalg.norm(points[0, :3]), -1, -0.5, 10, 0.3], atol=1e-5)


def test_window_geometry_follows_the_projection():
    xyz = np.array([[10.0, 0.0, 0.0]])
    p = project_points(xyz, T_AXES, CAMERA)
    view = cac(p, 640, 480, CropPolicy())
    assert (view.window.height, view.window.width) == (32, 32)
    assert view.rows[0] + view.window.row == 240 and view.cols[0] + view.window.col == 320


def test_image_size_must_match_camera_info():
    import pytest

    from epmf_ros.base.errors import InputError

    view = CameraView("cam", np.zeros((100, 100, 3), np.uint8), Intrinsics.from_k(np.eye(3), 640, 480), T_AXES)
    with pytest.raises(InputError, match="image is 100 x 100 but CameraInfo says 640 x 480"):
        prepare_view(np.zeros((1, 4), np.float32), view, ViewRules(CropPolicy()), NORM)
