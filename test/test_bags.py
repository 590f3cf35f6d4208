"""rosbag2 reading and writing: frames through the node's sync, ground truth by stamp, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from epmf_ros.base.errors import InputError
from epmf_ros.ros.bags import BagWriter, ReadStats, read_frames
from epmf_ros.ros.msgs.camera_info import make_camera_info
from epmf_ros.ros.msgs.image import make_image
from epmf_ros.ros.msgs.pointcloud import build_cloud, make_header, make_pointcloud2

from . import ros_helpers as rh

MS = 1_000_000


def cloud_msg(points, stamp, ts, labels=None):
    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "intensity": points[:, 3]}
    if labels is not None:
        columns["label"] = labels
    return make_pointcloud2(build_cloud(columns), make_header(stamp, "lidar", ts), typestore=ts)


def write_demo_bag(path, storage, frames=6, silent_left_after=None, gt=True, info_tail=0.0):
    """10 Hz clouds; cameras 8 ms after each cloud; GT recorded after the cloud; `left` may fall silent;
    front's CameraInfo goes on at 10 Hz for `info_tail` s after the last frame (the bag's time runs on)."""
    with BagWriter(path, storage) as bag:
        ts = bag.typestore
        for k in range(round(info_tail * 10)):
            t = 1_000_000_000 + (frames + k) * 100 * MS
            bag.write("/front/camera_info", make_camera_info(rh.intrinsics(), make_header(t, "front", ts), ts), t)
        for k in range(frames):
            t = 1_000_000_000 + k * 100 * MS
            pts = rh.points(k, 500)
            bag.write("/points", cloud_msg(pts, t, ts), t + 2 * MS)
            for j, name in enumerate(rh.CAMERAS):
                if name == "left" and silent_left_after is not None and k >= silent_left_after:
                    continue
                header = make_header(t + 8 * MS, name, ts)
                bag.write(f"/{name}/camera_info", make_camera_info(rh.intrinsics(), header, ts), t + (9 + j) * MS)
                bag.write(f"/{name}/image", make_image(rh.image(k), header, typestore=ts), t + (9 + j) * MS)
            if gt:
                labels = (np.arange(500) % 7 + k).astype(np.uint16)
                bag.write("/points_gt", cloud_msg(pts, t, ts, labels), t + 20 * MS)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_read_frames_with_ground_truth(tmp_path, storage):
    write_demo_bag(tmp_path / "bag", storage)
    rig = rh.test_rig(tmp_path)
    stats = ReadStats()
    items = list(read_frames([tmp_path / "bag"], rig, gt_topic="/points_gt", stats=stats))
    assert [i.frame.stamp_ns for i in items] == [1_000_000_000 + k * 100 * MS for k in range(6)]
    for k, item in enumerate(items):
        np.testing.assert_array_equal(item.frame.points, rh.points(k, 500))
        np.testing.assert_array_equal(item.labels, np.arange(500) % 7 + k)
        assert set(item.frame.views) == {"front", "left"} and not item.degraded
        np.testing.assert_array_equal(item.frame.views["front"].image, rh.image(k))
    assert stats.frames == 6 and stats.skipped == [] and stats.without_gt == 0


def test_silent_camera_gives_degraded_frames_deterministically(tmp_path):
    write_demo_bag(tmp_path / "bag", "sqlite3", frames=12, silent_left_after=4, gt=False)
    rig = rh.test_rig(tmp_path)
    runs = [[(i.frame.stamp_ns, i.missing) for i in read_frames(tmp_path / "bag", rig)] for _ in range(2)]
    assert runs[0] == runs[1] and len(runs[0]) == 12
    assert [missing for _, missing in runs[0]] == [()] * 4 + [("left",)] * 8


def test_gt_on_the_lidar_topic_itself(tmp_path):
    with BagWriter(tmp_path / "bag") as bag:
        ts = bag.typestore
        header = make_header(5 * MS, "front", ts)
        bag.write("/front/camera_info", make_camera_info(rh.intrinsics(), header, ts), 1)
        bag.write("/front/image", make_image(rh.image(0), header, typestore=ts), 2)
        bag.write("/left/image", make_image(rh.image(0), header, typestore=ts), 2)
        bag.write("/points", cloud_msg(rh.points(0, 50), 5 * MS, ts, np.full(50, 9, np.uint16)), 3)
    rig = rh.test_rig(tmp_path)
    (item,) = read_frames(tmp_path / "bag", rig, gt_topic="/points")
    assert (item.labels == 9).all() and item.missing == ("left",)  # left: image but never a CameraInfo


def test_bad_frames_are_skipped_with_a_reason(tmp_path):
    with BagWriter(tmp_path / "bag", "mcap") as bag:
        ts = bag.typestore
        for k, pts in enumerate([rh.points(0, 20), np.zeros((0, 4), np.float32), rh.points(1, 20)]):
            bag.write("/points", cloud_msg(pts, (k + 1) * 100 * MS, ts), (k + 1) * 100 * MS)
        bag.write("/front/image", make_image(rh.image(0), make_header(0, "f", ts), typestore=ts), 1)
        bag.write("/left/image", make_image(rh.image(0), make_header(0, "f", ts), typestore=ts), 1)
    reasons = []
    items = list(read_frames(tmp_path / "bag", rh.test_rig(tmp_path), on_skip=reasons.append))
    assert len(items) == 2 and len(reasons) == 1 and "PointCloud2 is empty" in reasons[0]


def test_missing_topic_missing_bag_and_truncated_bag(tmp_path):
    rig = rh.test_rig(tmp_path)
    write_demo_bag(tmp_path / "bag", "sqlite3", gt=False)
    with pytest.raises(InputError, match="no topic /points_gt"):
        list(read_frames(tmp_path / "bag", rig, gt_topic="/points_gt"))
    with pytest.raises(InputError, match="bag not found"):
        list(read_frames(tmp_path / "nope", rig))
    for storage in ("sqlite3", "mcap"):
        path = tmp_path / f"cut_{storage}"
        write_demo_bag(path, storage, frames=20)
        (data,) = [p for p in path.iterdir() if p.suffix in (".db3", ".mcap")]
        blob = data.read_bytes()
        data.write_bytes(blob[: len(blob) // 2])
        with pytest.raises(InputError) as error:
            list(read_frames(path, rig, gt_topic="/points_gt"))
        assert str(path) in str(error.value) and "\n" not in str(error.value)


def test_writer_refuses_existing_folder_and_bad_storage(tmp_path):
    with pytest.raises(InputError, match="exists already"):
        BagWriter(tmp_path)
    with pytest.raises(InputError, match="sqlite3 or mcap"):
        BagWriter(tmp_path / "x", "rosbag1")


def test_compressed_image_topics(tmp_path):
    from epmf_ros.ros.msgs.image import make_compressed_image

    with BagWriter(tmp_path / "bag") as bag:
        ts = bag.typestore
        for name in rh.CAMERAS:
            header = make_header(3 * MS, name, ts)
            bag.write(f"/{name}/camera_info", make_camera_info(rh.intrinsics(), header, ts), 1)
            bag.write(f"/{name}/image", make_compressed_image(rh.image(0), header, "png", typestore=ts), 2)
        bag.write("/points", cloud_msg(rh.points(0, 50), 0, ts), 3)
    overrides = {f"camera.{name}.compressed": True for name in rh.CAMERAS}
    (item,) = read_frames(tmp_path / "bag", rh.test_rig(tmp_path, **overrides))
    np.testing.assert_array_equal(item.frame.views["left"].image, rh.image(0))
    with pytest.raises(InputError, match="carries sensor_msgs/msg/CompressedImage, expected sensor_msgs/msg/Image"):
        list(read_frames(tmp_path / "bag", rh.test_rig(tmp_path)))


def test_rig_intrinsics_stand_in_for_a_missing_camera_info(tmp_path):
    with BagWriter(tmp_path / "bag") as bag:
        ts = bag.typestore
        for name in rh.CAMERAS:
            bag.write(f"/{name}/image", make_image(rh.image(0), make_header(0, name, ts), typestore=ts), 1)
        bag.write("/points", cloud_msg(rh.points(0, 50), 0, ts), 2)
    K = [v for row in rh.K for v in row]
    overrides = {}
    for name in rh.CAMERAS:
        overrides.update({f"camera.{name}.intrinsics.width": rh.WIDTH, f"camera.{name}.intrinsics.height": rh.HEIGHT,
                          f"camera.{name}.intrinsics.K": K})
    (item,) = read_frames(tmp_path / "bag", rh.test_rig(tmp_path, **overrides))
    assert not item.degraded and item.frame.views["front"].intrinsics.width == rh.WIDTH
