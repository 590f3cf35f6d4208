"""ros: everything that touches rclpy, ROS message types or rosbags, and nothing else.

Imports base, core, datasets and sim (sim_bag.py writes the simulator's frames as bags). `msgs/` converts
messages to and from numpy; `frames.py` turns matched messages into a Frame (the node and the bag reader).
The `segmenter` node is `node.py`, thin glue over its managed parts (`parts.py`, as rclpy's lifecycle
managed entities): `intake.py` (subscriptions, executor-thread callbacks, sync, StampGuard),
`frame_worker.py` (the bounded queue and the worker thread), `frame_task.py` (one frame: `frame_checks.py`,
the pipeline, publishing), `publishers.py` (labels, the class-filtered cloud and overlays; `outputs.py`
builds their messages, the input's layout kept), `qos.py` (every endpoint's QoS, overridable),
`diagnostics.py` (counts, recent history, /diagnostics), with `model.py` (the engine and pipeline),
`clock_watch.py` (sim time standing still, time jumps), `parameters.py` (the rig table as ROS parameters,
the live-set check), `startup.py` (the process's start and end) and `managed.py` (`segmenter_managed`).
"""
