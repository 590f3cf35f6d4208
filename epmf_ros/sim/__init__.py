"""The synthetic sensor rig: procedural street scenes, ray-cast LiDAR, rendered cameras, and writers for
SemanticKITTI-layout dataset folders and rosbag2 files with ground truth. No ROS import here: the bag writer
lives in epmf_ros.ros.sim_bag."""

# Bags carry the ground truth as a PointCloud2 on `<lidar topic>` + this suffix, with a `label` field
# (uint32 raw SemanticKITTI ids, instance in the upper 16 bits), index-aligned with the LiDAR cloud of the
# same stamp.
GT_TOPIC_SUFFIX = "/ground_truth"


def ground_truth_topic(lidar_topic: str) -> str:
    return lidar_topic.rstrip("/") + GT_TOPIC_SUFFIX
