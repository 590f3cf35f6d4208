# The transforms of one /tf or /tf_static publication: each names its parent (header.frame_id) and child
# (child_frame_id) frames and is stamped with the time it holds at.
geometry_msgs/TransformStamped[] transforms
