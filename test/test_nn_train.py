"""`epmf train`: the small preset learns, checkpoints round-trip, and a resumed run is the same run."""

import json
import math

import numpy as np
import pytest
import torch

from epmf_ros.core.rig import load_rig
from epmf_ros.nn.curves import plot_curves
from epmf_ros.nn.dataset import FolderDataset, model_info_for
from epmf_ros.nn.export import load_checkpoint
from epmf_ros.nn.models import LidarOnlyNet
from epmf_ros.nn.optim import optimizers, schedule
from epmf_ros.nn.train import train
from epmf_ros.nn.train_config import config_from_dict, load_config
from epmf_ros.tools.cli import main as cli_main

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


def test_warm_restarts_follow_sgdr_cycles():
    # 10 steps an epoch, no warm-up, cycles of 2 then 4 epochs (20, 40 steps), floor 0.1 of the peak.
    config = _config(nh.Path("."), "x", epochs=6, warmup_epochs=0,
                     schedule={"kind": "restarts", "cycle_epochs": 2, "cycle_mult": 2, "min_factor": 0.1})
    factor = lambda step: schedule(step, 10, config)  # noqa: E731
    cos = lambda t, n: 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * t / n))  # noqa: E731
    assert factor(0) == pytest.approx(1.0) and factor(10) == pytest.approx(0.55)  # half a cycle: the middle
    assert factor(19) == pytest.approx(cos(19, 20))
    assert factor(20) == pytest.approx(1.0)  # the restart
    assert factor(40) == pytest.approx(0.55) and factor(59) == pytest.approx(cos(39, 40))
    assert factor(59) < 0.11
    # The default stays the paper's single cosine to 0.
    plain = _config(nh.Path("."), "x", epochs=6, warmup_epochs=0)
    assert schedule(30, 10, plain) == pytest.approx(0.5) and schedule(59, 10, plain) < 0.001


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


def test_authors_recipe_uses_adamw_and_channel_dropout_in_the_camera_stream():
    from epmf_ros.nn.losses import EPMFLoss
    from epmf_ros.nn.models import build_model
    from epmf_ros.nn.presets import preset
    from epmf_ros.nn.train import use_channel_dropout

    model = build_model("epmf", preset("small"))
    criterion = EPMFLoss(recipe="authors")
    adam, sgd = optimizers(model, criterion, _config(nh.Path("."), "x", recipe="authors"))
    assert isinstance(adam, torch.optim.AdamW) and isinstance(sgd, torch.optim.SGD)
    assert [g["weight_decay"] for g in adam.param_groups] == [1e-5, 1e-5]  # the sigmas decay too
    assert not isinstance(optimizers(model, EPMFLoss(), _config(nh.Path("."), "x"))[0], torch.optim.AdamW)
    use_channel_dropout(model)
    dropout = model.camera_stream_encoder.dropout
    assert isinstance(dropout, torch.nn.Dropout2d) and dropout.p == 0.2
    dropped = dropout.train()(torch.ones(1, 64, 4, 4))
    per_channel = dropped.flatten(2)
    assert torch.equal(per_channel.min(2).values, per_channel.max(2).values)  # whole channels on or off
    assert (per_channel[0, :, 0] == 0).any() and (per_channel[0, :, 0] == 1.25).any()


def test_authors_recipe_trains_and_checkpoints_its_weights(data, tmp_path):
    out = tmp_path / "authors"
    train(_config(data, out, epochs=1, recipe="authors", data={"train": {"root": ".", "sequences": ["00"]}}))
    state = torch.load(out / "last.pt", weights_only=True)
    assert state["config"]["recipe"] == "authors"
    assert state["criterion"]["sigmas"].shape == (6,) and "log_vars" not in state["criterion"]
    rig = load_rig(data / "rig.yaml")
    counts = FolderDataset(str(data), ["00"], rig, model_info_for(rig, "epmf")).class_counts()
    weight = np.log1p(1 / (counts[1:] / counts[1:].sum() + 1e-8))  # a class absent here weighs log(1 + 1e8)
    assert state["criterion"]["alpha"][1:].numpy() == pytest.approx(weight / weight.max(), rel=1e-5)
    assert state["criterion"]["alpha"][0] == 0.0
    weights = _history(out)[0]["loss_weights"]  # 1 / (2 sigma^2) after one epoch, near 18
    assert len(weights) == 6 and all(5 < w < 60 for w in weights.values())


def test_best_checkpoint_is_the_epoch_of_the_highest_validation_miou(data, tmp_path, monkeypatch):
    import epmf_ros.nn.train as train_module

    scores = iter([0.2, 0.6, 0.4])  # validation mIoU of epochs 1, 2, 3

    def fake_validate(model, loader, n_classes, device):
        confusion = np.zeros((n_classes, n_classes), dtype=np.int64)
        hit = int(round(100 * next(scores)))
        confusion[1, 1], confusion[1, 2] = hit, 100 - hit  # the mIoU grows with hit
        return confusion

    monkeypatch.setattr(train_module, "validate", fake_validate)
    out = tmp_path / "best"
    train(_config(data, out, epochs=3, data={"train": {"root": ".", "sequences": ["00"]},
                                              "val": {"root": ".", "sequences": ["01"]}}))
    best = torch.load(out / "best.pt", weights_only=True)
    last = torch.load(out / "last.pt", weights_only=True)
    assert best["epoch"] == 2 and last["epoch"] == 3
    assert best["metrics"]["val_miou"] == pytest.approx(_history(out)[1]["val_miou"])
    assert max(row["val_miou"] for row in _history(out)) == best["metrics"]["val_miou"]


def test_curves_are_drawn_at_most_every_30_s_and_at_the_end_of_every_run(data, tmp_path, monkeypatch):
    import epmf_ros.nn.curves as curves_module

    drawn = []  # the epochs in curves.png at each drawing

    def spy(history, path):
        drawn.append(len(history))
        plot_curves(history, path)

    monkeypatch.setattr(curves_module, "plot_curves", spy)
    settings = {"epochs": 3, "data": {"train": {"root": ".", "sequences": ["00"]}}}
    train(_config(data, tmp_path / "fast", **settings))
    assert drawn == [3]  # epochs of a second or less: once, after the last
    drawn.clear()
    train(_config(data, tmp_path / "cut", **settings), stop_after=2)
    assert drawn == [2]  # a run that stops early leaves its curves current
    drawn.clear()
    monkeypatch.setattr(curves_module, "EVERY_S", 0.0)
    train(_config(data, tmp_path / "slow", **settings))
    assert drawn == [1, 2, 3] and (tmp_path / "slow" / "curves.png").stat().st_size > 0


def test_class_aware_sampling_weighs_the_items_by_their_classes_in_view(data, tmp_path, monkeypatch, capsys):
    import epmf_ros.nn.train as train_module
    from epmf_ros.nn.sampling import Sampling, repeat_factors, weighted_epoch

    rig = load_rig(data / "rig.yaml")
    frames = FolderDataset(str(data), ["00"], rig, model_info_for(rig, "epmf"))
    counts = frames.view_class_counts()
    inputs, labels = frames.prepare(2)
    assert counts[2].sum() == len(inputs.index) and counts.shape == (4, 20)
    assert counts[2, 5] == (labels[inputs.index] == 5).sum()
    drawn = []

    def spy(weights, length, generator):
        order = weighted_epoch(weights, length, generator)
        drawn.append((weights, order))
        return order

    monkeypatch.setattr(train_module, "weighted_epoch", spy)
    # These frames hold the same four classes each; only item 2 holds 2000 or more car points.
    settings = {"kind": "class_aware", "threshold": 1.0, "power": 1.0, "min_points": 2000}
    for out in (tmp_path / "a", tmp_path / "b"):
        train(_config(data, out, epochs=2, sampling=settings, data={"train": {"root": ".", "sequences": ["00"]}}))
    assert "class-aware sampling:" in capsys.readouterr().out
    expected = repeat_factors(counts, Sampling(**settings))
    assert (counts[:, 1] >= 2000).tolist() == [False, False, True, False]
    assert expected.tolist() == pytest.approx([1, 1, 4, 1])  # f_car = 1/4: r = 1 / (1/4)
    assert len(drawn) == 4 and all(w == pytest.approx(expected) and len(o) == 4 for w, o in drawn)
    assert [o for _, o in drawn[:2]] == [o for _, o in drawn[2:]]  # the same seed draws the same epochs
    assert _history(tmp_path / "a")[-1]["train"]["task"] == pytest.approx(
        _history(tmp_path / "b")[-1]["train"]["task"], rel=1e-5)


@pytest.fixture(scope="module")
def sim_frames(tmp_path_factory):
    return sh.write_sim_folder(tmp_path_factory.mktemp("sim4"), frames=4, scale=0.35, azimuth_steps=768)


def test_small_preset_overfits_four_simulator_frames(sim_frames, tmp_path):
    # Four simulator frames at 0.35 of the synthetic rig's image size, 768 returns a ring: a 96 x 448 CAC
    # window, a third of the cost of half the size (the 2 x 2 output blocks of `small` that hold two
    # classes cap how far the Lovasz terms fall: 2.3 % of the labelled pixels here, 0.4 % at half the size
    # with 1024 returns, 7.6 % at a quarter, where the loss no longer falls by 70 % with margin; here it
    # falls by 79 %, at half the size 80 %). Each frame's whole CAC window, no augmentation: the Eq. (17)
    # task loss (focal + Lovasz + perception-aware, both streams) must fall by at least 70 %.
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
    # Plain values and tensors only: export and resume read checkpoints weights-only (issue 38).
    assert torch.serialization.get_unsafe_globals_in_checkpoint(out / "last.pt") == []
    saved = torch.load(out / "last.pt", weights_only=True)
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
    wa = torch.load(whole / "last.pt", weights_only=True)["model"]
    wb = torch.load(parts / "last.pt", weights_only=True)["model"]
    for key in wa:
        assert torch.allclose(wa[key].float(), wb[key].float(), atol=1e-5), key


def test_time_limit_stops_at_an_epoch_boundary_and_dropout_is_settable(data, tmp_path):
    out = tmp_path / "limited"
    train(_config(data, out, epochs=5, time_limit_minutes=1e-6, dropout=0.0,
                  data={"train": {"root": ".", "sequences": ["00"]}}))
    assert [row["epoch"] for row in _history(out)] == [0]  # the first epoch ends past the limit
    state = torch.load(out / "last.pt", weights_only=True)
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
    assert torch.load(tmp_path / "lidar_only" / "last.pt", weights_only=True)["step"] == 2


def test_bad_configs_are_one_line_errors(data, tmp_path, capsys):
    config = tmp_path / "bad.yaml"
    config.write_text(f"rig: {data / 'rig.yaml'}\nout: x\nmodel: cnn\ndata: {{train: {{root: {data}}}}}\n")
    assert cli_main(["train", "--config", str(config)]) == 2
    assert "model: 'cnn' is not one of" in capsys.readouterr().err
    config.write_text(f"rig: {data / 'rig.yaml'}\nout: x\ndata: {{train: {{root: {data}}}}}\nepoch: 3\n")
    assert cli_main(["train", "--config", str(config)]) == 2
    assert "unknown keys epoch" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["train_synthetic.yaml", "train_synthetic_lidar_only.yaml",
                                  "train_synthetic_authors.yaml"])
def test_shipped_configs_parse(name):
    from .conftest import CONFIG

    config = load_config(CONFIG / name)
    assert config.preset == "small" and config.crop[0] % 32 == 0 and config.crop[1] % 32 == 0
    assert nh.Path(config.rig) == (CONFIG / "synthetic.yaml").resolve()
    assert config.loss.tau == 0.7 and config.loss.perception == 0.5 and config.loss.lovasz == 1.0


def test_shipped_configs_train_alike_within_the_budget_and_the_candidate_changes_one_lever():
    from .conftest import CONFIG

    shipped = [load_config(CONFIG / name) for name in ("train_synthetic.yaml", "train_synthetic_lidar_only.yaml")]
    for config in shipped:  # issue 16's model: rare-class data, class-aware sampling, one cosine
        assert config.recipe == "epmf_ros" and config.schedule.kind == "cosine"
        assert config.sampling.kind == "class_aware" and config.epochs == 24
        assert config.time_limit_minutes <= 150 and "synthetic_rare" in str(config.train.root)
    fusion, lidar = shipped  # the baseline sees the same data and schedule as the fusion model
    assert fusion.net == {"camera_width": 16} and lidar.net == {}  # issue 40: the wider camera stream ships
    assert (fusion.train, fusion.val, fusion.sampling, fusion.epochs) == (lidar.train, lidar.val, lidar.sampling,
                                                                          lidar.epochs)
    candidate = load_config(CONFIG / "train_synthetic_authors.yaml")
    assert candidate.recipe == "authors" and candidate.dropout is None  # the preset's 0.2
    assert candidate.schedule.kind == "restarts" and candidate.epochs == 5 + 10 + 20
    assert candidate.sampling.kind == "class_aware"


@pytest.mark.parametrize("model, config", [("epmf_synthetic.onnx", "train_synthetic.yaml"),
                                           ("lidar_only_synthetic.onnx", "train_synthetic_lidar_only.yaml")])
def test_each_shipped_model_is_what_its_training_config_trains(model, config):
    """Issue 40: `make models` makes the shipped files, so each one's network is its config's (the preset with
    the config's `net` settings over it), trained on the data the config names."""
    import onnx

    from epmf_ros.core.model_info import METADATA_KEY, ModelInfo
    from epmf_ros.nn.train import network_config

    from .conftest import CONFIG

    settings = load_config(CONFIG / config)
    proto = onnx.load(CONFIG.parent / "models" / model, load_external_data=False)
    info = ModelInfo.from_json({p.key: p.value for p in proto.metadata_props}[METADATA_KEY])
    expected = network_config(settings, classes=len(info.classes))
    assert info.net_config == expected.to_dict() and info.preset == settings.preset
    assert info.kind == settings.model and info.trained_on == settings.trained_on


def test_training_shows_its_progress_with_rates_on_any_stream(data, tmp_path, capsys):
    """Issue 36, item 4: a bar per epoch and per validation, with rates, also when stderr is no terminal."""
    train(_config(data, tmp_path / "bars", epochs=1, data={"train": {"root": ".", "sequences": ["00"]},
                                                              "val": {"root": ".", "sequences": ["01"]}}))
    err = capsys.readouterr().err
    assert "epoch 1/1" in err and "batch/s" in err, err
    assert "validate" in err and "frame/s" in err, err
    train(_config(data, tmp_path / "quiet", epochs=1), progress=False)
    assert "epoch 1/1" not in capsys.readouterr().err
