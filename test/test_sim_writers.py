"""Simulator writers: the dataset folder through the project's loader, bags through rosbags and mcap, the CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from epmf_ros.core.geometry import project_points
from epmf_ros.core.rig import load_rig
from epmf_ros.core.topics import ground_truth_topic
from epmf_ros.datasets import semantickitti as dsf
from epmf_ros.sim.dataset import write_dataset
from epmf_ros.sim.simulate import FRAME_PERIOD_NS, Simulator
from epmf_ros.tools.cli import main

from .conftest import CONFIG, REPO
from .test_sim import SMALL_LIDAR, small_rig


def test_dataset_folder_round_trips_through_the_loader(tmp_path):
    rig = small_rig()
    sim = Simulator(rig, seed=3, lidar=SMALL_LIDAR)
    seq_dir = write_dataset(tmp_path, sim, range(2), CONFIG / "synthetic.yaml", progress=False)
    assert seq_dir == tmp_path / "sequences" / "00"
    (seq,) = [dsf.open_sequence(d) for d in dsf.sequence_dirs(tmp_path)]
    assert seq.frame_ids == ("000000", "000001")
    for k, frame_id in enumerate(seq.frame_ids):
        made = Simulator(rig, seed=3, lidar=SMALL_LIDAR).frame(k)
        frame = dsf.load_frame(seq, frame_id, rig)
        labels = dsf.load_labels(seq, frame_id, len(frame.points))
        np.testing.assert_array_equal(frame.points, made.scan.points)
        np.testing.assert_array_equal(labels, made.scan.labels)
        view = frame.views["image_2"]
        np.testing.assert_array_equal(view.image, made.cameras["image_2"].image)
        direct = made.to_frame(rig).views["image_2"]
        np.testing.assert_allclose(direct.intrinsics.P, view.intrinsics.P, atol=1e-9)
        camera = rig.cameras[0]
        np.testing.assert_allclose(view.T_cam_lidar, camera.T_cam_lidar, atol=1e-9)
        np.testing.assert_allclose(view.intrinsics.P, camera.intrinsics.P, atol=1e-9)
        a = project_points(frame.points[:, :3], view.T_cam_lidar, view.intrinsics)
        b = project_points(frame.points[:, :3], camera.T_cam_lidar, camera.intrinsics)
        np.testing.assert_allclose(a.u[a.in_front], b.u[b.in_front], atol=1e-6)
    assert load_rig(tmp_path / "rig.yaml").camera_names == ("image_2",)
    with pytest.raises(Exception, match="holds a sequence already"):
        write_dataset(tmp_path, sim, range(1), progress=False)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_bag_reads_back_with_rosbags_and_through_the_evaluators_reader(tmp_path, storage):
    from rosbags.highlevel import AnyReader

    from epmf_ros.ros.bags import jazzy_typestore, read_frames
    from epmf_ros.ros.msgs.pointcloud import from_pointcloud2, structured
    from epmf_ros.ros.sim_bag import write_sim_bag

    rig = small_rig()
    frames = 4
    sim = Simulator(rig, seed=5, lidar=SMALL_LIDAR, instant_sweep=True)  # the classic bag: cameras jitter
    bag = write_sim_bag(tmp_path / "bag", sim, range(frames), storage, progress=False)
    made = [Simulator(rig, seed=5, lidar=SMALL_LIDAR, instant_sweep=True).frame(k) for k in range(frames)]
    gt_topic = ground_truth_topic(rig.lidar_topic)
    camera = rig.cameras[0]

    clouds, truths, images = {}, {}, {}
    with AnyReader([bag], default_typestore=jazzy_typestore()) as reader:
        assert {c.topic for c in reader.connections} >= {rig.lidar_topic, gt_topic, camera.image_topic,
                                                          camera.info_topic}
        last = 0
        for connection, timestamp, raw in reader.messages():
            assert timestamp >= last
            last = timestamp
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic == "/tf_static":  # the rig's TF tree (test_tf_bags.py), no header of its own
                continue
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if connection.topic == rig.lidar_topic:
                clouds[stamp] = structured(msg)
            elif connection.topic == gt_topic:
                truths[stamp] = structured(msg)
            elif connection.topic == camera.image_topic:
                assert msg.encoding == "rgb8"
                images[stamp] = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, 3)
    assert sorted(clouds) == sorted(truths) == [m.stamp_ns for m in made]
    for m in made:
        cloud, truth = clouds[m.stamp_ns], truths[m.stamp_ns]
        np.testing.assert_array_equal(np.stack([cloud[k] for k in ("x", "y", "z", "intensity")], 1), m.scan.points)
        np.testing.assert_array_equal(cloud["ring"], m.scan.ring)
        assert cloud["ring"].dtype == np.uint16 and truth["label"].dtype == np.uint32
        np.testing.assert_array_equal(truth["label"], m.scan.labels)
    for stamp, image in images.items():
        k = (stamp - made[0].stamp_ns) // FRAME_PERIOD_NS
        offset = stamp - made[k].stamp_ns
        assert 5_000_000 <= offset <= 20_000_000  # triggered after the sweep start, with jitter
        np.testing.assert_array_equal(image, made[k].cameras[camera.name].image)

    read = list(read_frames(bag, rig, gt_topic=gt_topic))
    assert len(read) == frames
    for item, m in zip(read, made, strict=True):
        np.testing.assert_array_equal(item.frame.points, m.scan.points)
        np.testing.assert_array_equal(item.labels, m.scan.labels)
    assert from_pointcloud2  # the project's decoder is what read_frames used

    if storage == "mcap":
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        (file,) = bag.glob("*.mcap")
        independent = {}
        with file.open("rb") as stream:
            decoded = list(make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=[gt_topic]))
        for _, _, _, msg in decoded:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            assert [f.name for f in msg.fields] == ["x", "y", "z", "label"]
            data = np.frombuffer(bytes(msg.data), np.uint8).reshape(-1, msg.point_step)
            independent[stamp] = data[:, 12:16].copy().view("<u4").ravel()
        for m in made:
            np.testing.assert_array_equal(independent[m.stamp_ns], m.scan.labels)


def test_image_loss_is_occasional_and_seeded(tmp_path):
    from dataclasses import replace

    from epmf_ros.ros.bags import jazzy_typestore
    from epmf_ros.ros.sim_bag import frame_messages

    rig = small_rig(0.1)
    sim = Simulator(rig, seed=0, lidar=replace(SMALL_LIDAR, azimuth_steps=64))
    frame = sim.frame(0)
    ts = jazzy_typestore()
    lost = []
    for k in range(300):
        topics = [t for t, _, _ in frame_messages(replace(frame, index=k), sim, ts, sim.seed)]
        lost.append(rig.cameras[0].image_topic not in topics)
    assert 1 <= sum(lost) <= 15
    again = [rig.cameras[0].image_topic not in [t for t, _, _ in frame_messages(replace(frame, index=k), sim, ts, 0)]
             for k in range(300)]
    assert again == lost


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "epmf_ros.tools.cli", "sim", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize("args", [
    ["dataset", "--frames", "0", "--out", "OUT"],
    ["dataset", "--frames", "x", "--out", "OUT"],
    ["dataset", "--frames", "1", "--out", "OUT", "--rig", "no/such/rig.yaml"],
    ["bag", "--frames", "1", "--out", "OUT", "--storage", "zip"],
    ["preview", "--out", "OUT.jpg"],
    ["preview", "--out", "OUT.png", "--lidar", "vlp7"],
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, args):
    args = [a.replace("OUT", str(tmp_path / "out")) for a in args]
    result = run_cli(*args)
    assert result.returncode == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "error" in result.stderr


def test_bad_rig_exits_2_with_one_line(tmp_path, capsys):
    rig = tmp_path / "rig.yaml"
    rig.write_text((CONFIG / "synthetic.yaml").read_text().replace("width: 1242", "width: -3"))
    assert main(["sim", "preview", "--rig", str(rig), "--out", str(tmp_path / "p.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not positive" in err[0]


def test_preview_writes_a_png(tmp_path, capsys):
    import cv2

    out = tmp_path / "preview.png"
    assert main(["sim", "preview", "--seed", "1", "--out", str(out), "--azimuth-steps", "512"]) == 0
    image = cv2.imread(str(out))
    assert image.shape[1] == 1242 and image.shape[0] > 2 * 375
    assert "wrote" in capsys.readouterr().out


def test_dataset_command_prints_the_timing_line(tmp_path, capsys):
    rig = tmp_path / "rig.yaml"
    rig.write_text((CONFIG / "synthetic.yaml").read_text().replace("width: 1242", "width: 310").replace(
        "height: 375", "height: 94"))
    out = tmp_path / "data"
    assert main(["sim", "dataset", "--rig", str(rig), "--frames", "2", "--seed", "4", "--out", str(out),
                 "--azimuth-steps", "256", "--no-progress"]) == 0
    line = capsys.readouterr().out
    assert "s/frame median" in line
    assert len(list((out / "sequences" / "00" / "velodyne").glob("*.bin"))) == 2
    assert Path(out / "sequences" / "00" / "calib.txt").read_text().startswith("P2: ")


def test_stats_command_reports_classes_and_normalisation(capsys):
    assert main(["sim", "stats", "--frames", "2", "--azimuth-steps", "256", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "training classes present in view" in out and "lidar.normalization" in out


@pytest.mark.parametrize("name, model", [("synthetic.yaml", "epmf_synthetic.onnx"),
                                         ("synthetic32.yaml", "epmf_synthetic32.onnx")])
def test_shipped_synthetic_rigs(name, model):
    rig = load_rig(CONFIG / name)
    (camera,) = rig.cameras
    assert camera.name == "image_2" and camera.rectified
    assert (camera.intrinsics.width, camera.intrinsics.height) == (1242, 375)
    assert rig.model_path.name == model and rig.model_path.parent.name == "models"
    kitti = load_rig(CONFIG / "kitti.yaml")
    assert set(_keys(CONFIG / "kitti.yaml")) <= set(_keys(CONFIG / name))  # the same keys as the KITTI rig
    assert not np.allclose(rig.lidar_mean, kitti.lidar_mean)  # measured on simulator data


def _keys(path):
    import yaml

    from epmf_ros.core.rig import flatten

    (section,) = yaml.safe_load(path.read_text()).values()
    return flatten(section["ros__parameters"])


def test_separate_processes_and_worker_counts_write_byte_identical_datasets(tmp_path):
    rig = tmp_path / "rig.yaml"
    rig.write_text((CONFIG / "synthetic.yaml").read_text().replace("width: 1242", "width: 310").replace(
        "height: 375", "height: 94"))
    outs = [tmp_path / "a", tmp_path / "b"]
    for out, workers in zip(outs, ("1", "2"), strict=True):
        result = run_cli("dataset", "--rig", str(rig), "--frames", "3", "--seed", "11", "--frames-per-scene", "2",
                         "--azimuth-steps", "512", "--out", str(out), "--no-progress", "--workers", workers)
        assert result.returncode == 0, result.stderr
    files = sorted(p.relative_to(outs[0]) for p in outs[0].rglob("*") if p.is_file())
    assert len(files) >= 12
    for name in files:
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name
