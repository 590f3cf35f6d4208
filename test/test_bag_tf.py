"""A TF rig read on a bag (`epmf eval`, `epmf segment`): the bag's /tf_static gives the extrinsics the
shipped file holds, its /tf the ego poses its Odometry gives, and a bag without the transform leaves the
camera out of each frame and says so once."""

from __future__ import annotations

import numpy as np
import yaml

from epmf_ros.core.rig import load_rig
from epmf_ros.ros.bags import read_frames
from epmf_ros.tools.cli import main

from .dataset_fixtures import kitti_from_realdata, write_kitti_sequence, write_nuscenes


def tf_rig_file(bag, frame_id: str = "", **params) -> object:
    """The bag's converted rig with every camera's T_cam_lidar taken out (and its frame_id set) and `params`
    (nested) set."""
    document = yaml.safe_load((bag / "rig.yaml").read_text())
    values = document["segmenter"]["ros__parameters"]
    for camera in values["camera"].values():
        del camera["T_cam_lidar"]
        if frame_id:
            camera["frame_id"] = frame_id
    values.update(params)
    path = bag.parent / "tf_rig.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


def test_the_shared_kitti_frame_with_extrinsics_from_its_bags_tf_labels_as_the_shipped_rig(realdata,
                                                                                             tmp_path):
    seq = kitti_from_realdata(realdata / "kitti_000008", tmp_path / "seq")
    bag = tmp_path / "bag"
    assert main(["convert", "semantickitti", str(seq), "--out", str(bag), "--no-progress"]) == 0
    tf_rig = tf_rig_file(bag, extrinsics="tf")
    yaml_rig = load_rig(bag / "rig.yaml")
    (from_tf,) = read_frames(bag, load_rig(tf_rig))
    (from_yaml,) = read_frames(bag, yaml_rig)
    assert from_tf.missing == ()
    # KITTI's Tr is orthonormal only to 8e-8, and TF's quaternion carries its rotation part (README)
    assert np.allclose(from_tf.frame.views["image_2"].T_cam_lidar, yaml_rig.camera("image_2").T_cam_lidar,
                       rtol=0, atol=1e-7)
    model = "models/epmf_synthetic.onnx"
    for rig, out in ((tf_rig, "tf"), (bag / "rig.yaml", "yaml")):
        assert main(["segment", "--bag", str(bag), "--rig", str(rig), "--model", model, "--out",
                     str(tmp_path / out), "--no-progress"]) == 0
    (tf_file,), (yaml_file,) = (sorted((tmp_path / out).rglob("*.npz")) for out in ("tf", "yaml"))
    assert np.array_equal(np.load(tf_file)["label"], np.load(yaml_file)["label"])


def test_ego_poses_from_a_bags_tf_give_the_transforms_its_odometry_gives(tmp_path):
    root = write_nuscenes(tmp_path / "nus", samples=2, sweeps=1, speed=10.0)
    bag = tmp_path / "bag"
    assert main(["convert", "nuscenes", "--dataroot", str(root), "--scene", "scene-0001", "--out", str(bag),
                 "--sweeps", "--no-progress"]) == 0
    odometry = load_rig(bag / "rig.yaml")
    document = yaml.safe_load((bag / "rig.yaml").read_text())
    document["segmenter"]["ros__parameters"]["ego_motion"]["source"] = "tf"
    (bag.parent / "ego_tf.yaml").write_text(yaml.safe_dump(document))
    tf = load_rig(bag.parent / "ego_tf.yaml")
    frames = [list(read_frames(bag, rig)) for rig in (odometry, tf)]
    assert len(frames[0]) == len(frames[1]) > 2
    moved = 0
    for a, b in zip(*frames, strict=True):
        for name, view in a.frame.views.items():
            assert np.array_equal(view.T_cam_lidar, b.frame.views[name].T_cam_lidar)  # the same, to the bit
            moved += not np.allclose(view.T_cam_lidar, odometry.camera(name).T_cam_lidar)
    assert moved  # the poses did compensate
    # without the file's T_ego_lidar, the LiDAR's mounting comes from the bag's /tf_static (base_link ->
    # LIDAR_TOP, calibrated_sensor's numbers through a quaternion: within 1e-9 of the file's)
    del document["segmenter"]["ros__parameters"]["ego_motion"]["T_ego_lidar"]
    (bag.parent / "ego_tf.yaml").write_text(yaml.safe_dump(document))
    mounted = list(read_frames(bag, load_rig(bag.parent / "ego_tf.yaml")))
    for a, b in zip(frames[0], mounted, strict=True):
        for name, view in a.frame.views.items():
            assert np.allclose(view.T_cam_lidar, b.frame.views[name].T_cam_lidar, rtol=0, atol=1e-9)


def test_a_bag_without_the_transform_leaves_the_camera_out_and_says_so_once(tmp_path):
    seq = write_kitti_sequence(tmp_path / "08", frames=3)
    bag = tmp_path / "bag"
    assert main(["convert", "semantickitti", str(seq), "--out", str(bag), "--no-progress"]) == 0
    rig = load_rig(tf_rig_file(bag, frame_id="no_such_frame", extrinsics="tf"))
    said: list[str] = []
    frames = list(read_frames(bag, rig, on_skip=said.append))
    assert len(frames) == 3 and all(item.missing == ("image_2",) and not item.frame.views for item in frames)
    (line,) = said
    assert "camera image_2: no transform no_such_frame <- velo_link in TF (frame 'no_such_frame'" in line
