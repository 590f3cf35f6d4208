"""A real ONNX model file with the engine's inputs, outputs and metadata, made without torch."""

from __future__ import annotations

from pathlib import Path

from onnx import TensorProto, helper, save

from epmf_ros.core.model_info import METADATA_KEY, ModelInfo

CLASSES = ("unlabelled", "car", "road", "building")


def tiny_model(path: Path) -> Path:
    """A real model file with the engine's inputs, outputs and metadata: each pixel's label is the argmax
    of the first four LiDAR channels there, its confidence their maximum (no torch needed)."""
    lidar = helper.make_tensor_value_info("lidar", TensorProto.FLOAT, [1, 5, None, None])
    rgb = helper.make_tensor_value_info("rgb", TensorProto.FLOAT, [1, 3, None, None])
    pixel = helper.make_tensor_value_info("pixel", TensorProto.INT64, [None])
    shape = helper.make_tensor("shape", TensorProto.INT64, [2], [5, -1])
    starts, ends, axes = (helper.make_tensor(n, TensorProto.INT64, [1], [v])
                          for n, v in (("starts", 0), ("ends", 4), ("axes", 0)))
    nodes = [helper.make_node("Reshape", ["lidar", "shape"], ["flat"]),
             helper.make_node("Slice", ["flat", "starts", "ends", "axes"], ["scores"]),
             helper.make_node("ArgMax", ["scores"], ["arg"], axis=0, keepdims=0),
             helper.make_node("ReduceMax", ["scores"], ["top"], keepdims=0, axes=[0]),
             helper.make_node("Gather", ["arg", "pixel"], ["label"]),
             helper.make_node("Gather", ["top", "pixel"], ["confidence"])]
    outputs = [helper.make_tensor_value_info("label", TensorProto.INT64, [None]),
               helper.make_tensor_value_info("confidence", TensorProto.FLOAT, [None])]
    graph = helper.make_graph(nodes, "tiny", [lidar, rgb, pixel], outputs, [shape, starts, ends, axes])
    proto = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    proto.ir_version = 8
    info = ModelInfo(kind="epmf", classes=CLASSES, palette=((0, 0, 0),) * len(CLASSES),
                     lidar_mean=(0.0,) * 5, lidar_std=(1.0,) * 5, image_mean=(0.0,) * 3, image_std=(1.0,) * 3,
                     fixed_size=None, stride=32)
    entry = proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, info.to_json()
    save(proto, str(path))
    return path
