"""base: what every layer may use: the one exception type, output-path checks, NAME=VALUE settings, image
files, the cores of this process and worker processes.

Imports nothing else of epmf_ros, and never rclpy, rosbags or torch.
"""
