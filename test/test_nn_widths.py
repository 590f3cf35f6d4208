"""Network sizes over a preset's: a training config's `net:` and `epmf export --init random --set`, so a
candidate width can be timed before it is trained, and trained as timed."""

import json

import pytest

pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

import torch  # noqa: E402

from epmf_ros.base.errors import InputError  # noqa: E402
from epmf_ros.core.model_info import METADATA_KEY  # noqa: E402
from epmf_ros.nn.presets import parse_settings, preset, with_settings  # noqa: E402
from epmf_ros.nn.train import train  # noqa: E402
from epmf_ros.nn.train_config import config_from_dict  # noqa: E402
from epmf_ros.tools.cli import main  # noqa: E402

from . import nn_helpers as nh  # noqa: E402


def test_settings_over_a_preset_are_typed_and_checked():
    config = with_settings(preset("small"), parse_settings(["lidar_width=16", "camera_width=16"]))
    assert (config.lidar_width, config.camera_width, config.input_stride) == (16, 16, 2)
    assert with_settings(preset("small"), {}) == preset("small")
    for bad in (["lidar_width"], ["width=16"], ["lidar_width=wide"]):
        with pytest.raises(InputError):
            parse_settings(bad)
    with pytest.raises(InputError, match="input_stride"):
        with_settings(preset("small"), {"input_stride": 3})


def test_export_random_at_another_width(tmp_path, capsys):
    out = tmp_path / "wide.onnx"
    assert main(["export", "--init", "random", "--preset", "small", "--set", "lidar_width=16", "--out", str(out),
                 "--verify", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["max_abs_diff"] <= 1e-4
    meta = json.loads({p.key: p.value for p in onnx.load(str(out)).metadata_props}[METADATA_KEY])
    assert meta["net_config"]["lidar_width"] == 16 and meta["net_config"]["camera_width"] == 8
    assert main(["export", "--init", "random", "--set", "lidar_width=x", "--out", str(out)]) == 2


def test_training_config_net_settings_reach_the_checkpoint(tmp_path):
    nh.write_folder(tmp_path, frames=2, sequences=("00",))
    nh.write_rig(tmp_path / "rig.yaml")
    values = {"rig": "rig.yaml", "out": str(tmp_path / "run"), "model": "lidar_only", "preset": "small",
              "data": {"train": {"root": ".", "sequences": ["00"]}}, "epochs": 1, "batch_size": 2,
              "crop": [32, 128], "workers": 0, "threads": 1, "net": {"lidar_width": 16}}
    train(config_from_dict(values, tmp_path))
    state = torch.load(tmp_path / "run" / "last.pt", weights_only=True)
    assert state["net_config"]["lidar_width"] == 16
    with pytest.raises(InputError, match="net: unknown network settings: lidar_widht"):
        config_from_dict({**values, "net": {"lidar_widht": 16}}, tmp_path)
