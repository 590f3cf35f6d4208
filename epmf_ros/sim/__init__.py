"""The synthetic sensor rig: procedural street scenes, ray-cast LiDAR, rendered cameras, and writers for
SemanticKITTI-layout dataset folders and rosbag2 files with ground truth.

    epmf sim dataset --rig config/synthetic.yaml --frames 100 --seed 0 --out data/sim   # training / eval
    epmf sim bag --frames 50 --seed 0 --out bags/sim --storage mcap                      # replay, evaluator
    epmf sim preview --seed 3 --out preview.png                                          # judge a scene
    epmf sim stats --frames 100 --seed 0                 # class mix, lidar.normalization values for the rig

The LiDAR beam model is a simulator option (--lidar hdl64e | hdl32e, --azimuth-steps, --max-range, ...):
rig files hold only what the node reads. No ROS import here: the bag writer is epmf_ros.ros.sim_bag.
"""
