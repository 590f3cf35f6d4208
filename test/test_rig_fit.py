"""A rig that does not fit the data it evaluates stops before any work, with one line that names the rig,
what it says and what the data says."""

from __future__ import annotations

from pathlib import Path

import yaml

from epmf_ros.tools.cli import main

from .conftest import REPO
from .dataset_fixtures import write_kitti_sequence


def resized_rig(rig_file: Path, target: Path, width: int, height: int) -> Path:
    """The converted rig with another image size in its intrinsics (a rig written for another camera)."""
    document = yaml.safe_load(rig_file.read_text())
    camera = document["segmenter"]["ros__parameters"]["camera"]["image_2"]
    camera["intrinsics"]["width"], camera["intrinsics"]["height"] = width, height
    target.write_text(yaml.safe_dump(document))
    return target


def test_a_rig_whose_intrinsics_differ_from_the_bags_names_the_rig_and_points_to_the_bags_rig(tmp_path, capsys):
    seq = write_kitti_sequence(tmp_path / "08", frames=2, width=96, height=48)
    bag = tmp_path / "bag"
    assert main(["convert", "semantickitti", str(seq), "--out", str(bag), "--images", "image_2",
                 "--no-progress"]) == 0
    rig = resized_rig(bag / "rig.yaml", tmp_path / "other.yaml", 90, 44)
    capsys.readouterr()
    rc = main(["eval", "--bag", str(bag), "--rig", str(rig), "--model", str(REPO / "models" / "epmf_synthetic.onnx"),
               "--report", str(tmp_path / "report"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1, err
    assert str(rig) in err and "intrinsics" in err and "90 x 44" in err and "96 x 48" in err
    assert f"{bag}/rig.yaml" in err
    assert not (tmp_path / "report").exists() or not any((tmp_path / "report").iterdir())
