"""The synthetic sensor rig: street scenes, ray-cast LiDAR, rendered camera, ground truth, writers."""
