"""The node's TF listener part without DDS: TFMessages in (rosbags' messages; the reader is duck-typed), each
frame's rig out, with what it says: the missing pair (throttled) and when it is back, the file-vs-TF warning
once, the /diagnostics keys and message, the poses it hands on, and a new time line keeping /tf_static."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from epmf_ros.core.rig import rig_from_parameters
from epmf_ros.core.sync import Match, MatchedSet
from epmf_ros.core.tf_tree import invert
from epmf_ros.ros.tf_messages import Transform, make_tf_message

from .test_tf_extrinsics import FRONT, params
from .test_tf_tree import T_BASE_LIDAR, T_BASE_MOUNT, T_MOUNT_OPTICAL, rot

pytest.importorskip("rclpy")
MS = 1_000_000


class Log:
    def __init__(self):
        self.lines: list[tuple[str, str]] = []

    def info(self, line: str) -> None:
        self.lines.append(("info", line))

    def warning(self, line: str) -> None:
        self.lines.append(("warning", line))

    def said(self, words: str) -> int:
        return sum(words in line for _, line in self.lines)


def header(frame: str) -> SimpleNamespace:
    return SimpleNamespace(frame_id=frame, stamp=SimpleNamespace(sec=0, nanosec=0))


def matched(stamp: int) -> MatchedSet:
    cloud = SimpleNamespace(header=header("lidar"))
    info = SimpleNamespace(header=header("camera_optical"))
    image = SimpleNamespace(header=header("left_optical"))  # left sent no CameraInfo yet: its image's frame
    matches = {"front": Match(stamp, None, info), "left": Match(stamp, image, None)}
    return MatchedSet(stamp, (cloud, 0), matches, {"front": info, "left": None})


def tf(transforms: list[Transform]):
    from rosbags.typesys import Stores, get_typestore

    return make_tf_message(transforms, get_typestore(Stores.ROS2_JAZZY))


def listener(rig):
    from epmf_ros.ros.tf_listener import TFListener
    from epmf_ros.ros.throttle import Throttle

    log, poses = Log(), []
    part = TFListener(None, rig, Throttle(log), log, lambda stamp, pose: poses.append((stamp, pose)))
    return part, log, poses


def static_tree() -> list[Transform]:
    return [Transform("base_link", "lidar", 0, T_BASE_LIDAR),
            Transform("base_link", "mount", 0, T_BASE_MOUNT),
            Transform("mount", "camera_optical", 0, T_MOUNT_OPTICAL)]


def test_a_camera_missing_from_tf_is_left_out_said_and_back_from_the_frame_after_it_arrives():
    from diagnostic_msgs.msg import DiagnosticStatus

    from epmf_ros.ros.tf_listener import tf_health

    far = rot("x", 0.5) @ FRONT
    rig = rig_from_parameters(params(**{"camera.front.T_cam_lidar": far.ravel().tolist()}))
    part, log, _ = listener(rig)
    frame_rig, left_out = part.extrinsics(matched(0), rig)
    assert left_out == ("front", "left") and frame_rig.cameras == ()
    assert log.said("camera front: no transform camera_optical <- lidar in TF (frame 'camera_optical'") == 1
    part.on_tf(tf(static_tree()), static=True)
    frame_rig, left_out = part.extrinsics(matched(100 * MS), rig)
    assert left_out == ("left",)
    assert np.allclose(frame_rig.camera("front").T_cam_lidar, FRONT, atol=1e-9)
    assert log.said("camera front: transform camera_optical <- lidar found in TF: in use from this") == 1
    assert log.said("camera front: the rig's T_cam_lidar and TF's camera_optical <- lidar differ by ") == 1
    values = {"frames/degraded": 1}
    level, message = tf_health(part, values, DiagnosticStatus.WARN, "degraded frames (a camera silent)")
    assert level == DiagnosticStatus.WARN
    assert message == ("degraded frames (a camera silent); "
                       "no transform left_optical <- lidar (camera left) in TF")
    assert values["camera/front/tf_missing"] == ""
    assert values["camera/left/tf_missing"].startswith("left_optical <- lidar: frame 'left_optical' is")
    # later frames: no second comparison, no second warning within the throttle's period
    part.extrinsics(matched(200 * MS), rig)
    assert log.said("differ by") == 1 and log.said("no transform left_optical") == 1


def test_poses_from_tf_go_on_and_a_new_time_line_keeps_only_the_static_tree():
    rig = rig_from_parameters(params(**{"ego_motion.source": "tf"}))
    part, _, poses = listener(rig)
    part.on_tf(tf(static_tree()), static=True)
    moving = [Transform("odom", "base_link", stamp, rot("z", 1.0, (stamp / 1e8, 0.0, 0.0)))
              for stamp in (0, 10 * MS)]
    part.on_tf(tf(moving), static=False)
    assert [stamp for stamp, _ in poses] == [0, 10 * MS]
    assert np.allclose(poses[1][1], moving[1].T, atol=1e-12)
    part.reset(0)
    assert part.tree.find("odom", "base_link") is None
    kept = part.tree.lookup("camera_optical", "lidar")
    assert np.allclose(kept, invert(T_BASE_MOUNT @ T_MOUNT_OPTICAL) @ T_BASE_LIDAR)
    # a bad message is said and dropped; the tree stays as it was
    part.on_tf(tf([Transform("lidar", "base_link", 0, np.eye(4))]), static=True)  # a loop
    assert part.tree.parent("base_link") is None
