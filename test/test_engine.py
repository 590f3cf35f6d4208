"""The ONNX Runtime engine: runs without torch, reads its model's metadata, and refuses bad model files
with one line naming the file and the problem."""

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper  # noqa: E402

from epmf_ros.base.errors import InputError  # noqa: E402
from epmf_ros.core.engine import Engine  # noqa: E402
from epmf_ros.core.model_info import METADATA_KEY  # noqa: E402
from epmf_ros.core.providers import choose_providers  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> Path:
    """A small exported EPMF (exported once for the module; torch is needed only here)."""
    pytest.importorskip("torch")
    from epmf_ros.tools.cli import main

    out = tmp_path_factory.mktemp("engine") / "small.onnx"
    assert main(["export", "--init", "random", "--preset", "small", "--out", str(out)]) == 0
    return out


def _inputs(h=64, w=128, seed=0):
    """lidar, rgb and the flat pixels of a point cloud's projection (some pixels twice, in any order)."""
    rng = np.random.default_rng(seed)
    lidar = rng.standard_normal((1, 5, h, w), dtype=np.float32) * (rng.random((1, 1, h, w)) < 0.2)
    pixel = rng.integers(0, h * w, h * w // 3)
    return lidar.astype(np.float32), rng.standard_normal((1, 3, h, w), dtype=np.float32), pixel


def test_run_labels_the_given_pixels(model):
    engine = Engine(model, expected_classes=20)
    lidar, rgb, pixel = _inputs()
    labels, confidence = engine.run(lidar, rgb, pixel)
    assert labels.shape == confidence.shape == pixel.shape
    assert labels.dtype == np.uint16 and confidence.dtype == np.float32
    assert labels.max() < 20
    assert (confidence > 1 / 20 - 1e-6).all() and (confidence <= 1 + 1e-6).all()
    # Each pixel's answer does not depend on which other pixels are asked for, nor in which order.
    order = np.random.default_rng(1).permutation(len(pixel))
    shuffled, shuffled_confidence = engine.run(lidar, rgb, pixel[order])
    assert np.array_equal(shuffled, labels[order]) and np.allclose(shuffled_confidence, confidence[order])
    empty, _ = engine.run(lidar, rgb, pixel[:0])
    assert empty.shape == (0,)
    info = engine.info
    assert len(info.classes) == len(info.palette) == 20
    assert info.fixed_size is None and info.stride == 32 and info.kind == "epmf"
    assert len(info.lidar_mean) == 5 and len(info.image_std) == 3


def test_bad_input_shapes_raise_input_error(model):
    engine = Engine(model)
    lidar, rgb, pixel = _inputs()
    with pytest.raises(InputError, match="multiple of the model's stride"):
        engine.run(lidar[..., :100], rgb[..., :100], pixel)
    with pytest.raises(InputError, match="RGB tensor"):
        engine.run(lidar, rgb[:, :, :32], pixel)
    with pytest.raises(InputError, match="pixel indices"):
        engine.run(lidar, rgb, np.array([64 * 128]))
    with pytest.raises(InputError, match="flat index array"):
        engine.run(lidar, rgb, pixel.reshape(1, -1))
    labels, _ = engine.run(lidar, None, pixel)  # a silent camera: a blank image stands in
    assert labels.shape == pixel.shape


def test_missing_providers_fall_back_with_one_warning(model):
    """Through the logger the engine is given (the node's ROS logger), not a raw Python warning."""
    class Log:
        infos, warnings = [], []
        info, warning = infos.append, warnings.append

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a Python warning would fail here
        engine = Engine(model, providers=["TensorrtExecutionProvider", "CUDAExecutionProvider",
                                          "CPUExecutionProvider"], threads=1, logger=Log)
    assert engine.providers == ["CPUExecutionProvider"]
    assert len(Log.warnings) == 1 and "TensorrtExecutionProvider" in Log.warnings[0]
    assert choose_providers(["CPUExecutionProvider"], ["CPUExecutionProvider"], log=Log).providers == (
        "CPUExecutionProvider",)
    assert len(Log.warnings) == 1  # nothing to warn about when everything asked for is there


def test_engine_runs_with_torch_absent(model):
    script = (
        "import sys; sys.modules['torch'] = None\n"
        "import numpy as np\n"
        "from epmf_ros.core.engine import Engine\n"
        "import epmf_ros.core.fusion\n"
        f"engine = Engine({str(model)!r}, expected_classes=20)\n"
        "labels, confidence = engine.run(np.zeros((1, 5, 64, 96), np.float32), np.zeros((1, 3, 64, 96), np.float32),\n"
        "                                np.arange(64 * 96))\n"
        "assert labels.shape == (64 * 96,)\n"
        "assert sys.modules['torch'] is None\n"
        "print('ok', engine.info.kind)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok epmf"


def _tiny_graph(path: Path, inputs=("lidar", "rgb", "pixel"), metadata: str | None = None) -> Path:
    """A valid ONNX graph with the engine's outputs, and whatever inputs and metadata a test wants."""
    graph_inputs = [helper.make_tensor_value_info(name, TensorProto.FLOAT, [1, None, None, None])
                    for name in inputs]
    nodes = [helper.make_node("ArgMax", [inputs[0]], ["arg"], axis=1, keepdims=0),
             helper.make_node("Cast", ["arg"], ["label"], to=TensorProto.INT32),
             helper.make_node("ReduceMax", [inputs[0]], ["confidence"], keepdims=0, axes=[1])]
    outputs = [helper.make_tensor_value_info("label", TensorProto.INT32, None),
               helper.make_tensor_value_info("confidence", TensorProto.FLOAT, None)]
    proto = helper.make_model(helper.make_graph(nodes, "tiny", graph_inputs, outputs),
                              opset_imports=[helper.make_opsetid("", 17)])
    proto.ir_version = 8
    if metadata is not None:
        entry = proto.metadata_props.add()
        entry.key, entry.value = METADATA_KEY, metadata
    onnx.save(proto, str(path))
    return path


def _metadata_of(model: Path) -> dict:
    proto = onnx.load(str(model))
    return json.loads({p.key: p.value for p in proto.metadata_props}[METADATA_KEY])


def _bad_models(tmp_path: Path, model: Path):
    corrupt = tmp_path / "corrupt.onnx"
    corrupt.write_bytes(b"\x08\x07 this is not a protobuf" * 50)
    meta = _metadata_of(model)
    yield "missing", tmp_path / "nowhere.onnx", {}, "model file not found"
    yield "corrupt", corrupt, {}, "not a loadable ONNX model"
    yield "no metadata", _tiny_graph(tmp_path / "plain.onnx"), {}, "no 'epmf_ros' metadata"
    yield ("bad metadata", _tiny_graph(tmp_path / "garbled.onnx", metadata="{not json"), {},
           "unreadable 'epmf_ros' metadata")
    yield "class count", model, {"expected_classes": 5}, "has 20 classes but the rig expects 5"
    yield ("input names", _tiny_graph(tmp_path / "names.onnx", ("points", "image"), json.dumps(meta)), {},
           "inputs ['points', 'image'], expected ['lidar', 'rgb', 'pixel']")
    yield ("old format", _tiny_graph(tmp_path / "old.onnx", metadata=json.dumps({**meta, "format": 1})), {},
           "re-export the model")


def test_each_bad_model_gives_one_line_naming_file_and_problem(tmp_path, model):
    for case, path, kwargs, problem in _bad_models(tmp_path, model):
        with pytest.raises(InputError) as raised:
            Engine(path, **kwargs)
        message = str(raised.value)
        assert "\n" not in message, case
        assert str(path) in message, case
        assert problem in message, (case, message)
