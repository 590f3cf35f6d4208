"""A moving ego whose cameras expose after the sweep: the compensated transform puts the LiDAR points back on
the objects the images show, directly and through a simulated bag with ego poses."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from epmf_ros.core.ego_motion import compensated
from epmf_ros.core.geometry import project_points
from epmf_ros.core.topics import EGO_POSE_TOPIC
from epmf_ros.sim.simulate import Simulator

from .test_sim import SMALL_LIDAR, small_rig

DELAY_NS = 40_000_000  # under half the 100 ms frame period, so the nearest image is the own frame's


def on_their_objects(frame, T: np.ndarray, rig) -> float:
    """Share of the points inside the image whose label is the rendered label of their pixel."""
    camera = rig.cameras[0]
    render = frame.cameras[camera.name]
    p = project_points(frame.scan.points[:, :3], T, camera.intrinsics)
    h, w = render.labels.shape
    inside = p.in_front & (p.u >= 0) & (p.u < w) & (p.v >= 0) & (p.v < h)
    rows, cols = p.v[inside].astype(int), p.u[inside].astype(int)
    near = p.depth[inside] < 25  # where a metre of travel moves a point by pixels
    seen = render.labels[rows, cols] & 0xFFFF
    return float(np.mean(seen[near] == (frame.scan.labels[inside][near] & 0xFFFF)))


@pytest.mark.parametrize("speed", [10.0, 20.0])
def test_compensation_puts_points_back_on_their_objects(speed):
    rig = small_rig(0.5)
    # one instant per sweep: the delay is the only time between the LiDAR and the camera
    moving = Simulator(rig, seed=5, lidar=SMALL_LIDAR, frames_per_scene=4, speed=speed,
                       camera_delay_ns=DELAY_NS, instant_sweep=True)
    frame = moving.frame(2)
    assert frame.camera_stamp_ns == frame.stamp_ns + DELAY_NS
    assert frame.camera_pose[0, 3] - frame.pose[0, 3] == pytest.approx(speed * 0.04)
    static = rig.cameras[0].T_cam_lidar
    fixed = on_their_objects(frame, static, rig)
    fixed_up = on_their_objects(frame, compensated(static, np.eye(4), frame.pose, frame.camera_pose), rig)
    still = on_their_objects(Simulator(rig, seed=5, lidar=SMALL_LIDAR, frames_per_scene=4, speed=speed,
                                       instant_sweep=True).frame(2), static, rig)
    # 0.4 or 0.8 m of travel puts several % of the near points on other objects, about 0.4 % per m/s (measured
    # gains 4.15 % at 10 m/s, 8.98 % at 20 m/s, of 8318 near points). The bound, 0.3 % per m/s, keeps ~100
    # points of margin: the old fixed 0.04 left 12 at 10 m/s, which another processor's frame could eat.
    assert fixed_up > fixed + 0.003 * speed
    # back to what a standing car sees, less the little parallax of the moved viewpoint (occlusions)
    assert fixed_up == pytest.approx(still, abs=0.02)


def test_simulated_bag_with_ego_poses_replays_compensated_transforms(tmp_path):
    from epmf_ros.ros.bags import read_frames
    from epmf_ros.ros.sim_bag import write_sim_bag

    rig = small_rig(0.25)
    sim = Simulator(rig, seed=1, lidar=SMALL_LIDAR, frames_per_scene=3, speed=20.0, camera_delay_ns=DELAY_NS)
    write_sim_bag(tmp_path / "bag", sim, range(3), progress=False)
    frames = [sim.frame(i) for i in range(3)]
    replayed = list(read_frames(tmp_path / "bag", replace(rig, ego_topic=EGO_POSE_TOPIC)))
    uncompensated = list(read_frames(tmp_path / "bag", rig))
    assert len(replayed) == 3
    for item, plain, frame in zip(replayed, uncompensated, frames, strict=True):
        view = item.frame.views[rig.cameras[0].name]
        if view.image is None:
            continue  # the simulated bag loses an image now and then
        assert view.stamp_ns == frame.stamp_ns + DELAY_NS
        expected = compensated(rig.cameras[0].T_cam_lidar, np.eye(4), frame.pose, frame.camera_pose)
        assert np.allclose(view.T_cam_lidar, expected, atol=1e-9)
        assert np.array_equal(plain.frame.views[rig.cameras[0].name].T_cam_lidar, rig.cameras[0].T_cam_lidar)
