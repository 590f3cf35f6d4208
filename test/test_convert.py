"""`epmf convert`: datasets written in their real layout become bags that independent readers decode (rosbags
for sqlite3, mcap-ros2-support for mcap) with the source's points, labels, stamps and image bytes; the real
frames keep their overlay counts through a bag; bad input stops with one line and leaves no bag."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from epmf_ros.core.geometry import project_points
from epmf_ros.core.rig import load_rig
from epmf_ros.core.topics import EGO_POSE_TOPIC, ground_truth_topic
from epmf_ros.datasets import nuscenes as nus
from epmf_ros.tools.cli import main

from .conftest import REPO
from .dataset_fixtures import (
    kitti_calib,
    kitti_from_realdata,
    nuscenes_from_realdata,
    write_kitti_sequence,
    write_nuscenes,
)

XYZI = np.dtype({"names": ["x", "y", "z", "intensity"], "formats": ["<f4"] * 4, "offsets": [0, 4, 8, 12]})


def convert(*args: str) -> int:
    return main(["convert", *args, "--no-progress"])


def header_stamp(msg, recorded: int) -> int:
    """The header's stamp; a TFMessage (/tf, /tf_static) has none of its own: its record time."""
    if not hasattr(msg, "header"):
        return recorded
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def rosbags_messages(bag: Path) -> dict[str, list[tuple[int, object]]]:
    """topic -> [(header stamp ns, message)] read with rosbags alone."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, recorded, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            stamp = header_stamp(msg, recorded)
            out.setdefault(connection.topic, []).append((stamp, msg))
    return out


def mcap_messages(bag: Path) -> dict[str, list[tuple[int, object]]]:
    """topic -> [(header stamp ns, message)] read with mcap-ros2-support alone."""
    from mcap_ros2.reader import read_ros2_messages

    out: dict[str, list] = {}
    for item in read_ros2_messages(next(bag.glob("*.mcap"))):
        msg = item.ros_msg
        stamp = header_stamp(msg, item.log_time_ns)
        out.setdefault(item.channel.topic, []).append((stamp, msg))
    return out


def cloud_values(msg, dtype: np.dtype = XYZI) -> np.ndarray:
    """The cloud's x, y, z, intensity as N x 4, decoded here from the raw bytes and the declared fields."""
    offsets = {f.name: f.offset for f in msg.fields}
    assert [offsets[name] for name in dtype.names] == [dtype.fields[n][1] for n in dtype.names]
    table = np.frombuffer(bytes(msg.data), dtype=_with_itemsize(dtype, msg.point_step))
    return np.column_stack([table[name] for name in dtype.names])


def _with_itemsize(dtype: np.dtype, itemsize: int) -> np.dtype:
    names = list(dtype.names)
    return np.dtype({"names": names, "formats": [dtype.fields[n][0] for n in names],
                     "offsets": [dtype.fields[n][1] for n in names], "itemsize": itemsize})


def labels_of(msg) -> np.ndarray:
    offset = next(f.offset for f in msg.fields if f.name == "label")
    table = np.frombuffer(bytes(msg.data), dtype=np.dtype({"names": ["label"], "formats": ["<u4"],
                                                             "offsets": [offset], "itemsize": msg.point_step}))
    return table["label"]


# -- SemanticKITTI -------------------------------------------------------------------------------------

@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_semantickitti_bag_holds_the_sequence(tmp_path, storage):
    seq = write_kitti_sequence(tmp_path / "08")
    out = tmp_path / "bag"
    assert convert("semantickitti", str(seq), "--out", str(out), "--storage", storage, "--compressed",
                   "--images", "image_2", "image_3", "--frames", "1:3") == 0
    topics = (rosbags_messages if storage == "sqlite3" else mcap_messages)(out)
    rig = load_rig(out / "rig.yaml")
    times = [float(t) for t in (seq / "times.txt").read_text().split()]
    clouds = topics[rig.lidar_topic]
    assert [stamp for stamp, _ in clouds] == [round(times[i] * 1e9) for i in (1, 2)]
    for (stamp, cloud), (gt_stamp, gt), i in zip(clouds, topics[ground_truth_topic(rig.lidar_topic)], (1, 2),
                                                  strict=True):
        source = np.fromfile(seq / "velodyne" / f"{i:06d}.bin", dtype="<f4").reshape(-1, 4)
        assert np.array_equal(cloud_values(cloud), source)
        assert gt_stamp == stamp
        assert np.array_equal(labels_of(gt), np.fromfile(seq / "labels" / f"{i:06d}.label", dtype="<u4"))
    P2, Tr = kitti_calib(96, 48)
    for camera in ("image_2", "image_3"):
        images = topics[rig.camera(camera).image_topic]
        assert [s for s, _ in images] == [s for s, _ in clouds]
        for (_, image), i in zip(images, (1, 2), strict=True):
            assert image.format == "png"
            assert bytes(image.data) == (seq / camera / f"{i:06d}.png").read_bytes()  # not re-encoded
    info = topics[rig.camera("image_2").info_topic][0][1]
    assert np.allclose(np.array(info.p).reshape(3, 4), P2) and np.allclose(np.array(info.r), np.eye(3).ravel())
    assert np.allclose(rig.camera("image_2").T_cam_lidar[:3], Tr)


def test_semantickitti_raw_images_decode_to_the_png(tmp_path):
    import cv2

    seq = write_kitti_sequence(tmp_path / "00", frames=1)
    out = tmp_path / "bag"
    assert convert("semantickitti", str(seq), "--out", str(out)) == 0
    rig = load_rig(out / "rig.yaml")
    (_, image), = rosbags_messages(out)[rig.camera("image_2").image_topic]
    assert image.encoding == "rgb8"
    pixels = np.frombuffer(bytes(image.data), np.uint8).reshape(image.height, image.width, 3)
    assert np.array_equal(pixels, cv2.imread(str(seq / "image_2" / "000000.png"))[:, :, ::-1])


def test_a_converted_semantickitti_bag_plays_into_the_shipped_semantickitti_rig(tmp_path):
    """The node started on config/semantickitti.yaml hears a converted bag's topics as they are."""
    seq = write_kitti_sequence(tmp_path / "08", frames=1)
    assert convert("semantickitti", str(seq), "--out", str(tmp_path / "bag")) == 0
    converted, shipped = load_rig(tmp_path / "bag" / "rig.yaml"), load_rig(REPO / "config" / "semantickitti.yaml")
    assert converted.lidar_topic == shipped.lidar_topic
    assert converted.camera_names == shipped.camera_names
    for camera in shipped.cameras:
        assert converted.camera(camera.name).image_topic == camera.image_topic
        assert converted.camera(camera.name).info_topic == camera.info_topic


def test_kitti_realdata_through_a_bag_keeps_every_point_in_the_image(realdata, tmp_path):
    from epmf_ros.ros.bags import read_frames

    seq = kitti_from_realdata(realdata / "kitti_000008", tmp_path / "seq")
    out = tmp_path / "bag"
    assert convert("semantickitti", str(seq), "--out", str(out), "--compressed") == 0
    rig = load_rig(out / "rig.yaml")
    (item,) = list(read_frames(out, rig))
    assert in_image(item.frame).sum(axis=0).tolist() == [17_238]
    assert np.allclose(item.frame.views["image_2"].intrinsics.R, json.loads(
        (realdata / "kitti_000008" / "calib.json").read_text())["R0_rect"])


def in_image(frame) -> np.ndarray:
    """points x cameras: the point lands inside that camera's image with positive depth."""
    columns = []
    for view in frame.views.values():
        p = project_points(frame.points[:, :3], view.T_cam_lidar, view.intrinsics)
        w, h = view.intrinsics.width, view.intrinsics.height
        columns.append(p.in_front & (p.u >= 0) & (p.u < w) & (p.v >= 0) & (p.v < h))
    return np.column_stack(columns)


# -- nuScenes -------------------------------------------------------------------------------------------

def test_nuscenes_bag_holds_the_scene_at_every_sensors_own_time(tmp_path):
    root = write_nuscenes(tmp_path / "nus", samples=3, sweeps=1)
    out = tmp_path / "bag"
    assert convert("nuscenes", "--dataroot", str(root), "--scene", "scene-0001", "--out", str(out),
                   "--storage", "mcap") == 0
    topics = mcap_messages(out)
    ds = nus.NuScenes(root, "v1.0-mini")
    keyframes = list(ds.keyframes("scene-0001"))
    clouds, truth = topics["/LIDAR_TOP"], topics["/LIDAR_TOP/ground_truth"]
    assert [s for s, _ in clouds] == [k.lidar.stamp_ns for k in keyframes] == [s for s, _ in truth]
    ring = _with_itemsize(np.dtype({"names": ["ring"], "formats": ["<u2"], "offsets": [16]}), clouds[0][1].point_step)
    for (_, cloud), (_, gt), key in zip(clouds, truth, keyframes, strict=True):
        source = nus.read_points(key.lidar.path)
        assert np.array_equal(cloud_values(cloud), source[:, :4])
        assert np.array_equal(np.frombuffer(bytes(cloud.data), ring)["ring"], source[:, 4].astype(np.uint16))
        assert np.array_equal(labels_of(gt), np.fromfile(key.labels, dtype=np.uint8))
    for camera in nus.CAMERAS:
        images = topics[f"/{camera}/image_rect_compressed"]
        assert [s for s, _ in images] == [k.cameras[camera].stamp_ns for k in keyframes]  # never re-stamped
        assert all(s != k.lidar.stamp_ns for (s, _), k in zip(images, keyframes, strict=True))
        assert bytes(images[0][1].data) == keyframes[0].cameras[camera].path.read_bytes()
        info = topics[f"/{camera}/camera_info"][0][1]
        assert np.allclose(np.array(info.k).reshape(3, 3), keyframes[0].cameras[camera].K)
    poses = {s: msg for s, msg in topics[EGO_POSE_TOPIC]}
    record = keyframes[1].cameras["CAM_BACK"]
    p = poses[record.stamp_ns].pose.pose
    assert np.allclose([p.position.x, p.position.y, p.position.z], record.translation)
    assert np.allclose([p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w], record.rotation_xyzw)


def test_nuscenes_sweeps_add_unlabelled_clouds_between_keyframes(tmp_path):
    root = write_nuscenes(tmp_path / "nus", samples=3, sweeps=2)
    out = tmp_path / "bag"
    assert convert("nuscenes", "--dataroot", str(root), "--scene", "scene-0001", "--out", str(out), "--sweeps") == 0
    topics = rosbags_messages(out)
    assert len(topics["/LIDAR_TOP"]) == 3 + 2 * 2 and len(topics["/LIDAR_TOP/ground_truth"]) == 3
    assert len(topics["/CAM_FRONT/image_rect_compressed"]) == 7


def test_nuscenes_bag_replays_the_devkit_transform_at_each_cameras_time(tmp_path):
    """Through the bag reader (sync with the ego poses) each view's T_cam_lidar is the devkit's chain."""
    from epmf_ros.ros.bags import read_frames

    root = write_nuscenes(tmp_path / "nus", samples=2, sweeps=0, speed=20.0)
    out = tmp_path / "bag"
    assert convert("nuscenes", "--dataroot", str(root), "--scene", "scene-0001", "--out", str(out)) == 0
    rig = load_rig(out / "rig.yaml")
    keyframes = list(nus.NuScenes(root).keyframes("scene-0001"))
    items = list(read_frames(out, rig, ground_truth_topic(rig.lidar_topic)))
    assert len(items) == 2
    for item, key in zip(items, keyframes, strict=True):
        assert set(item.frame.views) == set(nus.CAMERAS) and not item.missing
        for name, view in item.frame.views.items():
            expected = nus.camera_extrinsic(key.lidar, key.cameras[name])
            assert np.allclose(view.T_cam_lidar, expected, atol=1e-9)
            static = nus.static_extrinsic(key.lidar, key.cameras[name])
            moved = 20.0 * abs(key.cameras[name].timestamp_us - key.lidar.timestamp_us) / 1e6
            shift = np.linalg.norm(view.T_cam_lidar[:3, 3] - static[:3, 3])
            assert shift == pytest.approx(moved, rel=0.05)  # the car's travel between sweep and exposure
        assert np.array_equal(item.labels, np.fromfile(key.labels, dtype=np.uint8))


def test_nuscenes_realdata_through_a_bag_keeps_its_overlay_counts(realdata, tmp_path):
    from epmf_ros.ros.bags import read_frames

    root = nuscenes_from_realdata(realdata / "nuscenes_n015_1532402927", tmp_path / "nus")
    out = tmp_path / "bag"
    assert convert("nuscenes", "--dataroot", str(root), "--scene", "scene-real", "--out", str(out)) == 0
    rig = load_rig(out / "rig.yaml")
    (item,) = list(read_frames(out, rig))
    assert len(item.frame.points) == 34_688 and not item.missing
    seen = in_image(item.frame).sum(axis=1)
    assert (seen >= 1).sum() == 20_206 and (seen >= 2).sum() == 1_946
    assert item.frame.views["CAM_BACK"].image.shape == (900, 1600, 3)


# -- bad input -------------------------------------------------------------------------------------------

def _fails_cleanly(capsys, tmp_path: Path, *args: str) -> str:
    out = tmp_path / "bag"
    assert convert(*args, "--out", str(out)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert not out.exists() and not list(tmp_path.glob(".bag*")), "a partial bag was left behind"
    return err


def test_nuscenes_bad_input_stops_with_one_line_and_no_bag(tmp_path, capsys):
    root = write_nuscenes(tmp_path / "nus", samples=2, sweeps=0)
    args = ("nuscenes", "--dataroot", str(root))
    assert "no scene 'scene-9999'" in _fails_cleanly(capsys, tmp_path, *args, "--scene", "scene-9999")
    ds = nus.NuScenes(root)
    keys = list(ds.keyframes("scene-0001"))
    labels = keys[1].labels.read_bytes()
    keys[1].labels.write_bytes(labels[:-3])
    assert "labels for a sweep of" in _fails_cleanly(capsys, tmp_path, *args, "--scene", "scene-0001")
    keys[1].labels.write_bytes(labels)
    points = keys[1].lidar.path.read_bytes()
    keys[1].lidar.path.write_bytes(points[:-6])
    assert "truncated" in _fails_cleanly(capsys, tmp_path, *args, "--scene", "scene-0001")
    keys[1].lidar.path.write_bytes(points)
    (root / "v1.0-mini" / "ego_pose.json").unlink()
    assert "ego_pose.json: table missing" in _fails_cleanly(capsys, tmp_path, *args, "--scene", "scene-0001")


def test_semantickitti_bad_input_stops_with_one_line_and_no_bag(tmp_path, capsys):
    seq = write_kitti_sequence(tmp_path / "08", frames=3)
    scan = seq / "velodyne" / "000002.bin"
    good = scan.read_bytes()
    scan.write_bytes(good[:-2])
    assert "are not rows of 4 float32 columns" in _fails_cleanly(capsys, tmp_path, "semantickitti", str(seq))
    scan.write_bytes(good)
    label = seq / "labels" / "000002.label"
    label.write_bytes(label.read_bytes()[:-8])
    assert "labels for a cloud of" in _fails_cleanly(capsys, tmp_path, "semantickitti", str(seq))
    assert "no P5" in _fails_cleanly(capsys, tmp_path, "semantickitti", str(seq), "--images", "image_5")
    assert "--frames" in _fails_cleanly(capsys, tmp_path, "semantickitti", str(seq), "--frames", "2:9")


def test_a_five_column_scan_in_a_semantickitti_sequence_names_the_layout_not_an_option_convert_lacks(
        tmp_path, capsys):
    seq = write_kitti_sequence(tmp_path / "08", frames=2)
    scan = seq / "velodyne" / "000001.bin"
    xyzi = np.fromfile(scan, dtype=np.float32).reshape(-1, 4)[:4000]
    ring = np.arange(len(xyzi), dtype=np.float32) % 32
    scan.write_bytes(np.column_stack([xyzi, ring]).astype(np.float32).tobytes())
    line = _fails_cleanly(capsys, tmp_path, "semantickitti", str(seq))
    assert "--point-columns" not in line
    assert "000001.bin" in line and "SemanticKITTI" in line and "5" in line


def test_a_truncated_scan_that_happens_to_divide_into_5_columns_is_called_truncated(tmp_path, capsys):
    """Cut mid-row, a 4-column scan may divide into rows of 5 by chance: that is no other layout and no option
    to pass, the file is short."""
    seq = write_kitti_sequence(tmp_path / "08", frames=2)
    scan = seq / "velodyne" / "000001.bin"
    values = np.fromfile(scan, dtype=np.float32)
    keep = next(n for n in range(len(values) - 1, 0, -1) if n % 5 == 0 and n % 4)
    scan.write_bytes(values[:keep].tobytes())
    line = _fails_cleanly(capsys, tmp_path, "semantickitti", str(seq))
    assert "000001.bin" in line
    why = line.split("000001.bin", 1)[1]  # the test's own folder name says "truncated" too
    assert "truncated" in why and "--point-columns" not in why
