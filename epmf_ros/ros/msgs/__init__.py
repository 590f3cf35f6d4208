"""ROS messages <-> numpy; duck-typed, so rclpy messages and messages read by rosbags go through the same
code."""
