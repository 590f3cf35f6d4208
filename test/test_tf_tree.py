"""core.tf_tree: chains through intermediate frames equal the hand-composed products, timed transforms
interpolate between the two nearest samples and never extrapolate past the bounded age, and a lookup that
cannot be answered names the pair of frames."""

from __future__ import annotations

import numpy as np
import pytest

from epmf_ros.core.ego_motion import pose_matrix
from epmf_ros.core.tf_tree import TFTree, TransformMissing, invert

S = 1_000_000_000


def rot(axis: str, degrees: float, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    R = {"x": [[1, 0, 0], [0, c, -s], [0, s, c]], "y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
         "z": [[c, -s, 0], [s, c, 0], [0, 0, 1]]}[axis]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


# base_link is the vehicle; the LiDAR on the roof, a camera mount at the front, the optical frame of ROS's
# camera convention (x right, y down, z forward) under it
T_BASE_LIDAR = rot("z", 1.5, (0.94, 0.0, 1.84))
T_BASE_MOUNT = rot("y", 4.0, (1.70, 0.02, 1.51))
T_MOUNT_OPTICAL = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1]], float) @ rot("x", 0.3)


def vehicle_tree() -> TFTree:
    tree = TFTree()
    tree.set_static("base_link", "lidar", T_BASE_LIDAR)
    tree.set_static("base_link", "camera_mount", T_BASE_MOUNT)
    tree.set_static("camera_mount", "camera_optical", T_MOUNT_OPTICAL)
    return tree


def test_camera_from_lidar_composes_the_chain_through_base_link_and_the_mount():
    tree = vehicle_tree()
    expected = invert(T_BASE_MOUNT @ T_MOUNT_OPTICAL) @ T_BASE_LIDAR
    assert np.allclose(tree.lookup("camera_optical", "lidar"), expected, atol=1e-12)
    assert np.allclose(tree.lookup("lidar", "camera_optical"), np.linalg.inv(expected), atol=1e-12)
    assert np.allclose(tree.lookup("base_link", "camera_optical"), T_BASE_MOUNT @ T_MOUNT_OPTICAL, atol=1e-12)
    assert np.array_equal(tree.lookup("lidar", "lidar"), np.eye(4))
    # a point 10 m ahead of the LiDAR lands in front of the camera (optical z forward)
    point = tree.lookup("camera_optical", "lidar") @ [10.0, 0.0, 0.0, 1.0]
    assert point[2] > 8.0


def test_a_static_transform_sent_again_replaces_the_first():
    tree = vehicle_tree()
    moved = rot("z", 2.0, (0.9, 0.1, 1.8))
    tree.set_static("base_link", "lidar", moved)
    assert np.allclose(tree.lookup("base_link", "lidar"), moved)


def test_a_dynamic_transform_is_interpolated_between_its_two_nearest_samples():
    tree = vehicle_tree()
    for k, yaw in enumerate([0.0, 10.0, 30.0]):
        tree.add("odom", "base_link", k * S, rot("z", yaw, (2.0 * k, 0.0, 0.0)))
    T = tree.lookup("odom", "base_link", 3 * S // 2)  # halfway between the 10 and 30 degree samples
    assert np.allclose(T, rot("z", 20.0, (3.0, 0.0, 0.0)), atol=1e-12)  # slerp halfway = the middle angle
    T = tree.lookup("odom", "base_link", S // 4)
    assert np.allclose(T, rot("z", 2.5, (0.5, 0.0, 0.0)), atol=1e-12)
    assert np.allclose(tree.lookup("odom", "base_link", 2 * S), rot("z", 30.0, (4.0, 0.0, 0.0)))
    # through the timed edge and the static chain together
    expected = invert(rot("z", 20.0, (3.0, 0.0, 0.0)) @ T_BASE_MOUNT @ T_MOUNT_OPTICAL)
    assert np.allclose(tree.lookup("camera_optical", "odom", 3 * S // 2), expected, atol=1e-12)
    # a frame fixed in the world seen from the LiDAR at two times: the car's motion between them
    assert np.allclose(tree.lookup("lidar", "odom", None), invert(rot("z", 30.0, (4.0, 0, 0)) @ T_BASE_LIDAR))


def test_slerp_agrees_with_the_quaternion_formula_off_axis():
    q0 = np.array([0.1, -0.3, 0.2, 0.9]) / np.linalg.norm([0.1, -0.3, 0.2, 0.9])
    q1 = np.array([-0.4, 0.1, 0.5, 0.7]) / np.linalg.norm([-0.4, 0.1, 0.5, 0.7])
    tree = TFTree()
    tree.add("odom", "base_link", 0, pose_matrix([0, 0, 0], q0))
    tree.add("odom", "base_link", S, pose_matrix([1, 2, 3], q1))
    angle = np.arccos(q0 @ q1)
    f = 0.3
    q = (np.sin((1 - f) * angle) * q0 + np.sin(f * angle) * q1) / np.sin(angle)
    expected = pose_matrix([0.3, 0.6, 0.9], q)
    assert np.allclose(tree.lookup("odom", "base_link", int(0.3 * S)), expected, atol=1e-12)


def test_past_the_newest_sample_the_transform_holds_for_the_bounded_age_and_then_fails():
    tree = TFTree(max_age_ns=S // 10)
    tree.add("odom", "base_link", 0, np.eye(4))
    tree.add("odom", "base_link", S, rot("z", 10.0, (1.0, 0, 0)))
    held = tree.lookup("odom", "base_link", S + S // 20)
    assert np.allclose(held, rot("z", 10.0, (1.0, 0, 0)))  # held, not extrapolated to 10.5 degrees
    with pytest.raises(TransformMissing, match=r"'base_link' to 'odom'.*newest sample is 0.500 s"):
        tree.lookup("odom", "base_link", S + S // 2)
    with pytest.raises(TransformMissing, match="oldest sample"):
        tree.lookup("odom", "base_link", -S)
    assert tree.find("odom", "base_link", 5 * S) is None


def test_samples_too_far_apart_are_not_interpolated_between():
    tree = TFTree(max_gap_ns=S)
    tree.add("odom", "base_link", 0, np.eye(4))
    tree.add("odom", "base_link", 5 * S, np.eye(4))
    with pytest.raises(TransformMissing, match="no samples within 1 s"):
        tree.lookup("odom", "base_link", 2 * S)


def test_old_samples_are_forgotten():
    tree = TFTree(cache_ns=2 * S)
    for k in range(10):
        tree.add("odom", "base_link", k * S, rot("z", k))
    assert tree.find("odom", "base_link", S) is None
    assert tree.find("odom", "base_link", 8 * S) is not None


def test_a_missing_pair_is_named():
    tree = vehicle_tree()
    with pytest.raises(TransformMissing, match="frame 'CAM_BACK' is not in the tree") as caught:
        tree.lookup("CAM_BACK", "lidar")
    assert (caught.value.target, caught.value.source) == ("CAM_BACK", "lidar")
    tree.set_static("map", "odom", np.eye(4))
    with pytest.raises(TransformMissing, match="two unconnected trees"):
        tree.lookup("odom", "lidar")
    assert tree.find("odom", "lidar") is None


def test_bad_transforms_and_loops_are_refused():
    tree = vehicle_tree()
    sheared = np.eye(4)
    sheared[0, 1] = 0.2
    with pytest.raises(ValueError, match="not a rigid transform"):
        tree.set_static("base_link", "radar", sheared)
    with pytest.raises(ValueError, match="already an ancestor"):
        tree.set_static("camera_optical", "base_link", np.eye(4))
    with pytest.raises(ValueError, match="two different"):
        tree.add("lidar", "lidar", 0, np.eye(4))
