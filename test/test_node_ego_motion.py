"""The node with ego motion over real DDS: nav_msgs/Odometry poses on the rig's ego_motion.topic make each
camera's T_cam_lidar the one at its image's stamp, exactly as the pipeline computes it here."""

from __future__ import annotations

import os
import subprocess
import time
from dataclasses import replace

import numpy as np
import pytest

from epmf_ros.core.ego_motion import compensated, pose_matrix
from epmf_ros.core.frame import Frame
from epmf_ros.core.topics import EGO_POSE_TOPIC
from epmf_ros.ros.msgs.pointcloud import from_pointcloud2, make_header

from . import node_clients as nc
from . import ros_helpers as rh
from .conftest import REPO
from .test_node import MS, SEGMENTER, Stamps, Tester, export_small_model, warm_up

rclpy = pytest.importorskip("rclpy")

SPEED = 200.0  # m/s: the images (5 ms after the sweep) see the scene from a metre further on


def pose_at(stamp: int) -> np.ndarray:
    return pose_matrix([SPEED * (stamp % (10**12)) / 1e9, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])


def test_node_compensates_ego_motion_from_odometry(tmp_path):
    if not SEGMENTER.exists():
        pytest.skip(f"{SEGMENTER} not installed")
    from nav_msgs.msg import Odometry

    from epmf_ros.core.engine import Engine
    from epmf_ros.core.fusion import FusionPipeline
    from epmf_ros.core.rig import load_rig
    from epmf_ros.ros.msgs.odometry import make_odometry

    model = export_small_model(tmp_path / "small.onnx")
    rig_file = rh.write_rig(tmp_path, model.name, **{"ego_motion.topic": EGO_POSE_TOPIC})
    rig = load_rig(rig_file)
    pipeline = FusionPipeline(rig, Engine(rig.model_path, rig.providers, rig.threads, len(rig.classes)))
    domain = nc.random_domain(101, 200)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "FASTRTPS_DEFAULT_PROFILES_FILE": str(REPO / "config" / "fastdds_large_messages.xml")}
    log = tmp_path / "segmenter.log"
    with open(log, "w") as out:
        process = subprocess.Popen([str(SEGMENTER), "--ros-args", "--params-file", str(rig_file)],
                                   stdout=out, stderr=subprocess.STDOUT, env=env, cwd=REPO)
    tester = Tester(domain)
    poses = tester.node.create_publisher(Odometry, EGO_POSE_TOPIC, 50)
    try:
        if not tester.spin_until(tester.connected, 30) or not warm_up(tester, pipeline):
            pytest.fail(f"node did not come up; its log:\n{log.read_text()}")
        points, images = rh.points(5), {name: rh.image(5) for name in rh.CAMERAS}

        def frame(T: dict[str, np.ndarray]) -> np.ndarray:
            views = {c.name: c.view(images[c.name], rh.intrinsics(), 0) for c in rig.cameras}
            views = {name: replace(view, T_cam_lidar=T[name]) for name, view in views.items()}
            return pipeline(Frame(points=points, views=views)).labels

        for _ in range(3):
            stamp = Stamps.take(600)
            for at in (stamp - 50 * MS, stamp, stamp + 5 * MS, stamp + 100 * MS):
                poses.publish(make_odometry(pose_at(at), make_header(at, "map"), "lidar"))
            time.sleep(0.05)
            tester.publish_frame(stamp, points, images)
            if not tester.spin_until(lambda stamp=stamp: stamp in tester.labels, 5):
                continue
            labels = from_pointcloud2(tester.labels[stamp][1], extras=("label",)).extras["label"]
            moved = {c.name: compensated(c.T_cam_lidar, np.eye(4), pose_at(stamp), pose_at(stamp + 5 * MS))
                     for c in rig.cameras}
            want = frame(moved)
            if not np.array_equal(labels, want):
                continue  # DDS lost a pose or an image on a loaded machine: try a fresh stamp
            assert not np.array_equal(want, frame({c.name: c.T_cam_lidar for c in rig.cameras}))
            return
        pytest.fail(f"no compensated answer in 3 tries; node log:\n{log.read_text()}")
    finally:
        tester.close()
        process.terminate()
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()
