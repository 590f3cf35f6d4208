"""`epmf train`: the small preset learns, checkpoints round-trip, and a resumed run is the same run."""

import json

import pytest
import torch

from epmf_ros.cli import main as cli_main
from epmf_ros.nn.dataset import FolderDataset, model_info_for
from epmf_ros.nn.export import load_checkpoint
from epmf_ros.nn.models import LidarOnlyNet
from epmf_ros.nn.train import config_from_dict, load_config, optimizers, schedule, train
from epmf_ros.rig import load_rig

from . import nn_helpers as nh
from . import sim_helpers as sh

NO_AUGMENT = {"flip": False, "scale": [1.0, 1.0], "jitter": [0.0, 0.0, 0.0], "rotation": 0.0}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("train")
    nh.write_folder(root, frames=4, sequences=("00",))
    nh.write_folder(root, frames=1, sequences=("01",), seed=9)
    nh.write_rig(root / "rig.yaml")
    return root


def _config(root, out, **overrides):
    values = {"rig": "rig.yaml", "out": str(out), "model": "epmf", "preset": "small",
              "data": {"train": {"root": ".", "sequences": ["00"]}}, "epochs": 2, "batch_size": 2,
              "crop": [32, 128], "lr": 0.01, "workers": 0, "threads": 1, "seed": 3}
    values.update(overrides)
    return config_from_dict(values, root)


def _history(out):
    return [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]


def test_schedule_warms_up_then_decays_to_zero():
    config = _config(nh.Path("."), "x", epochs=4, warmup_epochs=1)
    factors = [schedule(step, 10, config) for step in range(40)]
    assert factors[0] == pytest.approx(0.1) and factors[9] == pytest.approx(1.0)
    assert all(a >= b for a, b in zip(factors[9:], factors[10:], strict=False))
    assert factors[-1] < 0.01


def test_hybrid_optimiser_splits_the_streams():
    from epmf_ros.nn.losses import EPMFLoss
    from epmf_ros.nn.models import build_model
    from epmf_ros.nn.presets import preset

    model = build_model("epmf", preset("small"))
    adam, sgd = optimizers(model, EPMFLoss(), _config(nh.Path("."), "x"))
    assert isinstance(adam, torch.optim.Adam) and isinstance(sgd, torch.optim.SGD)
    assert sgd.defaults["nesterov"] and sgd.defaults["momentum"] == 0.9 and sgd.defaults["weight_decay"] == 1e-5
    sgd_ids = {id(p) for g in sgd.param_groups for p in g["params"]}
    camera = {id(p) for p in model.camera_stream_encoder.parameters()} | {
        id(p) for p in model.camera_stream_decoder.parameters()}
    assert sgd_ids == camera
    adam_ids = {id(p) for g in adam.param_groups for p in g["params"]}
    assert {id(p) for p in model.lidar_stream.parameters()} <= adam_ids  # fusion blocks included
    assert not sgd_ids & adam_ids


@pytest.fixture(scope="module")
def sim_frames(tmp_path_factory):
    return sh.write_sim_folder(tmp_path_factory.mktemp("sim4"), frames=4)


def test_small_preset_overfits_four_simulator_frames(sim_frames, tmp_path):
    # Four simulator frames at half the synthetic rig's image size (a 2 x 2 output block of `small` rarely
    # holds two returns there; at a quarter, 3 % of the labelled pixels share one with another class and
    # that alone keeps the Lovasz terms above 0.23). Each frame's whole CAC window, no augmentation: the
    # Eq. (17) task loss (focal + Lovasz + perception-aware, both streams) must fall by at least 70 %.
    rig = load_rig(sim_frames / "rig.yaml")
    frames = FolderDataset(str(sim_frames), ["00"], rig, model_info_for(rig, "epmf"))
    windows = [frames[i]["label"].shape for i in range(len(frames))]  # (indexing wraps: no iteration)
    crop = [max(h for h, _ in windows), max(w for _, w in windows)]  # the smaller windows padded, centred
    out = tmp_path / "overfit"
    config = _config(sim_frames, out, crop=crop, batch_size=1, epochs=50, lr=0.01, camera_lr=0.05,
                     warmup_epochs=0.1, threads=0, dropout=0.0,
                     data={"train": {"root": ".", "sequences": ["00"], "repeat": 2},
                           "val": {"root": ".", "sequences": ["00"]}},
                     augment=NO_AUGMENT)
    train(config)
    history = _history(out)
    first, last = history[0]["train"]["task"], history[-1]["train"]["task"]
    print(f"overfit: Eq. (17) task loss {first:.3f} -> {last:.3f} ({100 * (1 - last / first):.0f} % lower); "
          f"val mIoU {history[-1]['val_miou']:.3f}")
    assert last <= 0.3 * first
    assert history[-1]["val_miou"] > history[0]["val_miou"]
    assert (out / "curves.png").stat().st_size > 0 and (out / "best.pt").is_file()


def test_checkpoint_round_trips_into_the_exporter(data, tmp_path):
    out = tmp_path / "ckpt"
    train(_config(data, out, epochs=1, data={"train": {"root": ".", "sequences": ["00"]},
                                              "val": {"root": ".", "sequences": ["01"]}}))
    model, state = load_checkpoint(out / "last.pt")
    saved = torch.load(out / "last.pt", weights_only=False)
    for key, value in model.state_dict().items():
        assert torch.equal(value, saved["model"][key]), key
    assert state["kind"] == "epmf" and state["epoch"] == 1 and state["step"] == 2
    assert list(state["lidar_mean"]) == [10.0, 9.0, 0.0, -1.2, 0.4] and len(state["classes"]) == 20
    lidar, rgb = torch.randn(1, 5, 64, 128), torch.randn(1, 3, 64, 128)
    model2, _ = load_checkpoint(out / "best.pt")
    assert torch.equal(model(lidar, rgb).lidar, model2(lidar, rgb).lidar)


def test_resuming_continues_the_same_schedule(data, tmp_path):
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    settings = {"epochs": 3, "data": {"train": {"root": ".", "sequences": ["00"]}}}
    train(_config(data, whole, **settings))
    train(_config(data, parts, **settings), stop_after=1)  # interrupted after the first epoch
    assert len(_history(parts)) == 1
    train(_config(data, parts, **settings), resume=parts / "last.pt")
    a, b = _history(whole), _history(parts)
    assert [r["step"] for r in a] == [r["step"] for r in b] == [2, 4, 6]
    assert [r["lr"] for r in a] == pytest.approx([r["lr"] for r in b], abs=0)
    assert [r["lr_camera"] for r in a] == pytest.approx([r["lr_camera"] for r in b], abs=0)
    assert [r["train"]["task"] for r in a] == pytest.approx([r["train"]["task"] for r in b], rel=1e-4)
    wa = torch.load(whole / "last.pt", weights_only=False)["model"]
    wb = torch.load(parts / "last.pt", weights_only=False)["model"]
    for key in wa:
        assert torch.allclose(wa[key].float(), wb[key].float(), atol=1e-5), key


def test_time_limit_stops_at_an_epoch_boundary_and_dropout_is_settable(data, tmp_path):
    out = tmp_path / "limited"
    train(_config(data, out, epochs=5, time_limit_minutes=1e-6, dropout=0.0,
                  data={"train": {"root": ".", "sequences": ["00"]}}))
    assert [row["epoch"] for row in _history(out)] == [0]  # the first epoch ends past the limit
    state = torch.load(out / "last.pt", weights_only=False)
    assert state["net_config"]["dropout"] == 0.0 and state["epoch"] == 1


def test_cli_trains_the_lidar_only_baseline_from_a_config_file(data, tmp_path):
    config = tmp_path / "train.yaml"
    config.write_text(
        f"rig: {data / 'rig.yaml'}\nout: {tmp_path / 'lidar_only'}\nmodel: lidar_only\npreset: small\n"
        f"data:\n  train: {{root: {data}, sequences: ['00'], max_frames: 2}}\n"
        "epochs: 1\nbatch_size: 2\ncrop: [32, 128]\nworkers: 1\nthreads: 1\n")
    assert load_config(config).model == "lidar_only"
    assert cli_main(["train", "--config", str(config)]) == 0
    model, state = load_checkpoint(tmp_path / "lidar_only" / "last.pt")
    assert state["kind"] == "lidar_only" and isinstance(model, LidarOnlyNet)
    assert state["criterion"]["log_vars"].shape == (2,)  # focal + Lovasz only
    # --resume picks up the run's last.pt: a longer run continues from epoch 2.
    config.write_text(config.read_text().replace("epochs: 1", "epochs: 2"))
    assert cli_main(["train", "--config", str(config), "--resume"]) == 0
    assert [row["epoch"] for row in _history(tmp_path / "lidar_only")] == [0, 1]
    assert torch.load(tmp_path / "lidar_only" / "last.pt", weights_only=False)["step"] == 2


def test_bad_configs_are_one_line_errors(data, tmp_path, capsys):
    config = tmp_path / "bad.yaml"
    config.write_text(f"rig: {data / 'rig.yaml'}\nout: x\nmodel: cnn\ndata: {{train: {{root: {data}}}}}\n")
    assert cli_main(["train", "--config", str(config)]) == 2
    assert "model: 'cnn' is not one of" in capsys.readouterr().err
    config.write_text(f"rig: {data / 'rig.yaml'}\nout: x\ndata: {{train: {{root: {data}}}}}\nepoch: 3\n")
    assert cli_main(["train", "--config", str(config)]) == 2
    assert "unknown keys epoch" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["train_synthetic.yaml", "train_synthetic_lidar_only.yaml"])
def test_shipped_configs_parse(name):
    from .conftest import CONFIG

    config = load_config(CONFIG / name)
    assert config.preset == "small" and config.crop[0] % 32 == 0 and config.crop[1] % 32 == 0
    assert nh.Path(config.rig) == (CONFIG / "synthetic.yaml").resolve()
    assert config.loss.tau == 0.7 and config.loss.perception == 0.5 and config.loss.lovasz == 1.0
