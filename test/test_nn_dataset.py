"""The training dataset builds the node's inputs (one implementation) and augments both modalities and the
labels consistently."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from epmf_ros.base.errors import InputError
from epmf_ros.core.fusion import FusionPipeline
from epmf_ros.core.geometry import project_points
from epmf_ros.core.labels import to_training_ids
from epmf_ros.core.rig import load_rig
from epmf_ros.datasets.semantickitti import calib_camera, load_frame, open_sequence, read_calib, sequence_dirs
from epmf_ros.nn.dataset import Augment, FolderDataset, model_info_for, random_transform, sampling_grid

from . import nn_helpers as nh
from .conftest import CONFIG


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti")
    nh.write_folder(root, frames=2, sequences=("00", "01"))
    return root, nh.rig(root)


def test_inputs_equal_what_the_node_builds(folder):
    root, rig = folder
    info = model_info_for(rig, "epmf")
    dataset = FolderDataset(str(root), ["01"], rig, info)
    sample = dataset[1]
    sequence = open_sequence(root / "sequences" / "01")
    frame = load_frame(sequence, "000001", rig)
    (expected,) = FusionPipeline(rig, SimpleNamespace(info=info)).prepare(frame)
    assert torch.equal(sample["lidar"], torch.from_numpy(expected.lidar[0]))
    assert torch.equal(sample["rgb"], torch.from_numpy(expected.rgb[0]))
    assert torch.equal(sample["point_pixel"], torch.from_numpy(expected.pixel.astype(np.int64)))


def test_label_image_holds_the_nearest_points_label(folder):
    root, rig = folder
    dataset = FolderDataset(str(root), ["00"], rig, model_info_for(rig, "epmf"))
    sample = dataset[0]
    inputs, _ = dataset.prepare(0)
    sequence = open_sequence(root / "sequences" / "00")
    frame = load_frame(sequence, "000000", rig)
    raw = np.fromfile(root / "sequences/00/labels/000000.label", dtype=np.uint32)
    labels = to_training_ids(raw)
    # Independently of the winner flags: for each pixel of the view's points, the label of the nearest.
    win = inputs.window
    rng = np.linalg.norm(frame.points[:, :3].astype(np.float64), axis=1)
    expected = np.zeros(win.height * win.width, dtype=np.int64)
    best = np.full(win.height * win.width, np.inf)
    for i, pixel in zip(inputs.index.tolist(), inputs.pixel.tolist(), strict=True):
        if rng[i] < best[pixel]:
            best[pixel], expected[pixel] = rng[i], labels[i]
    expected = expected.reshape(win.height, win.width)
    assert np.array_equal(sample["label"].numpy(), expected)
    assert (sample["label"] > 0).sum() > 1000
    # Per-point ground truth is the whole view's, occluded points included.
    assert torch.equal(sample["point_label"], torch.from_numpy(labels[inputs.index].astype(np.int64)))


def test_no_augmentation_at_the_window_size_is_the_identity(folder):
    root, rig = folder
    info = model_info_for(rig, "epmf")
    plain = FolderDataset(str(root), ["00"], rig, info)[0]
    h, w = plain["label"].shape
    cropped = FolderDataset(str(root), ["00"], rig, info, crop=(h, w), augment=Augment.none())[0]
    assert torch.equal(cropped["lidar"], plain["lidar"]) and torch.equal(cropped["label"], plain["label"])
    assert torch.allclose(cropped["rgb"], plain["rgb"], atol=1e-5)  # bilinear at the pixel centres


def test_flip_and_scale_grids_are_exact():
    x = torch.arange(2 * 4 * 6, dtype=torch.float32).view(1, 2, 4, 6)
    flipped = torch.nn.functional.grid_sample(x, sampling_grid(4, 6, 4, 6, 1.0, 0.0, True, 0.0, 0.0),
                                              mode="nearest", align_corners=False)
    assert torch.equal(flipped, x.flip(-1))
    doubled = torch.nn.functional.grid_sample(x, sampling_grid(4, 6, 8, 12, 2.0, 0.0, False, 0.0, 0.0),
                                              mode="nearest", align_corners=False)
    assert torch.equal(doubled, x.repeat_interleave(2, -1).repeat_interleave(2, -2))


def test_augmentation_moves_lidar_and_labels_together(folder):
    root, rig = folder
    info = model_info_for(rig, "epmf")
    plain = FolderDataset(str(root), ["00"], rig, info)[1]
    dataset = FolderDataset(str(root), ["00"], rig, info, crop=(64, 256), augment=Augment(), seed=5)
    lateral, _ = dataset.lateral
    kept = [c for c in range(5) if c != lateral]  # a flip changes the lateral coordinate's sign
    source = {tuple(plain["lidar"][kept, r, c].tolist()): int(plain["label"][r, c])
              for r, c in zip(*np.nonzero(plain["label"].numpy()), strict=True)}
    for epoch in range(4):
        dataset.set_epoch(epoch)
        sample = dataset[1]
        assert sample["lidar"].shape == (5, 64, 256) and sample["label"].shape == (64, 256)
        occupied = sample["lidar"].ne(0).any(0)
        assert torch.equal(occupied, sample["label"] > 0)  # every labelled pixel shows a point, and back
        for r, c in zip(*np.nonzero(sample["label"].numpy()), strict=True):
            assert source[tuple(sample["lidar"][kept, r, c].tolist())] == int(sample["label"][r, c])
    # The same (seed, epoch, index) draws the same augmentation; another epoch another one.
    dataset.set_epoch(0)
    a = dataset[1]
    dataset.set_epoch(1)
    b = dataset[1]
    dataset.set_epoch(0)
    assert torch.equal(dataset[1]["rgb"], a["rgb"]) and not torch.equal(a["rgb"], b["rgb"])


@pytest.mark.parametrize("feature_frame", ["lidar", "camera"])
def test_flip_mirrors_the_lateral_coordinate(folder, feature_frame):
    root, rig = folder
    rig = replace(rig, feature_frame=feature_frame)
    info = model_info_for(rig, "epmf")
    plain = FolderDataset(str(root), ["00"], rig, info)[0]
    h, w = plain["label"].shape
    flip_only = Augment(flip=True, scale=(1.0, 1.0), jitter=(0.0, 0.0, 0.0), rotation=0.0)
    dataset = FolderDataset(str(root), ["00"], rig, info, crop=(h, w), augment=flip_only)
    channel = 1 if feature_frame == "camera" else 2  # camera x points right, LiDAR y left
    norm = dataset.pipeline.normalization
    flips = 0
    for epoch in range(6):
        dataset.set_epoch(epoch)
        sample = dataset[0]
        if torch.equal(sample["label"], plain["label"]):
            continue
        flips += 1
        assert torch.equal(sample["label"], plain["label"].flip(-1))
        occupied = sample["lidar"].ne(0).any(0)
        metres = sample["lidar"][channel] * norm.lidar_std[channel] + norm.lidar_mean[channel]
        source = plain["lidar"].flip(-1)[channel] * norm.lidar_std[channel] + norm.lidar_mean[channel]
        assert torch.allclose(metres[occupied], -source[occupied], atol=1e-4)
        assert sample["lidar"][:, ~occupied].abs().sum() == 0  # empty pixels stay exactly 0
        others = [c for c in range(5) if c != channel]
        assert torch.equal(sample["lidar"][others], plain["lidar"].flip(-1)[others])
    assert flips > 0


def test_colour_jitter_touches_only_the_image(folder):
    root, rig = folder
    info = model_info_for(rig, "epmf")
    plain = FolderDataset(str(root), ["00"], rig, info)[0]
    h, w = plain["label"].shape
    geometry_free = Augment(flip=False, scale=(1.0, 1.0), rotation=0.0)
    jittered = FolderDataset(str(root), ["00"], rig, info, crop=(h, w), augment=geometry_free)[0]
    assert torch.equal(jittered["lidar"], plain["lidar"]) and torch.equal(jittered["label"], plain["label"])
    assert not torch.allclose(jittered["rgb"], plain["rgb"])


def test_random_transform_pads_when_the_crop_is_larger():
    lidar = torch.ones(5, 32, 64)
    label = torch.full((32, 64), 3)
    out_lidar, out_rgb, out_label = random_transform(lidar, torch.ones(3, 32, 64), label, (64, 128),
                                                     Augment.none(), np.random.default_rng(0))
    assert out_label.shape == (64, 128) and out_label.sum() == 3 * 32 * 64
    assert out_lidar[:, :16].abs().sum() == 0 and out_rgb[:, :16].abs().sum() == 0


def test_kitti_calib_txt_gives_the_rigs_projection(tmp_path):
    rig = load_rig(CONFIG / "kitti.yaml")
    camera = rig.camera("image_2")
    K = camera.intrinsics
    lines = {"P0": K.P, "P2": K.P, "R0_rect": K.R, "Tr_velo_to_cam": camera.T_cam_lidar[:3]}
    (tmp_path / "calib.txt").write_text(
        "".join(f"{k}: {' '.join(repr(float(v)) for v in np.ravel(m))}\n" for k, m in lines.items()))
    P, R, T = calib_camera(read_calib(tmp_path / "calib.txt"), "image_2")
    xyz = np.random.default_rng(0).uniform([5, -10, -2], [40, 10, 2], (100, 3))
    a = project_points(xyz, camera.T_cam_lidar, K)
    b = project_points(xyz, T, replace(K, P=P, R=R))
    assert np.allclose(a.u, b.u) and np.allclose(a.v, b.v)


def test_missing_folders_are_input_errors(tmp_path, folder):
    root, rig = folder
    with pytest.raises(InputError, match="not a SemanticKITTI"):
        sequence_dirs(tmp_path)
    with pytest.raises(InputError, match="sequences not found"):
        sequence_dirs(root, ["07"])
    with pytest.raises(InputError, match="multiple of the network stride"):
        FolderDataset(str(root), ["00"], rig, model_info_for(rig, "epmf"), crop=(50, 256))


def test_simulator_output_trains_on_the_inputs_the_node_builds(tmp_path):
    from epmf_ros.sim.dataset import write_dataset
    from epmf_ros.sim.simulate import Simulator

    from .test_sim import SMALL_LIDAR, small_rig

    rig = small_rig()
    write_dataset(tmp_path, Simulator(rig, seed=11, lidar=SMALL_LIDAR), range(1), progress=False)
    info = model_info_for(rig, "epmf")
    sample = FolderDataset(str(tmp_path), ["00"], rig, info)[0]
    made = Simulator(rig, seed=11, lidar=SMALL_LIDAR).frame(0)
    (expected,) = FusionPipeline(rig, SimpleNamespace(info=info)).prepare(made.to_frame(rig))
    assert torch.equal(sample["lidar"], torch.from_numpy(expected.lidar[0]))
    assert torch.equal(sample["rgb"], torch.from_numpy(expected.rgb[0]))
    labels = to_training_ids(made.scan.labels)
    assert torch.equal(sample["point_label"], torch.from_numpy(labels[expected.index].astype(np.int64)))
    assert len(sample["label"].unique()) > 5  # a street, not a test pattern
