"""The synthetic sensor rig: procedural street scenes, ray-cast LiDAR, rendered cameras, and writers for
SemanticKITTI-layout dataset folders and rosbag2 files with ground truth.

    epmf sim dataset --rig config/synthetic.yaml --frames 100 --seed 0 --out data/sim   # training / eval
    epmf sim bag --frames 50 --seed 0 --out bags/sim --storage mcap                      # replay, evaluator
    epmf sim preview --seed 3 --out preview.png                                          # judge a scene
    epmf sim stats --frames 100 --seed 0                 # class mix, lidar.normalization values for the rig

The LiDAR beam model is a simulator option (--lidar hdl64e | hdl32e, --azimuth-steps, --max-range, ...):
rig files hold only what the node reads. No ROS import here: the bag writer is epmf_ros.ros.sim_bag.
"""

# Ground-truth convention of simulated bags: a PointCloud2 on `<lidar topic>` + this suffix with fields
# x, y, z (float32) and `label` (uint32: raw SemanticKITTI id, instance id in the upper 16 bits),
# index-aligned with the LiDAR cloud that has the same header stamp.
GT_TOPIC_SUFFIX = "/ground_truth"


def ground_truth_topic(lidar_topic: str) -> str:
    return lidar_topic.rstrip("/") + GT_TOPIC_SUFFIX
