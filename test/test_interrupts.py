"""Ctrl-C on the commands that write for a while: the real process gets SIGINT mid-run and leaves something
whole (a bag with its metadata.yaml, a dataset whose index files cover the frames kept), says what it left,
and a re-run is possible."""

from __future__ import annotations

import os
import re
from pathlib import Path

import yaml

from .sim_helpers import write_scaled_rig
from .test_cli_failures import interrupted

FRAMES = 2000  # far more than a run gets through before the test interrupts it, on any machine


def small_sim(tmp_path: Path) -> list[str]:
    rig = write_scaled_rig(tmp_path / "rig.yaml", 0.25)
    return ["--rig", str(rig), "--azimuth-steps", "256", "--frames", str(FRAMES)]


def progressed(frames: int):
    """Ready once the progress bar has counted `frames` (it redraws at most every 0.1 s, so not every count
    shows: read the largest)."""
    return lambda text: max(map(int, re.findall(rf"(\d+)/{FRAMES}", text)), default=0) >= frames


def test_ctrl_c_during_sim_bag_leaves_a_whole_bag_that_says_how_many_frames_it_holds(tmp_path):
    from epmf_ros.ros.bags import open_bag

    out = tmp_path / "bag"
    code, stdout, err = interrupted(["sim", "bag", *small_sim(tmp_path), "--out", str(out)], dict(os.environ),
                                    progressed(3), "stderr")
    assert code == 130 and "Traceback" not in err, err
    assert (out / "metadata.yaml").is_file()
    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    reader = open_bag(out)
    clouds = sum(c.msgcount for c in reader.connections if c.topic == "/sim/lidar/points")
    reader.close()
    assert info["message_count"] > 0 and 3 <= clouds < FRAMES
    assert f"interrupted: {out} holds the first {clouds} of {FRAMES} frames" in err


def test_ctrl_c_during_sim_dataset_keeps_whole_frames_and_says_how_many(tmp_path):
    out = tmp_path / "set"
    code, stdout, err = interrupted(["sim", "dataset", *small_sim(tmp_path), "--out", str(out)], dict(os.environ),
                                    progressed(3), "stderr")
    assert code == 130 and "Traceback" not in err, err
    seq = out / "sequences" / "00"
    scans = sorted(p.stem for p in (seq / "velodyne").glob("*.bin"))
    assert 3 <= len(scans) < FRAMES
    for sub in ("labels", "image_2"):
        assert sorted(p.stem for p in (seq / sub).iterdir()) == scans  # no half-written frame
    assert len((seq / "times.txt").read_text().split()) == len(scans)
    assert len((seq / "poses.txt").read_text().strip().splitlines()) == len(scans)
    assert f"interrupted: kept {len(scans)} of {FRAMES} frames in {seq}" in err


def test_a_bag_whose_writing_fails_is_removed_so_a_re_run_can_write_there(tmp_path):
    """An exception (a KeyboardInterrupt outside the frame loop included) mid-bag: rosbags' abort alone leaves
    the storage file without metadata.yaml, which neither opens nor lets the same command run again."""
    import numpy as np
    import pytest

    from epmf_ros.ros.bags import BagWriter
    from epmf_ros.ros.msgs.pointcloud import build_cloud, make_header, make_pointcloud2

    out = tmp_path / "bag"
    with pytest.raises(KeyboardInterrupt), BagWriter(out) as bag:
        cloud = build_cloud({"x": np.zeros(3, np.float32), "y": np.zeros(3, np.float32),
                             "z": np.zeros(3, np.float32)})
        header = make_header(1, "lidar", bag.typestore)
        bag.write("/points", make_pointcloud2(cloud, header, typestore=bag.typestore), 1)
        raise KeyboardInterrupt
    assert not out.exists()
    with BagWriter(out):
        pass
    assert (out / "metadata.yaml").is_file()


def test_ctrl_c_during_train_says_that_resume_continues_it(tmp_path):
    from . import nn_helpers as nh

    nh.write_folder(tmp_path, frames=4, sequences=("00",))
    nh.write_rig(tmp_path / "rig.yaml")
    config = tmp_path / "train.yaml"
    config.write_text(
        f"rig: {tmp_path / 'rig.yaml'}\nout: {tmp_path / 'run'}\nmodel: lidar_only\npreset: small\n"
        f"data:\n  train: {{root: {tmp_path}, sequences: ['00'], max_frames: 2}}\n"
        "epochs: 500\nbatch_size: 2\ncrop: [32, 128]\nworkers: 0\nthreads: 1\n")
    env = dict(os.environ, PYTHONUNBUFFERED="1")  # the epoch line must reach the pipe when printed
    code, stdout, err = interrupted(["train", "--config", str(config)], env, "epoch 1/500:", "stdout", wait=120)
    assert code == 130 and "Traceback" not in err, err
    assert (tmp_path / "run" / "last.pt").is_file(), (stdout, err)
    line = err.strip().splitlines()[-1]
    assert line.startswith(f"epmf train: interrupted: {tmp_path / 'run' / 'last.pt'} holds epoch ")
    assert f"epmf train --config {config} --resume" in line


def test_any_other_command_interrupted_says_so_and_exits_130(tmp_path):
    code, _, err = interrupted(["sim", "stats", *small_sim(tmp_path)], dict(os.environ), progressed(3), "stderr")
    assert code == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == "epmf sim stats: interrupted"


def test_a_bag_folder_without_metadata_is_named_as_such_with_the_way_to_rebuild_it(tmp_path):
    """What an interrupted writer of another tool leaves (rosbags' abort, a killed ros2 bag record)."""
    import pytest

    from epmf_ros.base.errors import InputError
    from epmf_ros.ros.bags import open_bag

    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "bag_0.db3").write_bytes(b"\0" * 28_000)
    with pytest.raises(InputError, match=r"bag: no metadata.yaml beside bag_0.db3 \(an interrupted recording\?\); "
                                         r"`ros2 bag reindex .*bag` rebuilds it"):
        open_bag(tmp_path / "bag")
