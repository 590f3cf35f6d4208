"""The node's TF listener: /tf_static and /tf into core's TFTree, each TF camera's extrinsic looked up per
frame, and the vehicle's poses from /tf for ego-motion compensation (rig `extrinsics: tf`,
`ego_motion.source: tf`).

Subscribed as tf2's TransformListener subscribes: /tf_static reliable and transient local (a node started
after the publisher still gets the latched tree), /tf reliable and volatile, depth 100 each. Callbacks run on
the executor thread, the lookups on the worker's: the tree is held under a lock.

A camera whose transform is not in the tree yet (or no longer: a dynamic edge past its bounded age) is left
out of that frame, which is served without it (degraded, as a silent camera's); the warning and the
/diagnostics key `camera/<name>/tf_missing` name the pair of frames and why, and the camera is back from the
first frame after its transform arrives. Where the file also gives the camera's T_cam_lidar, the first frame
that finds TF's compares the two and warns once past 1 cm or 0.1 deg (TF's is used).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.rig import Rig
from epmf_ros.core.sync import MatchedSet
from epmf_ros.core.tf_extrinsics import MOUNTING, Lookup, ego_poses, look_up, rig_with, yaml_tf_warning
from epmf_ros.core.tf_tree import TFTree
from epmf_ros.ros.parts import Part
from epmf_ros.ros.qos import overriding
from epmf_ros.ros.tf_messages import TF_STATIC_TOPIC, TF_TOPIC, feed
from epmf_ros.ros.throttle import Throttle

LISTENER_DEPTH = 100  # as tf2's StaticListenerQoS and DynamicListenerQoS


def listener_qos(static: bool) -> Any:
    """tf2's listener profiles: reliable, depth 100; /tf_static also transient local."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    durability = DurabilityPolicy.TRANSIENT_LOCAL if static else DurabilityPolicy.VOLATILE
    return QoSProfile(depth=LISTENER_DEPTH, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


def header_frames(matched: MatchedSet) -> dict[str, str]:
    """camera -> the frame its CameraInfo (else its matched image) is stamped in, where one came."""
    frames = {}
    for name, info in matched.infos.items():
        match = matched.matches.get(name)
        message = info if info is not None else (match.image if match is not None else None)
        frame = str(getattr(getattr(message, "header", None), "frame_id", "") or "")
        if frame:
            frames[name] = frame
    return frames


class TFListener(Part):
    """The TF tree of a configured node that uses TF; `extrinsics` is FrameTask's per-frame step and
    `on_pose` the intake's way in for poses (ego_motion.source tf)."""

    def __init__(self, node: Any, rig: Rig, throttle: Throttle, logger: Any,
                 on_pose: Callable[[int, np.ndarray], None]) -> None:
        self.node, self.rig, self.throttle, self.logger, self.on_pose = node, rig, throttle, logger, on_pose
        self.tree = TFTree()
        self.lock = threading.Lock()
        self.subscriptions: list[Any] = []
        self.missing: dict[str, Lookup] = {}  # camera -> its failed lookup, as of the last frame
        self.compared: set[str] = set()  # cameras whose file extrinsic was held against TF's

    def activate(self) -> None:
        """Subscribed to /tf_static (latched) and /tf."""
        from tf2_msgs.msg import TFMessage

        self.subscriptions = [  # overridable as every endpoint of the node (ros/qos.py)
            self.node.create_subscription(TFMessage, TF_STATIC_TOPIC, lambda msg: self.on_tf(msg, True),
                                          listener_qos(static=True), qos_overriding_options=overriding()),
            self.node.create_subscription(TFMessage, TF_TOPIC, lambda msg: self.on_tf(msg, False),
                                          listener_qos(static=False), qos_overriding_options=overriding()),
        ]

    def deactivate(self) -> None:
        for subscription in self.subscriptions:
            self.node.destroy_subscription(subscription)
        self.subscriptions = []

    def reset(self, now_ns: int) -> None:
        """Timed transforms from the old time line are forgotten; the static ones hold on any time line (a
        latched /tf_static is not sent again)."""
        with self.lock:
            self.tree.forget_timed()

    def apply(self, rig: Rig) -> None:
        self.rig = rig

    def on_tf(self, msg: Any, static: bool) -> None:
        """A TFMessage into the tree (a bad one warned and dropped); with ego poses from TF, the vehicle's
        pose at each stamp it moved goes to the synchroniser."""
        topic = TF_STATIC_TOPIC if static else TF_TOPIC
        try:
            with self.lock:
                transforms = feed(self.tree, msg, static, topic)
                rig = self.rig
                poses = [] if static or rig.ego_source != "tf" else ego_poses(
                    self.tree, [(t.child, t.stamp_ns) for t in transforms], rig.ego_fixed_frame,
                    rig.ego_base_frame)
        except InputError as error:
            self.throttle.warn(f"{error}: dropped")
            return
        for stamp, pose in poses:
            self.on_pose(stamp, pose)

    def extrinsics(self, matched: MatchedSet, rig: Rig) -> tuple[Rig, tuple[str, ...]]:
        """The rig for this frame, each TF camera's T_cam_lidar at the cloud's stamp; and the cameras left
        out for want of their transform (worker thread)."""
        msg, _ = matched.cloud
        with self.lock:
            lookups = look_up(self.tree, rig, str(msg.header.frame_id), header_frames(matched),
                              matched.stamp_ns)
        for found in lookups.values():
            self._said(rig, found)
        return rig_with(rig, lookups)

    def _said(self, rig: Rig, found: Lookup) -> None:
        """The warnings of one lookup: missing (throttled), back again, and the file-vs-TF comparison once."""
        name = found.name
        if found.T is None:
            self.missing[name] = found
            self.throttle.warn(f"{found.subject}: no transform {found.pair} in TF ({found.reason}): "
                               f"{missing_consequence(found)}")
            return
        if self.missing.pop(name, None) is not None:
            self.logger.info(f"{found.subject}: transform {found.pair} found in TF: in use from this frame")
        if name not in self.compared:
            self.compared.add(name)
            warning = yaml_tf_warning(rig, found)
            if warning:
                self.logger.warning(warning)

    def diagnostic_values(self) -> dict[str, str]:
        """`camera/<name>/tf_missing` of each TF camera (and `ego_motion/tf_missing` with the mounting from
        TF): the missing pair and why, empty when found."""
        missing, rig = dict(self.missing), self.rig
        values = {f"camera/{camera.name}/tf_missing": _words(missing.get(camera.name))
                  for camera in rig.cameras if camera.from_tf}
        if rig.ego_source == "tf" and not rig.ego_mounting_given:
            values["ego_motion/tf_missing"] = _words(missing.get(MOUNTING))
        return values

    def missing_words(self) -> str:
        """The missing transforms as words for /diagnostics' message; empty when none."""
        pairs = [f"{found.pair} ({found.subject})" for _, found in sorted(dict(self.missing).items())]
        return "no transform " + ", ".join(pairs) + " in TF" if pairs else ""


def tf_health(listener: TFListener, values: dict[str, Any], level: bytes, message: str) -> tuple[bytes, str]:
    """/diagnostics with the listener's keys added, and its missing pairs in the message (at least WARN)."""
    from diagnostic_msgs.msg import DiagnosticStatus

    values.update(listener.diagnostic_values())
    words = listener.missing_words()
    if not words:
        return level, message
    return max(level, DiagnosticStatus.WARN), words if message == "ok" else f"{message}; {words}"


def missing_consequence(found: Lookup) -> str:
    """What a missing transform does to the frames."""
    if found.name == MOUNTING:
        return "frames are not compensated for ego motion until it comes (or set ego_motion.T_ego_lidar)"
    return "frames are served without it"


def _words(found: Lookup | None) -> str:
    return "" if found is None else f"{found.pair}: {found.reason}"
