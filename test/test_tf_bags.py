"""Bags carry the TF tree (issue 32): `epmf convert` and `epmf sim bag` write /tf_static (tf2_msgs/TFMessage,
read here with rosbags alone) whose chains give each camera's T_cam_lidar, CameraInfo frame ids name its
frames, nuScenes' ego poses also go on /tf; `epmf play` latches /tf_static for a subscriber that comes
late."""

from __future__ import annotations

import os
import random
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from epmf_ros.core.rig import load_rig
from epmf_ros.core.tf_tree import TFTree
from epmf_ros.datasets import nuscenes as nus
from epmf_ros.ros.tf_messages import feed
from epmf_ros.tools.cli import main

from .conftest import CONFIG, REPO
from .dataset_fixtures import write_kitti_sequence, write_nuscenes


def bag_messages(bag: Path) -> dict[str, list[tuple[int, object]]]:
    """topic -> [(record time, message)], read with rosbags and its own Jazzy type store."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types.get("/tf_static") == "tf2_msgs/msg/TFMessage"
        for connection, stamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append((stamp, reader.deserialize(raw, connection.msgtype)))
    return out


def static_tree(topics: dict) -> TFTree:
    tree = TFTree()
    (first, msg), = topics["/tf_static"]
    assert first <= min(stamp for messages in topics.values() for stamp, _ in messages)  # before the sensors
    feed(tree, msg, static=True)
    return tree


def test_a_semantickitti_bag_holds_lidar_to_camera_on_tf_static(tmp_path):
    seq = write_kitti_sequence(tmp_path / "08", frames=2)
    out = tmp_path / "bag"
    assert main(["convert", "semantickitti", str(seq), "--out", str(out), "--images", "image_2", "image_3",
                 "--no-progress"]) == 0
    topics, rig = bag_messages(out), load_rig(out / "rig.yaml")
    tree = static_tree(topics)
    for camera in rig.cameras:
        assert tree.parent(camera.name) == "velo_link"
        assert np.allclose(tree.lookup(camera.name, "velo_link"), camera.T_cam_lidar, atol=1e-9)
        assert {msg.header.frame_id for _, msg in topics[camera.info_topic]} == {camera.name}
    assert {msg.header.frame_id for _, msg in topics[rig.lidar_topic]} == {"velo_link"}


def test_a_nuscenes_bag_holds_the_vehicle_frame_and_the_ego_poses_on_tf(tmp_path):
    root = write_nuscenes(tmp_path / "nus", samples=2, sweeps=1, speed=10.0)
    out = tmp_path / "bag"
    assert main(["convert", "nuscenes", "--dataroot", str(root), "--scene", "scene-0001", "--out", str(out),
                 "--sweeps", "--no-progress"]) == 0
    topics, rig = bag_messages(out), load_rig(out / "rig.yaml")
    tree = static_tree(topics)
    assert tree.parent(nus.LIDAR) == "base_link"
    assert np.allclose(tree.lookup("base_link", nus.LIDAR), rig.T_ego_lidar, atol=1e-12)
    for camera in rig.cameras:
        assert tree.parent(camera.name) == "base_link"
        assert np.allclose(tree.lookup(camera.name, nus.LIDAR), camera.T_cam_lidar, atol=1e-12)
    poses = {stamp: msg.pose.pose for stamp, msg in topics[rig.ego_topic]}
    assert len(topics["/tf"]) == len(poses) > 2
    for stamp, msg in topics["/tf"]:
        (t,) = msg.transforms
        assert (t.header.frame_id, t.child_frame_id) == ("odom", "base_link")
        assert t.header.stamp.sec * 10**9 + t.header.stamp.nanosec == stamp
        pose = poses[stamp]
        p, q, o = t.transform.translation, t.transform.rotation, pose.orientation
        assert [p.x, p.y, p.z] == [pose.position.x, pose.position.y, pose.position.z]
        assert [q.x, q.y, q.z, q.w] == [o.x, o.y, o.z, o.w]  # the same numbers: the same matrix
    assert {msg.child_frame_id for _, msg in topics[rig.ego_topic]} == {"base_link"}


def test_a_sim_bag_holds_its_rig_on_tf_static_and_the_rig_comes_back_from_it(tmp_path, capsys):
    out = tmp_path / "bag"
    assert main(["sim", "bag", "--rig", str(CONFIG / "synthetic.yaml"), "--frames", "1", "--seed", "3",
                 "--out", str(out), "--no-progress"]) == 0
    shipped = load_rig(CONFIG / "synthetic.yaml")
    tree = static_tree(bag_messages(out))
    assert main(["rig", "from-bag", str(out), "--out", str(tmp_path / "rig.yaml"), "--no-progress"]) == 0
    made = load_rig(tmp_path / "rig.yaml")
    assert set(made.camera_names) == set(shipped.camera_names)
    for camera in shipped.cameras:
        assert np.allclose(tree.lookup(camera.name, shipped.lidar_frame), camera.T_cam_lidar, atol=1e-9)
        assert np.allclose(made.camera(camera.name).T_cam_lidar, camera.T_cam_lidar, rtol=0, atol=1e-9)
        assert np.array_equal(made.camera(camera.name).intrinsics.K, camera.intrinsics.K)
    # `epmf eval` takes the generated rig as it is, on the bag it came from
    model = REPO / "models" / "epmf_synthetic.onnx"
    assert main(["eval", "--bag", str(out), "--rig", str(tmp_path / "rig.yaml"), "--model", str(model),
                 "--report", str(tmp_path / "report"), "--no-progress"]) == 0
    assert (tmp_path / "report" / "report.json").is_file()


LATE_LISTENER = """
import time
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile
from tf2_msgs.msg import TFMessage
rclpy.init()
node = rclpy.create_node("late_tf_listener")
got = []
node.create_subscription(TFMessage, "/tf_static", got.append, QoSProfile(depth=1,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL))
end = time.monotonic() + 30
while not got and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
print("static", sorted(t.child_frame_id for m in got for t in m.transforms), flush=True)
"""


def test_play_latches_tf_static_for_a_subscriber_that_comes_after_it_was_sent(tmp_path):
    seq = write_kitti_sequence(tmp_path / "08", frames=80, points=100)
    bag = tmp_path / "bag"
    assert main(["convert", "semantickitti", str(seq), "--out", str(bag), "--no-progress"]) == 0
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(1, 100)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    player = subprocess.Popen([sys.executable, "-m", "epmf_ros.tools.cli", "play", str(bag), "--rate", "1",
                               "--wait-for-subscribers", "0.1", "--delay", "0"], cwd=REPO, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in player.stdout:  # no subscriber came in 0.1 s: the bag's first message goes out now
            if "no subscriber on" in line:
                break
        time.sleep(1.0)  # /tf_static, the bag's first message, went out when nobody listened
        assert player.poll() is None, player.communicate()
        late = subprocess.run([sys.executable, "-c", LATE_LISTENER], env=env, capture_output=True, text=True,
                              timeout=60)
    finally:
        player.kill()
        player.communicate()
    assert "static ['image_2']" in late.stdout, late.stdout + late.stderr
