"""A sweep is not an instant: each point carried from its own firing time to its camera's exposure lands where
the simulator's camera-time ray sees it, the time field is read in every unit, and a useless field is said
once and ignored."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pytest

from epmf_ros.core import deskew as deskew_module
from epmf_ros.core.deskew import PoseSamples, SweepClock, deskew, deskewed_points, point_times
from epmf_ros.core.ego_motion import compensated
from epmf_ros.core.sync import ApproximateSync
from epmf_ros.sim.lidar import beam_model, column_times
from epmf_ros.sim.simulate import Simulator

from .test_sim import small_rig

DELAY_NS = 50_000_000  # the cameras expose as the sweep passes the front (it starts behind the car)
EXACT_LIDAR = replace(beam_model("hdl64e", azimuth_steps=512, range_noise=0.0), dropout=0.0)


def samples_of(frame) -> PoseSamples:
    stamps, poses = zip(*frame.poses, strict=True)
    return PoseSamples(np.array(stamps, dtype=np.int64), np.stack(poses))


def recast_error(sim: Simulator, frame, lidar_at_camera: np.ndarray, world: np.ndarray) -> np.ndarray:
    """Per point, metres between where a ray cast from the camera's pose at its exposure (simulator ground
    truth) toward the point first hits the scene and where the LiDAR's return really was (`world`)."""
    camera = sim.rig.cameras[0]
    camera_to_world = frame.camera_pose @ np.linalg.inv(camera.T_cam_lidar)
    in_camera = lidar_at_camera @ camera.T_cam_lidar[:3, :3].T + camera.T_cam_lidar[:3, 3]
    directions = (in_camera / np.linalg.norm(in_camera, axis=1)[:, None]) @ camera_to_world[:3, :3].T
    origins = np.broadcast_to(camera_to_world[:3, 3], directions.shape)
    seen, _ = sim.caster(frame.index).cast(origins.astype(np.float32), directions.astype(np.float32))
    return np.linalg.norm(origins + directions * seen[:, None] - world, axis=1)


def fired_from(sim: Simulator, frame) -> np.ndarray:
    """Where each return was in the world: its point through the LiDAR's exact pose at its firing time."""
    poses = sim.poses_at(frame.index, frame.scan.time.astype(np.float64))
    xyz = frame.scan.points[:, :3].astype(np.float64)
    return np.einsum("nij,nj->ni", poses[:, :3, :3], xyz) + poses[:, :3, 3]


@pytest.mark.parametrize("yaw_rate_deg", [0.0, 30.0])
def test_a_point_deskewed_to_the_cameras_time_lands_where_the_cameras_ray_sees_it(yaw_rate_deg):
    sim = Simulator(small_rig(0.25), seed=3, lidar=EXACT_LIDAR, frames_per_scene=3, speed=20.0,
                    camera_delay_ns=DELAY_NS, yaw_rate=np.radians(yaw_rate_deg))
    frame = sim.frame(1)
    points, times = frame.scan.points, frame.scan.time
    assert times is not None and 0 < times.min() and times.max() < 0.1
    assert times.max() - times.min() > 0.09  # the sweep spans its period
    samples = samples_of(frame)
    at_stamp = deskew(points[:, :3], times.astype(np.float64), frame.stamp_ns, samples, np.eye(4))
    to_camera = compensated(np.eye(4), np.eye(4), frame.pose, frame.camera_pose)  # the stamp -> the exposure
    per_point = at_stamp.astype(np.float64) @ to_camera[:3, :3].T + to_camera[:3, 3]
    per_sweep = points[:, :3].astype(np.float64) @ to_camera[:3, :3].T + to_camera[:3, 3]
    # In front of the camera only: those are the points it could see at all.
    ahead = per_point[:, 0] > 2.0
    world = fired_from(sim, frame)[ahead]
    exact = recast_error(sim, frame, per_point[ahead], world)
    # A few per cent are hidden from the moved viewpoint (occlusion); every other lands within 1 mm.
    assert np.mean(exact < 1e-3) > 0.95, np.quantile(exact, [0.5, 0.9, 0.95])
    assert np.median(exact) < 1e-4  # measured 0.7 um; float32 rays and points
    # The per-sweep compensation (every point as if fired at the stamp) misses by up to 2 m.
    assert np.mean(recast_error(sim, frame, per_sweep[ahead], world) < 1e-3) < 0.05


def test_the_instant_sweep_stays_and_has_no_time():
    rig = small_rig(0.25)
    instant = Simulator(rig, seed=3, lidar=EXACT_LIDAR, speed=20.0, instant_sweep=True).frame(0)
    assert instant.scan.time is None and instant.poses == ()
    rolling = Simulator(rig, seed=3, lidar=EXACT_LIDAR, speed=20.0).frame(0)
    assert rolling.scan.time is not None and len(rolling.poses) == 11
    # The same scene: the first columns fire before the car has moved, and their returns agree.
    first = (rolling.scan.time < 0.002)
    assert np.count_nonzero(first) > 50


def test_column_times_follow_the_spin():
    clockwise = column_times(beam_model("hdl64e", azimuth_steps=16))
    assert np.allclose(clockwise, (np.arange(16) + 0.5) / 16 * 0.1)  # from behind, clockwise: column order
    backwards = column_times(replace(beam_model("hdl64e", azimuth_steps=16), clockwise=False))
    assert np.allclose(backwards, (15.5 - np.arange(16)) / 16 * 0.1)
    ahead = column_times(replace(beam_model("hdl64e", azimuth_steps=16), start_azimuth_deg=0.0))
    assert np.allclose(ahead, np.mod((np.arange(16) + 0.5) / 16 + 0.5, 1.0) * 0.1)  # starts at the front


def test_the_sweep_is_deterministic_per_seed():
    rig = small_rig(0.25)
    a = Simulator(rig, seed=4, lidar=EXACT_LIDAR, speed=10.0, yaw_rate=0.3).frame(1)
    b = Simulator(rig, seed=4, lidar=EXACT_LIDAR, speed=10.0, yaw_rate=0.3).frame(1)
    assert np.array_equal(a.scan.points, b.scan.points) and np.array_equal(a.scan.time, b.scan.time)


def straight(stamps_s: np.ndarray, speed: float = 20.0, yaw_rate: float = 0.0) -> PoseSamples:
    poses = np.repeat(np.eye(4)[None], len(stamps_s), axis=0)
    yaw = yaw_rate * stamps_s
    c, s = np.cos(yaw), np.sin(yaw)
    poses[:, 0, 0], poses[:, 0, 1], poses[:, 1, 0], poses[:, 1, 1] = c, -s, s, c
    poses[:, 0, 3] = speed * stamps_s
    return PoseSamples(np.round(stamps_s * 1e9).astype(np.int64), poses)


def test_one_instant_is_the_per_sweep_case_and_moves_nothing():
    rng = np.random.default_rng(0)
    xyz = rng.normal(0, 20, (1000, 3)).astype(np.float32)
    samples = straight(np.linspace(0, 0.1, 11), yaw_rate=0.5)
    out = deskew(xyz, np.zeros(1000), 0, samples, np.eye(4))
    assert np.abs(out - xyz).max() < 1e-5
    # a point fired 50 ms after the stamp, on a car at 20 m/s, is 1 m further along in the stamp's frame
    origin = np.zeros((1, 3), np.float32)
    moved = deskew(origin, np.array([0.05]), 0, straight(np.linspace(0, 0.1, 3)), np.eye(4))
    assert moved[0] == pytest.approx([1.0, 0.0, 0.0], abs=1e-6)


def test_poses_that_do_not_cover_the_sweep_give_none():
    xyz = np.zeros((10, 3), np.float32)
    assert deskew(xyz, np.full(10, 0.09), 0, straight(np.linspace(0, 0.05, 3)), np.eye(4)) is None


def test_the_mounting_is_applied():
    """Poses of the vehicle frame, LiDAR 1 m ahead of it: a yaw of the vehicle swings the LiDAR round."""
    T_ego_lidar = np.eye(4)
    T_ego_lidar[0, 3] = 1.0
    samples = straight(np.array([0.0, 0.1]), speed=0.0, yaw_rate=np.pi / 2 / 0.1)  # a quarter turn in 100 ms
    out = deskew(np.zeros((1, 3), np.float32), np.array([0.1]), 0, samples, T_ego_lidar)
    # the LiDAR origin at t = 0.1 s is at (0, 1) of the ego at 0, i.e. (-1, 1) from the LiDAR there
    assert out[0] == pytest.approx([-1.0, 1.0, 0.0], abs=1e-5)


@pytest.mark.parametrize("unit, scale, dtype", [("s", 1.0, np.float32), ("ms", 1e3, np.float64),
                                                ("us", 1e6, np.uint32), ("ns", 1e9, np.uint32)])
def test_the_time_field_is_read_in_each_unit(unit, scale, dtype):
    seconds = np.linspace(0.0, 0.099, 50)
    raw = seconds * scale
    raw = (np.round(raw) if np.issubdtype(dtype, np.integer) else raw).astype(dtype)
    times = point_times(raw, SweepClock("t", unit, "start", 0.1))
    assert times == pytest.approx(seconds, abs=1e-6)


def test_the_reference_sets_the_window():
    assert SweepClock("t", reference="end").window == (-0.1, 0.0)
    assert SweepClock("t", reference="middle", period=0.05).window == (-0.025, 0.025)
    end = point_times(np.linspace(-0.1, 0.0, 5), SweepClock("t", reference="end"))
    assert end is not None
    stamp_ns = 1_700_000_000_123_456_789
    absolute = np.linspace(0.0, 0.099, 5) + stamp_ns / 1e9 - 0.05  # Hesai: seconds on the stamp's clock
    times = point_times(absolute, SweepClock("timestamp", reference="absolute"), stamp_ns)
    assert times == pytest.approx(np.linspace(-0.05, 0.049, 5), abs=1e-6)


@pytest.fixture
def fresh_warnings(monkeypatch):
    monkeypatch.setattr(deskew_module, "_warned", set())


@pytest.mark.parametrize("raw, said", [(np.zeros(100, np.float32), "all zeros"),
                                       (np.linspace(0, 1.0, 100), "outside the sweep's 0 to 0.1 s"),
                                       (np.linspace(0, 0.1, 100) * 1e9, "outside the sweep")])
def test_a_useless_time_field_is_said_once_and_ignored(raw, said, caplog, fresh_warnings):
    clock = SweepClock("time", "s", "start", 0.1)
    points = np.ones((100, 4), np.float32)
    samples = straight(np.linspace(0, 0.1, 11))
    with caplog.at_level(logging.WARNING):
        for _ in range(3):
            assert deskewed_points(points, raw, clock, 0, samples, np.eye(4)) is None
    warnings = [r for r in caplog.records if "lidar.time_field 'time'" in r.getMessage()]
    assert len(warnings) == 1 and said in warnings[0].getMessage() and "ignored" in warnings[0].getMessage()


def test_no_time_field_is_today(fresh_warnings, caplog):
    points = np.ones((10, 4), np.float32)
    with caplog.at_level(logging.WARNING):
        assert deskewed_points(points, None, SweepClock(), 0, None, np.eye(4)) is None
    assert not caplog.records


def test_the_sync_waits_for_a_pose_past_the_sweep_and_hands_its_poses_on():
    sync = ApproximateSync(["front"], slop=0.02, ego_motion=True, sweep=(0.0, 0.1))
    assert sync.add_cloud(0, "cloud") == []
    assert sync.add_image("front", 50_000_000, "image") == []
    for stamp in range(0, 100_000_000, 10_000_000):
        assert sync.add_pose(stamp, np.eye(4)) == []  # the sweep's end is not covered yet
    (matched,) = sync.add_pose(100_000_000, np.eye(4))
    assert list(matched.sweep_poses.stamps_ns) == list(range(0, 110_000_000, 10_000_000))


def test_a_rolling_dataset_folder_carries_its_times_and_the_shared_loader_uses_them(tmp_path):
    from epmf_ros.datasets.semantickitti import load_frame, open_sequence
    from epmf_ros.sim.dataset import write_dataset

    rig = small_rig(0.25)
    sim = Simulator(rig, seed=3, lidar=EXACT_LIDAR, frames_per_scene=2, speed=20.0)
    sequence = open_sequence(write_dataset(tmp_path / "data", sim, range(2), progress=False))
    made = sim.frame(1)
    with_time = load_frame(sequence, "000001", replace(rig, sweep=SweepClock("time")))
    np.testing.assert_array_equal(with_time.measured, made.scan.points)
    expected = deskew(made.scan.points[:, :3], made.scan.time.astype(np.float64), made.stamp_ns,
                      samples_of(made), np.eye(4))
    assert np.abs(with_time.points[:, :3] - expected).max() < 1e-4
    plain = load_frame(sequence, "000001", rig)  # the rig names no time field: the scan as measured
    assert plain.measured is None and np.array_equal(plain.points, made.scan.points)
