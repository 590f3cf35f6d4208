"""Everything that touches rclpy, ROS message types or rosbags, and nothing else."""
