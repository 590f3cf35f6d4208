"""`epmf export`: parity of ONNX Runtime with PyTorch (as --verify) and the file's metadata."""

import json

import pytest

pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

import epmf_ros  # noqa: E402
from epmf_ros.core.engine import Engine  # noqa: E402
from epmf_ros.core.labels import CLASS_COLORS, CLASS_NAMES  # noqa: E402
from epmf_ros.core.model_info import METADATA_KEY  # noqa: E402
from epmf_ros.tools.cli import main  # noqa: E402


def _export(capsys, out, *extra):
    rc = main(["export", "--init", "random", "--out", str(out), "--verify", "--json", *extra])
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    return rc, result


def _assert_parity(rc, result):
    assert rc == 0, result
    assert result["max_abs_diff"] <= 1e-4
    assert result["argmax_agreement"] >= 0.999


def test_small_epmf_dynamic_parity_and_metadata(tmp_path, capsys):
    out = tmp_path / "small.onnx"
    _assert_parity(*_export(capsys, out, "--preset", "small", "--trained-on", "nothing yet"))
    proto = onnx.load(str(out))
    assert proto.opset_import[0].version >= 17
    meta = json.loads({p.key: p.value for p in proto.metadata_props}[METADATA_KEY])
    assert meta["classes"] == list(CLASS_NAMES)
    assert meta["palette"] == [list(c) for c in CLASS_COLORS]
    assert len(meta["lidar_mean"]) == len(meta["lidar_std"]) == 5
    assert meta["lidar_channels"] == ["d", "x", "y", "z", "r"]
    assert len(meta["image_mean"]) == len(meta["image_std"]) == 3
    assert meta["input_names"] == ["lidar", "rgb", "pixel"] and meta["output_names"] == ["label", "confidence"]
    assert meta["stride"] == 32 and meta["fixed_size"] is None
    assert (meta["kind"], meta["preset"], meta["trained_on"]) == ("epmf", "small", "nothing yet")
    assert meta["exporter_version"] == epmf_ros.__version__ and meta["opset"] >= 17
    assert "softmax" in meta["confidence"]
    # Dynamic: another size than the verify's runs too.
    engine = Engine(out, expected_classes=20)
    labels, confidence = engine.run(*_inputs(64, 128))
    assert labels.shape == confidence.shape == (64 * 128,)


def test_lidar_only_fixed_size_parity(tmp_path, capsys):
    out = tmp_path / "lidar_only.onnx"
    _assert_parity(*_export(capsys, out, "--preset", "small", "--model", "lidar_only",
                            "--height", "64", "--width", "256"))
    engine = Engine(out)
    assert engine.info.kind == "lidar_only" and engine.info.fixed_size == (64, 256)
    assert [i.name for i in engine.session.get_inputs()] == ["lidar", "pixel"]


@pytest.mark.slow
def test_paper_epmf_parity(tmp_path, capsys):
    _assert_parity(*_export(capsys, tmp_path / "paper.onnx", "--preset", "paper"))


def test_bad_arguments_exit_2(tmp_path, capsys):
    out = str(tmp_path / "x.onnx")
    assert main(["export", "--init", "random", "--out", out, "--height", "64"]) == 2
    assert main(["export", "--init", "random", "--out", out, "--height", "60", "--width", "64"]) == 2
    assert main(["export", "--out", out]) == 2
    assert main(["export", "--checkpoint", str(tmp_path / "missing.pt"), "--out", out]) == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 4 and all(line.startswith("epmf export: error:") for line in errors)


def test_checkpoint_round_trip(tmp_path, capsys):
    import torch

    from epmf_ros.nn.models import build_model
    from epmf_ros.nn.presets import NetConfig

    config = NetConfig(camera_depth=18, camera_width=8, lidar_width=8, classes=4)
    model = build_model("pmf", config)
    ckpt = tmp_path / "run.pt"
    torch.save({"model": model.state_dict(), "kind": "pmf", "net_config": config.to_dict(),
                "classes": ["unlabeled", "a", "b", "c"], "palette": [[0, 0, 0], [1, 2, 3], [4, 5, 6], [7, 8, 9]],
                "trained_on": "four toy frames"}, ckpt)
    out = tmp_path / "pmf.onnx"
    rc = main(["export", "--checkpoint", str(ckpt), "--out", str(out), "--verify", "--json"])
    _assert_parity(rc, json.loads(capsys.readouterr().out))
    info = Engine(out, expected_classes=4).info
    assert (info.kind, info.classes[1], info.palette[3], info.trained_on) == ("pmf", "a", (7, 8, 9),
                                                                               "four toy frames")


def _inputs(h, w):
    import numpy as np

    rng = np.random.default_rng(0)
    lidar = rng.standard_normal((1, 5, h, w), dtype=np.float32) * (rng.random((1, 1, h, w)) < 0.2)
    return lidar.astype(np.float32), rng.standard_normal((1, 3, h, w), dtype=np.float32), np.arange(h * w)


def test_fixed_canvas_export_takes_the_extent_and_verifies_inside_a_larger_canvas(tmp_path, capsys):
    """--verify gives a format-5 file the view inside a larger canvas with its extent (engine_labels)."""
    out = tmp_path / "fixed.onnx"
    _assert_parity(*_export(capsys, out, "--preset", "small", "--fixed-canvas"))
    engine = Engine(out, warmup=False)
    assert engine.info.format == 5 and engine.info.contract.fixed_canvas and engine.takes_extent
    assert [i.name for i in engine.session.get_inputs()] == ["lidar", "rgb", "pixel", "extent"]
    _assert_parity(*_export(capsys, tmp_path / "plain.onnx", "--preset", "small"))
    plain = Engine(tmp_path / "plain.onnx", warmup=False)
    assert plain.info.format == 4 and not plain.takes_extent  # files without a fixed canvas are unchanged
