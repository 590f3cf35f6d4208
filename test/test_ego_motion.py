"""Ego-motion compensation: pose interpolation, the devkit's chain through the world frame, and the
synchroniser carrying poses at each sensor's stamp."""

import numpy as np

from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.ego_motion import PoseBuffer, compensated, interpolate, matrix_quaternion, pose_matrix
from epmf_ros.core.sync import ApproximateSync


def yaw_pose(x: float, yaw_deg: float) -> np.ndarray:
    half = np.radians(yaw_deg) / 2
    return pose_matrix([x, 0.5 * x, 0.0], [0.0, 0.0, np.sin(half), np.cos(half)])


def test_quaternion_round_trips_for_rotations_of_every_kind():
    rng = np.random.default_rng(0)
    for q in [*rng.normal(size=(50, 4)), [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]:
        q = np.array(q, dtype=float) / np.linalg.norm(q)
        q = q if q[3] >= 0 else -q
        assert np.allclose(matrix_quaternion(pose_matrix([0, 0, 0], q)[:3, :3]), q, atol=1e-9)


def test_interpolation_halfway_halves_translation_and_yaw():
    mid = interpolate(yaw_pose(0, 0), yaw_pose(2, 40), 0.5)
    assert np.allclose(mid, yaw_pose(1, 20), atol=1e-9)


def test_buffer_is_exact_at_stamps_interpolates_between_and_refuses_outside():
    buffer = PoseBuffer()
    buffer.add(100, yaw_pose(0, 0))
    buffer.add(300, yaw_pose(2, 10))
    assert np.array_equal(buffer.at(300), yaw_pose(2, 10))
    assert np.allclose(buffer.at(200), yaw_pose(1, 5), atol=1e-9)
    assert buffer.at(50) is None and buffer.at(301) is None


def test_compensation_is_the_chain_through_the_world_frame():
    rng = np.random.default_rng(1)
    lidar_to_ego = pose_matrix(rng.normal(size=3), rng.normal(size=4))
    cam_to_ego = pose_matrix(rng.normal(size=3), rng.normal(size=4))
    pose_lidar, pose_cam = yaw_pose(10, 3), yaw_pose(10.8, 4)
    static = np.linalg.inv(cam_to_ego) @ lidar_to_ego
    chain = np.linalg.inv(cam_to_ego) @ np.linalg.inv(pose_cam) @ pose_lidar @ lidar_to_ego  # the devkit's order
    assert np.allclose(compensated(static, lidar_to_ego, pose_lidar, pose_cam), chain, atol=1e-12)
    # a world point seen by both sensors lands on the same camera-frame coordinates
    world = np.array([20.0, 3.0, 1.0, 1.0])
    in_lidar = np.linalg.inv(pose_lidar @ lidar_to_ego) @ world
    in_cam = np.linalg.inv(pose_cam @ cam_to_ego) @ world
    assert np.allclose(compensated(static, lidar_to_ego, pose_lidar, pose_cam) @ in_lidar, in_cam)
    assert np.allclose(compensated(static, lidar_to_ego, pose_lidar, pose_lidar), static)


def test_sync_waits_for_poses_and_gives_them_at_each_stamp():
    sync = ApproximateSync(["cam"], slop=0.05, camera_timeout=0.5, ego_motion=True)
    t = 10 * NS_PER_S
    sync.add_pose(t - NS_PER_S // 10, yaw_pose(0, 0))
    assert sync.add_cloud(t, "cloud") == []
    assert sync.add_image("cam", t + 30_000_000, "image") == []  # no pose at or after t + slop yet
    out = sync.add_pose(t + NS_PER_S // 10, yaw_pose(2, 0))
    assert len(out) == 1
    matched = out[0]
    assert np.allclose(matched.lidar_pose, yaw_pose(1, 0), atol=1e-9)
    assert np.allclose(matched.camera_poses["cam"], yaw_pose(1.3, 0), atol=1e-9)


def test_sync_without_poses_times_out_and_gives_none():
    sync = ApproximateSync(["cam"], slop=0.05, camera_timeout=0.5, ego_motion=True)
    sync.add_cloud(NS_PER_S, "cloud")
    sync.add_image("cam", NS_PER_S, "image")
    out = sync.add_image("cam", 2 * NS_PER_S, "later")
    assert len(out) == 1 and out[0].lidar_pose is None and out[0].camera_poses == {"cam": None}


def test_sync_without_ego_motion_ignores_poses():
    sync = ApproximateSync(["cam"])
    assert sync.add_pose(NS_PER_S, yaw_pose(0, 0)) == []
    sync.add_cloud(NS_PER_S, "cloud")
    out = sync.add_image("cam", NS_PER_S, "image")
    assert len(out) == 1 and out[0].lidar_pose is None


def test_poses_running_ahead_do_not_time_out_a_camera():
    sync = ApproximateSync(["cam"], slop=0.03, camera_timeout=0.4, ego_motion=True)
    sync.add_image("cam", 0, "old")
    sync.add_pose(NS_PER_S + NS_PER_S // 10, yaw_pose(1, 0))  # localisation 100 ms ahead of the sweep to come
    assert sync.add_cloud(NS_PER_S, "cloud") == []  # the camera was silent, but the sensors' time has not passed
    (matched,) = sync.add_image("cam", NS_PER_S + 5_000_000, "image")
    assert matched.matches["cam"].image == "image"
