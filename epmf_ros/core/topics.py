"""Topic conventions shared by the simulator, the dataset converters, the evaluator and the node.

Ground truth: a PointCloud2 on `<lidar topic>/ground_truth` with fields x, y, z (float32) and `label` (uint32:
the dataset's raw id; SemanticKITTI packs the instance id in the upper 16 bits), index-aligned with the LiDAR
cloud that has the same header stamp.

Ego motion: a nav_msgs/Odometry on `EGO_POSE_TOPIC` (the rig's `ego_motion.topic`), the pose of the vehicle
frame in a fixed world frame, at (or around) every sensor's stamp.
"""

from __future__ import annotations

GT_TOPIC_SUFFIX = "/ground_truth"
EGO_POSE_TOPIC = "/ego_pose"


def ground_truth_topic(lidar_topic: str) -> str:
    return lidar_topic.rstrip("/") + GT_TOPIC_SUFFIX
