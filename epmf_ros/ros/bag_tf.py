"""A bag's /tf_static and /tf read for a rig that takes its extrinsics or ego poses from TF, so that
`epmf eval` and `epmf segment` fuse a TF rig's frames as the node does (ros/tf_listener.py): the same lookups
(core.tf_extrinsics) at the cloud's stamp, a camera without its transform left out of that frame, the
vehicle's poses from /tf into the synchroniser.

Messages are taken in bag order, so a frame is assembled with what TF had published by the time the
synchroniser let it go, as on the car.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.rig import Rig
from epmf_ros.core.sync import MatchedSet
from epmf_ros.core.tf_extrinsics import ego_poses, look_up, rig_with
from epmf_ros.core.tf_tree import TFTree
from epmf_ros.ros.tf_listener import header_frames, missing_consequence
from epmf_ros.ros.tf_messages import TF_STATIC_TOPIC, TF_TOPICS, TFMESSAGE, feed


class BagTF:
    """The TF tree of one bag as it is read; `topics` are the TF topics it wants (none for a YAML rig)."""

    def __init__(self, path: Path, rig: Rig, bag_topics: dict[str, Any]) -> None:
        self.path, self.rig, self.tree = path, rig, TFTree()
        self.topics = {topic for topic in TF_TOPICS if rig.uses_tf and topic in bag_topics
                       and bag_topics[topic].msgtype == TFMESSAGE}
        self.said: set[str] = set()  # cameras whose missing transform was said

    @property
    def poses(self) -> bool:
        """The bag's /tf gives the ego poses (ego_motion.source tf)."""
        return self.rig.ego_source == "tf" and "/tf" in self.topics

    def add(self, topic: str, msg: Any) -> list[tuple[int, np.ndarray]]:
        """A TFMessage into the tree (InputError for a bad one); the vehicle poses it gives (stamp, pose)."""
        static = topic == TF_STATIC_TOPIC
        transforms = feed(self.tree, msg, static, f"{self.path}: {topic}")
        if static or not self.poses:
            return []
        rig = self.rig
        return ego_poses(self.tree, [(t.child, t.stamp_ns) for t in transforms], rig.ego_fixed_frame,
                         rig.ego_base_frame)

    def frame_rig(self, matched: MatchedSet, on_skip: Callable[[str], None]) -> tuple[Rig, tuple[str, ...]]:
        """The rig for this frame (TF cameras with their looked-up T_cam_lidar) and the cameras left out; a
        camera's first missing transform is said through `on_skip`."""
        if not self.rig.uses_tf:
            return self.rig, ()
        frame = str(matched.cloud.header.frame_id)
        lookups = look_up(self.tree, self.rig, frame, header_frames(matched), matched.stamp_ns)
        for name, found in lookups.items():
            if found.T is None and name not in self.said:
                self.said.add(name)
                on_skip(f"{self.path}: frame at {matched.stamp_ns / NS_PER_S:.6f} s: {found.subject}: no "
                        f"transform {found.pair} in TF ({found.reason}): {missing_consequence(found)}")
        return rig_with(self.rig, lookups)
