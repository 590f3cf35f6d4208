"""The smallest real model under a given contract, for benchmarks of the host's share of a frame and for
tests of the stages around the engine: a true ONNX file with the engine's inputs, outputs and metadata
(format 3: one view a call), whose graph labels each pixel with the argmax of its eight input channels (the
five LiDAR and the three camera ones) and gives their maximum as its confidence. Its inference costs
little more than copying the tensors, so what a benchmark times beside it is the host's work; it knows
nothing of any class, so its labels say nothing of accuracy. onnx is imported only here, when one is made.
"""

from __future__ import annotations

from pathlib import Path

from epmf_ros.core.model_info import METADATA_KEY, ModelInfo

OPSET = 17


def contract_model(path: Path, info: ModelInfo) -> Path:
    """Write the argmax model with `info`'s metadata (classes, normalisation, contract) to `path`."""
    from onnx import TensorProto, helper, save

    lidar = helper.make_tensor_value_info("lidar", TensorProto.FLOAT, [1, 5, None, None])
    rgb = helper.make_tensor_value_info("rgb", TensorProto.FLOAT, [1, 3, None, None])
    pixel = helper.make_tensor_value_info("pixel", TensorProto.INT64, [None])
    shape = helper.make_tensor("shape", TensorProto.INT64, [2], [8, -1])
    nodes = [helper.make_node("Concat", ["lidar", "rgb"], ["both"], axis=1),
             helper.make_node("Reshape", ["both", "shape"], ["scores"]),
             helper.make_node("ArgMax", ["scores"], ["arg"], axis=0, keepdims=0),
             helper.make_node("ReduceMax", ["scores"], ["top"], keepdims=0, axes=[0]),
             helper.make_node("Gather", ["arg", "pixel"], ["label"]),
             helper.make_node("Gather", ["top", "pixel"], ["confidence"])]
    outputs = [helper.make_tensor_value_info("label", TensorProto.INT64, [None]),
               helper.make_tensor_value_info("confidence", TensorProto.FLOAT, [None])]
    graph = helper.make_graph(nodes, "contract_argmax", [lidar, rgb, pixel], outputs, [shape])
    proto = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])
    proto.ir_version = 8
    entry = proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, info.to_json()
    save(proto, str(path))
    return path
