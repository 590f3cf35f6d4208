import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from epmf_ros.core.ego_motion import quaternion_to_matrix
from epmf_ros.core.geometry import CropPolicy, CropWindow, Intrinsics, cac, crop_window, project_points

# LiDAR x forward, y left, z up -> camera x right, y down, z forward
T_AXES = np.eye(4)
T_AXES[:3, :3] = [[0, -1, 0], [0, 0, -1], [1, 0, 0]]
K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
CAMERA = Intrinsics.from_k(K, 640, 480)


def test_projection_matches_hand_computed_pixels():
    # A point 10 m ahead, 1 m left, 0.5 m up: camera (x, y, z) = (-1, -0.5, 10).
    p = project_points(np.array([[10.0, 1.0, 0.5]]), T_AXES, CAMERA)
    assert np.allclose([p.u[0], p.v[0], p.depth[0]], [320 - 50, 240 - 25, 10])


def test_projection_uses_rectification_and_the_fourth_column_of_p():
    R = quaternion_to_matrix(np.array([0.0, np.sin(0.05), 0.0, np.cos(0.05)]))  # 0.1 rad about camera y
    P = np.hstack([K, [[-50.0], [0.0], [0.0]]])  # a stereo baseline: P[0, 3] = -f * b
    intrinsics = Intrinsics(width=640, height=480, K=K, P=P, R=R)
    xyz = np.array([[8.0, -2.0, 1.0]])
    cam = T_AXES[:3, :3] @ xyz[0]
    rect = R @ cam
    expected = P @ np.append(rect, 1.0)
    p = project_points(xyz, T_AXES, intrinsics)
    assert np.allclose([p.u[0], p.v[0]], expected[:2] / expected[2])


def test_points_behind_or_too_near_are_not_projected():
    p = project_points(np.array([[-5.0, 0, 0], [0.05, 0, 0], [5.0, 0, 0]]), T_AXES, CAMERA, min_depth=0.1)
    assert p.in_front.tolist() == [False, False, True]
    assert np.isnan(p.u[0]) and np.isnan(p.u[1])


def test_distortion_goes_through_opencv():
    import cv2

    D = np.array([-0.3, 0.1, 0.001, -0.002, 0.0])
    intrinsics = Intrinsics(width=640, height=480, K=K, P=np.hstack([K, np.zeros((3, 1))]), D=D)
    xyz = np.array([[10.0, 3.0, -1.0], [6.0, -1.5, 2.0]])
    p = project_points(xyz, T_AXES, intrinsics, rectified=False)
    cam = (T_AXES[:3, :3] @ xyz.T).T
    expected, _ = cv2.projectPoints(cam, np.zeros(3), np.zeros(3), K, D)
    assert np.allclose(np.stack([p.u, p.v], 1), expected.reshape(-1, 2))
    rational = Intrinsics(640, 480, K, np.hstack([K, np.zeros((3, 1))]), D=np.r_[D, 0.01, 0.0, 0.0],
                          distortion_model="rational_polynomial")
    q = project_points(xyz, T_AXES, rational, rectified=False)
    expected, _ = cv2.projectPoints(cam, np.zeros(3), np.zeros(3), K, np.r_[D, 0.01, 0.0, 0.0])
    assert np.allclose(np.stack([q.u, q.v], 1), expected.reshape(-1, 2))


def test_crop_window_is_padded_to_the_stride_and_stays_in_the_image():
    w = crop_window(np.array([130, 374]), np.array([0, 1241]), 1242, 375, CropPolicy(stride=32))
    assert (w.height, w.width) == (256, 1248)
    assert w.row + w.height == 375  # the window cannot hang below the image: it grows upwards
    assert w.col == 0


def test_fixed_window_cuts_centred():
    w = crop_window(np.array([100, 300]), np.array([100, 900]), 1242, 375, CropPolicy(size=(128, 512)))
    assert (w.height, w.width) == (128, 512)
    assert w.row == 100 + (201 - 128) // 2 and w.col == 100 + (801 - 512) // 2


def test_extend_above_lets_the_window_start_above_the_image():
    xyz = np.array([[10.0, 0.0, 6.0], [10.0, 0.0, -1.0]])  # the first point projects to row -60
    p = project_points(xyz, T_AXES, CAMERA)
    assert cac(p, 640, 480, CropPolicy()).index.tolist() == [1]
    view = cac(p, 640, 480, CropPolicy(extend_above=64))
    assert view.index.tolist() == [0, 1]
    assert view.window.row < 0


points_strategy = st.integers(min_value=1, max_value=400).flatmap(
    lambda n: st.tuples(
        st.just(n),
        st.integers(min_value=0, max_value=2**31 - 1),
    )
)


def random_cloud(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xyz = rng.uniform([-30, -30, -3], [60, 30, 5], size=(n, 3))
    return xyz


@settings(max_examples=60, deadline=None)
@given(points_strategy, st.sampled_from([CropPolicy(), CropPolicy(size=(96, 256)), CropPolicy(extend_above=40)]))
def test_cac_loses_no_point_inside_the_view(case, policy):
    n, seed = case
    xyz = random_cloud(n, seed)
    p = project_points(xyz, T_AXES, CAMERA)
    view = cac(p, 640, 480, policy)
    with np.errstate(invalid="ignore"):
        inside = p.in_front & (p.u >= 0) & (p.u < 640) & (p.v >= -policy.extend_above) & (p.v < 480)
    # Every point inside the view is kept, unless a fixed window smaller than the cover cuts it off.
    window_rows = np.floor(p.v) - view.window.row
    window_cols = np.floor(p.u) - view.window.col
    with np.errstate(invalid="ignore"):
        in_window = (window_rows >= 0) & (window_rows < view.window.height) & (window_cols >= 0) & (
            window_cols < view.window.width)
    assert set(view.index) == set(np.flatnonzero(inside & in_window))
    if policy.size is None:
        assert set(view.index) == set(np.flatnonzero(inside))
        assert view.window.height % 32 == 0 and view.window.width % 32 == 0


@settings(max_examples=60, deadline=None)
@given(points_strategy)
def test_crop_window_round_trips(case):
    n, seed = case
    xyz = random_cloud(n, seed)
    p = project_points(xyz, T_AXES, CAMERA)
    view = cac(p, 640, 480, CropPolicy())
    # Window coordinates plus the window offset give back each point's image pixel exactly.
    assert np.array_equal(view.rows + view.window.row, np.floor(p.v[view.index]).astype(int))
    assert np.array_equal(view.cols + view.window.col, np.floor(p.u[view.index]).astype(int))
    assert CropWindow(**view.window.as_dict()) == view.window
