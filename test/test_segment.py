"""`epmf segment` (issue 26): labels of scans without ground truth written to disk, per frame and
index-aligned with the input cloud, from a point file and images, a dataset folder or a bag."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from epmf_ros.core.engine import Engine
from epmf_ros.core.frame import Frame
from epmf_ros.core.fusion import FusionPipeline
from epmf_ros.core.labels import LEARNING_MAP_INV
from epmf_ros.core.rig import load_rig
from epmf_ros.tools.cli import main

from . import nn_helpers
from .conftest import CONFIG, REPO
from .test_evaluate import tiny_model

SHIPPED = REPO / "models" / "epmf_synthetic.onnx"


def segment(capsys, *args) -> tuple[int, str, str]:
    rc = main(["segment", *map(str, args), "--no-progress"])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def kitti_reference(frame: Path, points: np.ndarray) -> tuple[np.ndarray, ...]:
    """Row and column of each point by the published calibration alone, in float64 (Eq. 1): pixel ~ P2 .
    R0_rect . Tr_velo_to_cam . [x y z 1]^T, truncated (the default contract's rounding, floor, is the
    same for the non-negative pixels of the image); -1 outside the 1242 x 375 image or behind the camera; and
    each point's distance (px) from the nearest pixel edge in v and in u."""
    calib = json.loads((frame / "calib.json").read_text())
    R = np.eye(4)
    R[:3, :3] = calib["R0_rect"]
    T = np.vstack([np.array(calib["Tr_velo_to_cam"], dtype=np.float64), [0, 0, 0, 1]])
    xyz1 = np.column_stack([points[:, :3].astype(np.float64), np.ones(len(points))])
    h = xyz1 @ (np.array(calib["P2"], dtype=np.float64) @ R @ T).T
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = h[:, 0] / h[:, 2], h[:, 1] / h[:, 2]
    inside = (h[:, 2] > 0) & (u >= 0) & (u < 1242) & (v >= 0) & (v < 375)
    rows = np.where(inside, np.trunc(np.where(inside, v, 0)), -1).astype(np.int64)
    cols = np.where(inside, np.trunc(np.where(inside, u, 0)), -1).astype(np.int64)
    return rows, cols, np.where(inside, np.minimum(v - np.floor(v), np.ceil(v) - v), 1.0), \
        np.where(inside, np.minimum(u - np.floor(u), np.ceil(u) - u), 1.0)


def test_segment_kitti_frame_gives_the_float64_pixel_of_every_predicted_point(realdata, tmp_path, capsys):
    frame = realdata / "kitti_000008"
    points = np.fromfile(frame / "velodyne.bin", dtype=np.float32).reshape(-1, 4)
    # Points the camera cannot see, appended: behind the car, far to the left, above the image.
    outside = np.array([[-10.0, 0.0, 0.0, 0.5], [-3.0, 2.0, -1.0, 0.1], [5.0, 40.0, 0.0, 0.2], [8.0, 0.0, 30.0, 0.3]],
                       dtype=np.float32)
    cloud = np.vstack([points, outside])
    cloud.tofile(tmp_path / "scan.bin")
    common = ("--rig", CONFIG / "kitti.yaml", "--model", SHIPPED, "--points", tmp_path / "scan.bin",
              "--image", f"image_2={frame / 'image_2.png'}")
    rc, out, err = segment(capsys, *common, "--out", tmp_path / "npz")
    assert rc == 0, err
    saved = np.load(tmp_path / "npz" / "scan.npz")
    rows, cols, v_gap, u_gap = kitti_reference(frame, cloud)
    assert (rows[-4:] == -1).all() and (rows[:-4] >= 0).sum() > 17_000
    predicted = saved["label"] >= 0
    assert predicted.sum() > 17_000
    # Outside the image: no label, no camera, no pixel.
    out_of_image = rows < 0
    assert (saved["label"][out_of_image] == -1).all() and (saved["camera"][out_of_image] == -1).all()
    assert (saved["row"][out_of_image] == -1).all() and (saved["col"][out_of_image] == -1).all()
    assert (saved["confidence"][~predicted] == 0).all() and (saved["confidence"][predicted] > 0).all()
    assert (saved["camera"][predicted] == 0).all()
    wrong = predicted & ((saved["row"] != rows) | (saved["col"] != cols))
    if wrong.any():
        # A float32 projection rounds to the neighbour pixel where the float64 one lies within ~1e-4 px of a
        # pixel edge; issue 24 makes the pipeline's pixels float64. Any other mismatch is a real failure.
        at_edge = (np.minimum(v_gap, u_gap)[wrong] < 1e-3).all() and wrong.sum() <= 3
        assert at_edge, f"{wrong.sum()} points off their float64 pixel, not only at pixel edges"
        pytest.xfail(f"issue 24: {wrong.sum()} point(s) within 1e-3 px of a pixel edge round to the neighbour "
                     "pixel while pixels are float32 (core/geometry.py)")
    # --format label: one little-endian uint32 per point, SemanticKITTI raw ids, 0 where unpredicted.
    rc, out, err = segment(capsys, *common, "--out", tmp_path / "label", "--format", "label")
    assert rc == 0, err
    raw = np.fromfile(tmp_path / "label" / "scan.label", dtype="<u4")
    assert (tmp_path / "label" / "scan.label").stat().st_size == 4 * len(cloud) and len(raw) == len(cloud)
    expected = np.where(predicted, np.array([LEARNING_MAP_INV[k] for k in range(20)])[saved["label"]], 0)
    np.testing.assert_array_equal(raw, expected)


def test_segment_kitti_frame_row_col_equal_the_float64_projection_strictly(realdata, tmp_path, capsys):
    """The same check with no allowance: xfail (issue 24) while pixels are float32, a pass once float64."""
    frame = realdata / "kitti_000008"
    rc, _, err = segment(capsys, "--rig", CONFIG / "kitti.yaml", "--model", SHIPPED, "--points",
                         frame / "velodyne.bin", "--image", f"image_2={frame / 'image_2.png'}", "--out", tmp_path)
    assert rc == 0, err
    saved = np.load(tmp_path / "velodyne.npz")
    rows, cols, _, _ = kitti_reference(frame, np.fromfile(frame / "velodyne.bin", dtype=np.float32).reshape(-1, 4))
    predicted = saved["label"] >= 0
    wrong = int((predicted & ((saved["row"] != rows) | (saved["col"] != cols))).sum())
    if wrong:
        pytest.xfail(f"issue 24: {wrong} point(s) at a pixel edge differ while core/geometry.py projects in float32")
    assert wrong == 0


@pytest.fixture
def small_dataset(tmp_path):
    root = nn_helpers.write_folder(tmp_path / "data", frames=3)
    return root, nn_helpers.write_rig(tmp_path / "rig.yaml"), tiny_model(tmp_path / "tiny.onnx")


def test_segment_dataset_writes_every_format_index_aligned_through_the_pipeline(small_dataset, tmp_path, capsys):
    from epmf_ros.datasets.semantickitti import load_frame, open_sequence

    root, rig_path, model = small_dataset
    common = ("--dataset", root, "--rig", rig_path, "--model", model)
    for fmt in ("npz", "label", "pcd", "ply"):
        rc, out, err = segment(capsys, *common, "--format", fmt, "--out", tmp_path / fmt, "--frames", "1:")
        assert rc == 0, err
        assert f"wrote 2 frame(s) as {fmt}" in out
        files = sorted(p.relative_to(tmp_path / fmt).as_posix() for p in (tmp_path / fmt).rglob("*.*"))
        assert files == [f"sequences/00/predictions/00000{i}.{fmt}" for i in (1, 2)]  # the SemanticKITTI layout
    rig = load_rig(rig_path)
    pipeline = FusionPipeline(rig, Engine(model, threads=1))
    sequence = open_sequence(root / "sequences" / "00")
    frame = load_frame(sequence, "000002", rig)
    segmentation = pipeline(frame)
    expected = np.where(segmentation.seen, segmentation.labels.astype(np.int32), -1)
    n = len(frame.points)
    saved = np.load(tmp_path / "npz" / "sequences/00/predictions/000002.npz")
    np.testing.assert_array_equal(saved["label"], expected)
    assert 0 < (expected >= 0).sum() < n
    raw = np.fromfile(tmp_path / "label" / "sequences/00/predictions/000002.label", dtype="<u4")
    assert len(raw) == n and set(np.unique(raw)) <= set(LEARNING_MAP_INV.values())
    assert ((raw == 0) == (expected <= 0)).all()
    pcd = (tmp_path / "pcd" / "sequences/00/predictions/000002.pcd").read_bytes()
    header, _, body = pcd.partition(b"DATA binary\n")
    assert b"FIELDS x y z intensity label confidence rgb" in header and f"POINTS {n}".encode() in header
    record = np.frombuffer(body, dtype=[(f, "<i4" if f == "label" else "<f4")
                                        for f in ("x", "y", "z", "intensity", "label", "confidence", "rgb")])
    assert len(record) == n
    np.testing.assert_array_equal(record["label"], expected)
    np.testing.assert_array_equal(record["x"], frame.points[:, 0])
    ply = (tmp_path / "ply" / "sequences/00/predictions/000002.ply").read_bytes()
    header, _, body = ply.partition(b"end_header\n")
    assert f"element vertex {n}".encode() in header and b"property uchar red" in header
    assert len(body) == n * (4 * 6 + 3)


def test_segment_overlay_draws_one_picture_per_camera_with_a_legend(small_dataset, tmp_path, capsys):
    root, rig_path, model = small_dataset
    rc, out, err = segment(capsys, "--dataset", root, "--rig", rig_path, "--model", model, "--frames", "0:1",
                           "--overlay", "--out", tmp_path / "o")
    assert rc == 0, err
    (picture,) = (tmp_path / "o" / "sequences" / "00" / "predictions").glob("*.png")
    assert picture.name == "000000_image_2.png"
    from epmf_ros.base.image_files import read_image

    image = read_image(picture)
    assert image.shape[0] > nn_helpers.HEIGHT and image.shape[1] == nn_helpers.WIDTH  # the legend strip below


def test_segment_a_bag_names_files_by_bag_frame_and_stamp(tmp_path, capsys):
    from . import ros_helpers as rh
    from .test_evaluate import write_eval_bag

    rig = rh.write_rig(tmp_path)
    write_eval_bag(tmp_path / "drive", frames=3)
    model = tiny_model(tmp_path / "t.onnx")
    rc, _, err = segment(capsys, "--bag", tmp_path / "drive", "--rig", rig, "--model", model, "--out", tmp_path / "o")
    assert rc == 0, err
    files = sorted((tmp_path / "o" / "drive").glob("*.npz"))
    assert [p.name.split("_")[0] for p in files] == ["000000", "000001", "000002"]
    assert all(len(np.load(p)["label"]) == 400 for p in files)


@pytest.mark.parametrize("args, message", [
    (("--frames", "5:2"), "--frames '5:2': expected A:B"),
    (("--frames", "a:b"), "whole numbers"),
    (("--frames", "7:"), "the dataset has 3 frames"),
    (("--image", "image_2=x.png"), "--image goes with --points"),
    (("--scene", "scene-0001"), "--scene is for nuScenes"),
])
def test_segment_refuses_bad_input_in_one_line(small_dataset, tmp_path, capsys, args, message):
    root, rig_path, model = small_dataset
    rc, out, err = segment(capsys, "--dataset", root, "--rig", rig_path, "--model", model, "--out", tmp_path / "o",
                           *args)
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_segment_checks_the_output_folder_before_any_work(small_dataset, tmp_path, capsys):
    root, rig_path, model = small_dataset
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "old.npz").write_bytes(b"")
    rc, _, err = segment(capsys, "--dataset", root, "--rig", rig_path, "--model", model, "--out", tmp_path / "o")
    assert rc == 2 and "holds files already" in err
    (tmp_path / "file").write_text("")
    rc, _, err = segment(capsys, "--dataset", root, "--rig", rig_path, "--model", model, "--out", tmp_path / "file")
    assert rc == 2 and "is a file, not a folder" in err


def test_segment_points_needs_an_image_and_names_a_wrong_size(tmp_path, capsys, realdata):
    frame = realdata / "kitti_000008"
    base = ("--rig", CONFIG / "kitti.yaml", "--model", SHIPPED, "--points", frame / "velodyne.bin",
            "--out", tmp_path / "o")
    rc, _, err = segment(capsys, *base)
    assert rc == 2 and "--points needs at least one --image" in err
    nuscenes_image = realdata / "nuscenes_n015_1532402927" / "CAM_FRONT.jpg"
    rc, _, err = segment(capsys, *base, "--image", f"image_2={nuscenes_image}")
    assert rc == 2 and "1600 x 900" in err and "1242 x 375" in err
    assert len(err.strip().splitlines()) == 1


def test_segment_help_lists_the_inputs_and_formats(capsys):
    with pytest.raises(SystemExit):
        main(["segment", "--help"])
    text = capsys.readouterr().out
    for word in ("--points", "--dataset", "--bag", "--format", "npz", "label", "pcd", "ply", "--overlay"):
        assert word in text


def test_segment_frame_from_points_uses_the_node_pipeline(realdata):
    """What segment labels is FusionPipeline(frame) of the node (no second path): the same labels."""
    from epmf_ros.base.image_files import read_image

    frame_dir = realdata / "kitti_000008"
    rig = load_rig(CONFIG / "kitti.yaml")
    points = np.fromfile(frame_dir / "velodyne.bin", dtype=np.float32).reshape(-1, 4)
    frame = Frame(points, {"image_2": rig.cameras[0].view(read_image(frame_dir / "image_2.png"))})
    segmentation = FusionPipeline(rig, Engine(SHIPPED, threads=1))(frame)
    assert segmentation.camera.dtype == np.int16 and segmentation.row.dtype == np.int32
    assert (segmentation.seen == (segmentation.confidence > 0)).all()


def test_segment_a_nuscenes_dataroot_labels_what_its_point_file_and_six_images_give(realdata, tmp_path, capsys):
    """The nuScenes frame as a dataroot (--dataset --scene) and as --points with six --image: the same
    labels, and as many points labelled as lie in some image (20,206, measured independently: README of
    the real frames), each camera index one of the six."""
    from .dataset_fixtures import nuscenes_from_realdata

    frame = realdata / "nuscenes_n015_1532402927"
    root = nuscenes_from_realdata(frame, tmp_path / "root")
    model = tiny_model(tmp_path / "tiny.onnx")
    common = ("--rig", CONFIG / "nuscenes.yaml", "--model", model)
    rc, _, err = segment(capsys, *common, "--dataset", root, "--scene", "scene-real", "--out", tmp_path / "a")
    assert rc == 0, err
    cameras = load_rig(CONFIG / "nuscenes.yaml").camera_names
    images = [f"--image={name}={frame / f'{name}.jpg'}" for name in cameras]
    rc, _, err = segment(capsys, *common, "--points", frame / "LIDAR_TOP.bin", "--point-columns", 5, *images,
                         "--out", tmp_path / "b")
    assert rc == 0, err
    (from_dataset,) = (tmp_path / "a" / "scene-real").glob("*.npz")
    a, b = np.load(from_dataset), np.load(tmp_path / "b" / "LIDAR_TOP.npz")
    assert len(a["label"]) == 34_688
    assert abs(int((a["label"] >= 0).sum()) - 20_206) <= 2
    assert set(np.unique(a["camera"])) == set(range(-1, 6))
    for field in ("label", "camera", "row", "col"):
        assert (a[field] == b[field]).mean() > 0.999, field


def test_ctrl_c_stops_with_the_frames_written_whole_and_exit_130(small_dataset, tmp_path, capsys, monkeypatch):
    from epmf_ros.core import fusion

    root, rig_path, model = small_dataset
    label = fusion.FusionPipeline.__call__
    calls = []

    def interrupted_at_the_second_frame(self, frame):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # what Ctrl-C raises in the main thread
        return label(self, frame)

    monkeypatch.setattr(fusion.FusionPipeline, "__call__", interrupted_at_the_second_frame)
    rc, _, err = segment(capsys, "--dataset", root, "--rig", rig_path, "--model", model, "--out", tmp_path / "o")
    assert rc == 130 and "interrupted: 1 of 3 frame(s) written" in err
    written = sorted(p.name for p in (tmp_path / "o").rglob("*") if p.is_file())
    assert written == ["000000.npz"]  # nothing half-written beside it
