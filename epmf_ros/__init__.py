"""EPMF camera-LiDAR fusion segmentation for ROS 2 (see DESIGN in the repository)."""

__version__ = "0.1.0"
