"""tf2_msgs/msg/TFMessage <-> the transforms of core.tf_tree, duck-typed for rclpy and rosbags alike.

A geometry_msgs/TransformStamped with header.frame_id = parent and child_frame_id = child carries
T_parent_child (the child's pose in the parent's frame) as a translation and a unit quaternion. `/tf_static`
holds the rig's fixed transforms and is published with transient-local durability, so that a node started
later still receives them (as robot_state_publisher, static_transform_publisher and `ros2 bag play` do);
`/tf` holds the timed ones (odometry: odom -> base_link).

rclpy's TFMessage is tf2_msgs' own where a distro provides it, otherwise the one the set-up builds from its
definition (interfaces/tf2_msgs, `make` step TF2_STAMP); rosbags' Jazzy type store has it for bags.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.ego_motion import matrix_quaternion, pose_matrix
from epmf_ros.core.tf_tree import TFTree, invert
from epmf_ros.ros.msgs.pointcloud import make_header, stamp_ns

TFMESSAGE = "tf2_msgs/msg/TFMessage"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
TF_TOPICS = (TF_TOPIC, TF_STATIC_TOPIC)


class Transform(NamedTuple):
    parent: str
    child: str
    stamp_ns: int
    T: np.ndarray  # 4 x 4, T_parent_child


def _types(typestore: Any) -> tuple[Any, Any, Any, Any, Any]:
    if typestore is None:
        from geometry_msgs.msg import Quaternion, TransformStamped, Vector3
        from geometry_msgs.msg import Transform as TransformMsg
        from tf2_msgs.msg import TFMessage

        return TFMessage, TransformStamped, TransformMsg, Vector3, Quaternion
    names = ("tf2_msgs/msg/TFMessage", "geometry_msgs/msg/TransformStamped", "geometry_msgs/msg/Transform",
             "geometry_msgs/msg/Vector3", "geometry_msgs/msg/Quaternion")
    return tuple(typestore.types[name] for name in names)  # type: ignore[return-value]


def make_transform_stamped(parent: str, child: str, stamp: int, translation: Sequence[float],
                           quaternion_xyzw: Sequence[float], typestore: Any = None) -> Any:
    """A TransformStamped with this translation and quaternion, kept as given (no re-derivation)."""
    _, TransformStamped, TransformMsg, Vector3, Quaternion = _types(typestore)
    x, y, z = (float(v) for v in translation)
    qx, qy, qz, qw = (float(v) for v in quaternion_xyzw)
    return TransformStamped(header=make_header(stamp, parent, typestore), child_frame_id=child,
                            transform=TransformMsg(translation=Vector3(x=x, y=y, z=z),
                                                   rotation=Quaternion(x=qx, y=qy, z=qz, w=qw)))


def make_tf_message(transforms: Iterable[Transform], typestore: Any = None) -> Any:
    """A TFMessage (rclpy's, or the rosbags typestore's) holding these transforms."""
    stamped = [make_transform_stamped(t.parent, t.child, t.stamp_ns, t.T[:3, 3],
                                      matrix_quaternion(t.T[:3, :3]), typestore) for t in transforms]
    return tf_message(stamped, typestore)


def tf_message(stamped: list[Any], typestore: Any = None) -> Any:
    """A TFMessage of TransformStamped messages made with make_transform_stamped."""
    return _types(typestore)[0](transforms=stamped)


def from_tf_message(msg: Any, where: str = "TFMessage") -> list[Transform]:
    """The transforms of a TFMessage; a non-finite value, a quaternion far from unit or a nameless frame is an
    InputError naming the pair."""
    out = []
    for stamped in msg.transforms:
        parent, child = str(stamped.header.frame_id), str(stamped.child_frame_id)
        t, q = stamped.transform.translation, stamped.transform.rotation
        values = np.array([t.x, t.y, t.z, q.x, q.y, q.z, q.w], dtype=np.float64)
        norm = float(np.linalg.norm(values[3:]))
        if not parent or not child:
            raise InputError(f"{where}: a transform without a frame name ({parent!r} -> {child!r})")
        if not np.isfinite(values).all() or abs(norm - 1.0) > 1e-3:
            raise InputError(f"{where}: {parent} -> {child}: not finite, or quaternion norm {norm:.4f}")
        out.append(Transform(parent, child, stamp_ns(stamped.header), pose_matrix(values[:3], values[3:])))
    return out


def feed(tree: TFTree, msg: Any, static: bool, where: str = "TFMessage") -> list[Transform]:
    """Put a /tf (static=False) or /tf_static message's transforms into `tree`; returns them."""
    transforms = from_tf_message(msg, where)
    for t in transforms:
        try:
            if static:
                tree.set_static(t.parent, t.child, t.T)
            else:
                tree.add(t.parent, t.child, t.stamp_ns, t.T)
        except ValueError as error:
            raise InputError(f"{where}: {error}") from None
    return transforms


def rig_static_transforms(rig: Any, stamp: int, base_frame: str | None = None,
                          T_base_lidar: np.ndarray | None = None,
                          T_base_cameras: dict[str, np.ndarray] | None = None) -> list[Transform]:
    """A rig's fixed transforms for /tf_static: LiDAR and camera frames (each camera's frame is its name, as
    its CameraInfo's header.frame_id), under the vehicle's frame where it is known (`base_frame` with the
    LiDAR's mounting, and each camera's own mounting where the source gives one), else under the LiDAR's.
    A camera hangs as T_parent_cam = T_parent_lidar . T_cam_lidar^-1."""
    cameras = T_base_cameras or {}
    if base_frame is None:
        return [Transform(rig.lidar_frame, c.name, stamp, invert(c.T_cam_lidar)) for c in rig.cameras]
    T_lidar = np.eye(4) if T_base_lidar is None else T_base_lidar
    out = [Transform(base_frame, rig.lidar_frame, stamp, T_lidar)]
    for camera in rig.cameras:
        T = cameras.get(camera.name)
        T = T_lidar @ invert(camera.T_cam_lidar) if T is None else T
        out.append(Transform(base_frame, camera.name, stamp, T))
    return out


def static_qos() -> Any:
    """rclpy QoS of /tf_static: reliable, transient local, depth 1 (tf2's StaticBroadcasterQoS)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
