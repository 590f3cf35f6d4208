"""nav_msgs/Odometry <-> a 4 x 4 vehicle pose (vehicle to world), duck-typed like pointcloud.py.

Only the pose is read (header.frame_id the fixed frame, child_frame_id the vehicle's); twist is left zero on
writing: ego-motion compensation needs poses at the sensors' stamps, not velocities.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.ego_motion import matrix_quaternion, pose_matrix

ODOMETRY = "nav_msgs/msg/Odometry"
TYPES = ("Point", "Pose", "PoseWithCovariance", "Quaternion", "Twist", "TwistWithCovariance", "Vector3")


def from_odometry(msg: Any, where: str = "Odometry") -> np.ndarray:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    values = np.array([p.x, p.y, p.z, q.x, q.y, q.z, q.w], dtype=np.float64)
    norm = float(np.linalg.norm(values[3:]))
    if not np.isfinite(values).all() or abs(norm - 1.0) > 1e-3:
        raise InputError(f"{where}: pose is not finite or its quaternion is not unit (norm {norm:.4f})")
    return pose_matrix(values[:3], values[3:])


def make_odometry(pose: np.ndarray, header: Any, child_frame_id: str, typestore: Any = None) -> Any:
    """An Odometry message (rclpy's, or the rosbags typestore's) carrying `pose` (4 x 4)."""
    return make_odometry_tq(pose[:3, 3], matrix_quaternion(pose[:3, :3]), header, child_frame_id, typestore)


def make_odometry_tq(translation: Any, quaternion_xyzw: Any, header: Any, child_frame_id: str,
                     typestore: Any = None) -> Any:
    """An Odometry message with this position and orientation (kept as given, so that a reader forms the
    very matrix the source's numbers give), zero twist and covariance."""
    if typestore is None:
        import geometry_msgs.msg as geometry
        from nav_msgs.msg import Odometry

        types = {name: getattr(geometry, name) for name in TYPES}
        covariance: Any = [0.0] * 36
    else:
        types = {name: typestore.types[f"geometry_msgs/msg/{name}"] for name in TYPES}
        Odometry = typestore.types[ODOMETRY]
        covariance = np.zeros(36)
    x, y, z = (float(v) for v in translation)
    qx, qy, qz, qw = (float(v) for v in quaternion_xyzw)
    zero = types["Vector3"](x=0.0, y=0.0, z=0.0)
    return Odometry(
        header=header, child_frame_id=child_frame_id,
        pose=types["PoseWithCovariance"](
            pose=types["Pose"](position=types["Point"](x=x, y=y, z=z),
                               orientation=types["Quaternion"](x=qx, y=qy, z=qz, w=qw)),
            covariance=covariance),
        twist=types["TwistWithCovariance"](
            twist=types["Twist"](linear=zero, angular=zero),
            covariance=covariance,
        ),
    )
