"""core: what a frame flows through, from sensor arrays to per-point labels (numpy, OpenCV, ONNX Runtime, and
onnx to build the engine's own preparation graph), and the facts it needs (the rig, the model's input
contract, label sets, time). The rig is a package of its own, `rig/`, read against the table in
`rig_params.py`; `geometry/` is Eq. (1) and CAC; `fusion/` is the pipeline from a Frame to per-point labels,
one step a module (points, view rules, resize, view inputs, inference, merge, the pipeline itself).

Imports base only. Never rclpy, rosbags or torch: the node, the evaluator and training all call into it.
"""
