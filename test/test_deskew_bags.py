"""Per-point time from the PointCloud2, through frame assembly (node, eval and segment share it): read in each
unit, and used by `epmf eval` and `epmf segment` on a rolling-sweep bag."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import yaml

from epmf_ros.core.deskew import PoseSamples, deskew
from epmf_ros.core.ego_motion import compensated
from epmf_ros.core.geometry import project_points
from epmf_ros.core.rig import load_rig
from epmf_ros.core.sync import MatchedSet
from epmf_ros.ros.frames import assemble
from epmf_ros.ros.msgs.pointcloud import build_cloud, make_header, make_pointcloud2
from epmf_ros.sim.lidar import beam_model
from epmf_ros.sim.simulate import Simulator
from epmf_ros.tools.cli import main

from . import ros_helpers as rh
from .sim_helpers import write_scaled_rig
from .test_evaluate import tiny_model

pytest.importorskip("sensor_msgs")

SPEED = 20.0
DELAY_NS = 45_000_000


def moving_samples() -> PoseSamples:
    """The car at SPEED along x, poses at 100 Hz over [0, 0.1] s."""
    stamps = np.arange(0, 110_000_000, 10_000_000, dtype=np.int64)
    poses = np.repeat(np.eye(4)[None], len(stamps), axis=0)
    poses[:, 0, 3] = SPEED * stamps / 1e9
    return PoseSamples(stamps, poses)


@pytest.mark.parametrize("unit, scale, dtype", [("s", 1.0, np.float32), ("ms", 1e3, np.float64),
                                                ("us", 1e6, np.uint32), ("ns", 1e9, np.uint32)])
def test_the_pointcloud_time_field_is_read_in_each_unit_and_moves_each_point(tmp_path, unit, scale, dtype):
    rig = rh.test_rig(tmp_path, **{"lidar.time_field": "t", "lidar.time_unit": unit})
    xyzi = rh.points(0, n=500)
    seconds = np.linspace(0.0, 0.099, len(xyzi))
    raw = seconds * scale
    raw = (np.round(raw) if np.issubdtype(dtype, np.integer) else raw).astype(dtype)
    columns = {name: xyzi[:, k] for k, name in enumerate(("x", "y", "z", "intensity"))} | {"t": raw}
    cloud = make_pointcloud2(build_cloud(columns), make_header(0, "lidar"))
    samples = moving_samples()
    matched = MatchedSet(0, cloud, {}, {}, np.eye(4), {}, samples)
    frame = assemble(matched, rig).frame
    # a point fired t after the stamp, on a car moving at SPEED along x, is SPEED * t further on
    expected = xyzi[:, :3] + np.outer(seconds, [SPEED, 0.0, 0.0])
    assert np.abs(frame.points[:, :3] - expected).max() < 1e-4
    np.testing.assert_array_equal(frame.measured, xyzi)  # what is published stays as measured
    # without the key: today's frame
    plain = assemble(matched, rh.test_rig(tmp_path)).frame
    assert plain.measured is None and np.array_equal(plain.points, xyzi)


def rolling_bag(tmp_path):
    """A two-frame rolling-sweep bag at SPEED with cameras at DELAY_NS, and rigs that read it per sweep and
    per point."""
    from epmf_ros.ros.sim_bag import write_sim_bag

    base = write_scaled_rig(tmp_path / "base.yaml", 0.25)
    rigs = {}
    for mode, keys in (("sweep", {}), ("point", {"time_field": "time"})):
        document = yaml.safe_load(base.read_text())
        params = document["segmenter"]["ros__parameters"]
        params["ego_motion"] = {"topic": "/ego_pose"}
        params.setdefault("lidar", {}).update(keys)
        rigs[mode] = tmp_path / f"{mode}.yaml"
        rigs[mode].write_text(yaml.safe_dump(document))
    lidar = beam_model("hdl64e", azimuth_steps=512, range_noise=0.0)
    sim = Simulator(load_rig(base), seed=2, lidar=lidar, frames_per_scene=2, speed=SPEED,
                    camera_delay_ns=DELAY_NS)
    write_sim_bag(tmp_path / "bag", sim, range(2), progress=False)
    return sim, rigs


def expected_pixels(sim: Simulator, index: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of each point of frame `index` carried from its own time to the camera's (-1
    outside)."""
    frame = sim.frame(index)
    stamps, poses = zip(*frame.poses, strict=True)
    samples = PoseSamples(np.array(stamps, dtype=np.int64), np.stack(poses))
    at_stamp = deskew(frame.scan.points[:, :3], frame.scan.time.astype(np.float64), frame.stamp_ns, samples,
                      np.eye(4))
    camera = sim.rig.cameras[0]
    T = compensated(camera.T_cam_lidar, np.eye(4), frame.pose, frame.camera_pose)
    p = project_points(at_stamp, T, camera.intrinsics)
    width, height = camera.intrinsics.width, camera.intrinsics.height
    inside = p.in_front & (p.u >= 0) & (p.u < width) & (p.v >= 0) & (p.v < height)
    return np.where(inside, np.floor(p.v), -1), np.where(inside, np.floor(p.u), -1)


def test_eval_and_segment_on_a_rolling_sweep_bag_carry_each_point_to_the_cameras_time(tmp_path, capsys):
    sim, rigs = rolling_bag(tmp_path)
    model = tiny_model(tmp_path / "t.onnx")
    saved = {}
    for mode, rig in rigs.items():
        rc = main(["segment", "--bag", str(tmp_path / "bag"), "--rig", str(rig), "--model", str(model),
                   "--out", str(tmp_path / f"seg_{mode}"), "--no-progress"])
        assert rc == 0, capsys.readouterr().err
        saved[mode] = [np.load(p) for p in sorted((tmp_path / f"seg_{mode}" / "bag").glob("*.npz"))]
        rc = main(["eval", "--bag", str(tmp_path / "bag"), "--rig", str(rig), "--model", str(model),
                   "--report", str(tmp_path / f"eval_{mode}"),
                   "--save-predictions", str(tmp_path / f"pred_{mode}"), "--no-progress"])
        assert rc == 0, capsys.readouterr().err
    assert len(saved["point"]) == len(saved["sweep"]) == 2
    for k, (point, sweep) in enumerate(zip(saved["point"], saved["sweep"], strict=True)):
        rows, cols = expected_pixels(sim, k)
        labelled = point["row"] >= 0
        assert labelled.sum() > 1000
        # the pixel of each labelled point is where its own time puts it (a pixel edge may go either way)
        same = (point["row"] == rows) & (point["col"] == cols)
        assert np.mean(same[labelled]) > 0.99
        # the per-sweep reading puts most of them elsewhere: 0.45 m of travel, more at the sweep's ends
        both = labelled & (sweep["row"] >= 0)
        assert np.mean(point["col"][both] != sweep["col"][both]) > 0.5
    # eval scores by the range as measured, and labels as segment does
    evaluated = sorted((tmp_path / "pred_point").rglob("*.npz"))
    assert len(evaluated) == 2
    first = np.load(evaluated[0])
    measured = sim.frame(0).scan.points[:, :3].astype(np.float64)
    assert np.allclose(first["range_m"], np.linalg.norm(measured, axis=1), atol=1e-4)
    np.testing.assert_array_equal(first["label"], saved["point"][0]["label"])


def test_a_rolling_bag_names_its_time_field_and_the_instant_one_has_none(tmp_path):
    from epmf_ros.ros.bags import open_bag
    from epmf_ros.ros.sim_bag import write_sim_bag

    rig = load_rig(write_scaled_rig(tmp_path / "rig.yaml", 0.25))
    lidar = beam_model("hdl64e", azimuth_steps=256)
    for name, instant in (("rolling", False), ("instant", True)):
        sim = Simulator(rig, seed=1, lidar=lidar, instant_sweep=instant)
        write_sim_bag(tmp_path / name, sim, range(1), progress=False)
        reader = open_bag(tmp_path / name)
        try:
            fields = {c.topic: None for c in reader.connections}
            for connection, _, raw in reader.messages():
                if connection.topic == rig.lidar_topic:
                    msg = reader.deserialize(raw, connection.msgtype)
                    fields[connection.topic] = [f.name for f in msg.fields]
        finally:
            reader.close()
        assert ("time" in fields[rig.lidar_topic]) is not instant
        assert ("/ego_pose" in fields) is not instant


def test_a_frame_without_views_keeps_its_measured_points_through_replace():
    from epmf_ros.core.frame import Frame

    frame = Frame(points=np.zeros((2, 4), np.float32), measured=np.ones((2, 4), np.float32))
    assert np.array_equal(replace(frame, stamp_ns=5).measured_points, np.ones((2, 4)))


def test_the_nodes_synchroniser_waits_for_poses_over_the_whole_sweep(tmp_path):
    """make_sync is what the node's intake builds: with a time field its pose lead covers the sweep."""
    from epmf_ros.ros.frames import make_sync

    timed = rh.test_rig(tmp_path, **{"lidar.time_field": "t", "ego_motion.topic": "/ego_pose"})
    sync = make_sync(timed)
    sync.add_cloud(0, "cloud")
    sync.add_image("front", 0, "image")
    sync.add_image("left", 0, "image")
    assert sync.add_pose(0, np.eye(4)) == [] and sync.add_pose(60_000_000, np.eye(4)) == []
    (matched,) = sync.add_pose(100_000_000, np.eye(4))  # the sweep's end: 100 ms after its start
    assert len(matched.sweep_poses.stamps_ns) == 3
    plain = make_sync(rh.test_rig(tmp_path, **{"ego_motion.topic": "/ego_pose"}))
    plain.add_cloud(0, "cloud")
    plain.add_image("front", 0, "image")
    plain.add_image("left", 0, "image")
    (released,) = plain.add_pose(60_000_000, np.eye(4))  # without: past the images' reach (slop 30 ms)
    assert released.sweep_poses is None
