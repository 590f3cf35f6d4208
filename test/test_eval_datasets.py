"""`epmf eval` on real dataset layouts: a dataset and the bag `epmf convert` made of it score the same, nuScenes
lidarseg is read directly through its label map, the front-view protocol and the per-frame table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from epmf_ros.core.fusion import camera_coverage
from epmf_ros.datasets import nuscenes as nus
from epmf_ros.evaluation.evaluate import label_lut
from epmf_ros.tools.cli import main

from .dataset_fixtures import write_kitti_sequence, write_nuscenes
from .test_evaluate import tiny_model


def run_eval(capsys, tmp_path: Path, report: str, *args) -> dict:
    rc = main(["eval", *map(str, args), "--report", str(tmp_path / report), "--no-progress"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    return json.loads((tmp_path / report / "report.json").read_text())


def kitti_classes(rig_file: Path, target: Path) -> Path:
    """The converted rig with the default 20 classes, to run the 20-class test model on nuScenes' data."""
    document = yaml.safe_load(rig_file.read_text())
    document["segmenter"]["ros__parameters"].pop("classes")
    target.write_text(yaml.safe_dump(document))
    return target


def test_semantickitti_folder_and_its_bag_give_the_same_report(tmp_path, capsys):
    seq = write_kitti_sequence(tmp_path / "08", frames=3, points=2000)
    bag = tmp_path / "bag"
    assert main(["convert", "semantickitti", str(seq), "--out", str(bag), "--no-progress", "--storage", "mcap"]) == 0
    model = tiny_model(tmp_path / "tiny.onnx")
    rig = bag / "rig.yaml"
    folder = run_eval(capsys, tmp_path, "folder", "--dataset", seq, "--rig", rig, "--model", model)
    replay = run_eval(capsys, tmp_path, "bag", "--bag", bag, "--rig", rig, "--model", model)
    assert folder == replay
    assert folder["frames"] == 3 and folder["models"]["tiny"]["overall"]["points"] > 1000


def test_nuscenes_dataroot_and_its_bag_give_the_same_report(tmp_path, capsys):
    root = write_nuscenes(tmp_path / "nus", scenes=2, samples=3, sweeps=1, speed=15.0)
    bag = tmp_path / "bag"
    assert main(["convert", "nuscenes", "--dataroot", str(root), "--scene", "scene-0002", "--out", str(bag),
                 "--no-progress"]) == 0
    model = tiny_model(tmp_path / "tiny.onnx")
    rig = kitti_classes(bag / "rig.yaml", tmp_path / "rig.yaml")
    common = ("--rig", rig, "--model", model, "--label-map", "nuscenes")
    folder = run_eval(capsys, tmp_path, "folder", "--dataset", root, "--scene", "scene-0002", *common)
    replay = run_eval(capsys, tmp_path, "bag", "--bag", bag, *common)
    assert folder == replay
    assert folder["frames"] == 3

    # the points scored are the labelled ones (lidarseg through the nuScenes map) some camera sees
    from epmf_ros.core.rig import load_rig

    loaded = load_rig(rig)
    lut = label_lut("nuscenes")
    expected = 0
    for key in nus.NuScenes(root).keyframes("scene-0002"):
        frame = nus.load_frame(key, loaded.camera_names)
        gt = lut[np.fromfile(key.labels, dtype=np.uint8)]
        expected += int(((gt != 0) & camera_coverage(frame, loaded)).sum())
    assert folder["models"]["tiny"]["overall"]["points"] == expected > 0


def test_front_view_protocol_scores_the_front_camera_only_and_per_frame_lists_every_frame(tmp_path, capsys):
    root = write_nuscenes(tmp_path / "nus", scenes=1, samples=4, sweeps=0)
    model = tiny_model(tmp_path / "tiny.onnx")
    bag = tmp_path / "bag"
    assert main(["convert", "nuscenes", "--dataroot", str(root), "--scene", "scene-0001", "--out", str(bag),
                 "--no-progress"]) == 0
    common = ("--dataset", root, "--rig", kitti_classes(bag / "rig.yaml", tmp_path / "rig.yaml"), "--model", model,
              "--label-map", "nuscenes")
    everything = run_eval(capsys, tmp_path, "all", *common, "--per-frame")
    front = run_eval(capsys, tmp_path, "front", *common, "--protocol", "front-view")
    assert 0 < front["models"]["tiny"]["overall"]["points"] < everything["models"]["tiny"]["overall"]["points"]
    rows = (tmp_path / "all" / "per_frame.csv").read_text().splitlines()
    keyframes = list(nus.NuScenes(root).keyframes("scene-0001"))
    assert [int(row.split(",")[1]) for row in rows[1:]] == [k.lidar.stamp_ns for k in keyframes]
    assert sum(int(row.split(",")[3]) for row in rows[1:]) == everything["models"]["tiny"]["overall"]["points"]
    report = (tmp_path / "all" / "report.md").read_text()
    assert "the 4 worst frames" in report and "scene-0001" in report


def test_eval_of_a_nuscenes_scene_that_does_not_exist_stops_with_one_line(tmp_path, capsys):
    root = write_nuscenes(tmp_path / "nus", scenes=1, samples=2, sweeps=0)
    model = tiny_model(tmp_path / "tiny.onnx")
    rig = tmp_path / "rig.yaml"
    bag = tmp_path / "bag"
    main(["convert", "nuscenes", "--dataroot", str(root), "--scene", "scene-0001", "--out", str(bag), "--no-progress"])
    kitti_classes(bag / "rig.yaml", rig)
    capsys.readouterr()
    rc = main(["eval", "--dataset", str(root), "--scene", "scene-0404", "--rig", str(rig), "--model", str(model),
               "--report", str(tmp_path / "r"), "--label-map", "nuscenes", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "no scene 'scene-0404'" in err[0]
