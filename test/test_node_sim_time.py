"""The segmenter under use_sim_time: `epmf play --clock` drives its clock from a bag's time, at half and
double speed; with no /clock at all it says so and keeps publishing /diagnostics."""

from __future__ import annotations

import subprocess

import pytest

from epmf_ros.ros.msgs.pointcloud import from_pointcloud2

from . import node_clients as nc
from . import ros_helpers as rh
from .test_node import MS, SEGMENTER, Stamps, Tester, assert_matches, expected, export_small_model, stop

rclpy = pytest.importorskip("rclpy")

CAMERA_TIMEOUT = 1.0  # s of sim time a silent camera is waited for
FRAMES, SILENT_LEFT_AFTER = 10, 6


@pytest.fixture(scope="module")
def sim_node(tmp_path_factory):
    """(tester, process, pipeline, log, domain): the node started with `-p use_sim_time:=true`, no /clock."""
    if not SEGMENTER.exists():
        pytest.skip(f"{SEGMENTER} not installed")
    from epmf_ros.core.engine import Engine
    from epmf_ros.core.fusion import FusionPipeline
    from epmf_ros.core.rig import load_rig

    folder = tmp_path_factory.mktemp("simtime")
    model = export_small_model(folder / "small.onnx")
    # Every frame waits its turn (at double speed on a loaded machine inference may fall behind the bag):
    # what is tested is the clock, not dropping for real time.
    rig_file = rh.write_rig(folder, model.name, **{"sync.camera_timeout": CAMERA_TIMEOUT,
                                                   "output.max_pending": FRAMES})
    rig = load_rig(rig_file)
    pipeline = FusionPipeline(rig, Engine(rig.model_path, rig.providers, rig.threads, len(rig.classes)))
    domain = nc.random_domain()
    log = folder / "segmenter.log"
    command = [str(SEGMENTER), "--ros-args", "--params-file", str(rig_file), "-p", "use_sim_time:=true"]
    process = nc.start(command, log, domain)
    tester = Tester(domain)
    try:
        if not tester.spin_until(tester.connected, 30):
            pytest.fail(f"node did not come up; its log:\n{log.read_text()}")
        yield tester, process, pipeline, log, domain
    finally:
        tester.close()
        stop(process)


def test_without_clock_the_node_says_so_and_diagnostics_go_on(sim_node):
    tester, process, _, log, _ = sim_node
    assert nc.wait_for_log(log, "use_sim_time is true and /clock has not moved", 10, process), log.read_text()
    # The tester did not spin while it read the log: the first statuses it takes now were queued before the
    # warning. Not silent: statuses keep coming, and the newest one says WARN, no /clock.
    mark = len(tester.levels)
    assert tester.spin_until(lambda: len(tester.levels) >= mark + 2 and tester.levels[-1][0] == 1, 5), \
        tester.levels[mark:]
    assert "no /clock" in tester.levels[-1][1]
    assert log.read_text().count("/clock has not moved") <= 3  # throttled: one line per 5 s at most


def test_without_clock_rates_fall_back_to_zero_and_latency_is_not_made_up(sim_node):
    """Defect 3: with ROS time standing at 0, every arrival stayed inside the rate window (the rate grew
    without bound) and every latency read 0.0. Rates are over steady time; frames are not timed before the
    first /clock."""
    tester, process, _, _, _ = sim_node
    points = rh.points(1, 300)
    images = {name: rh.image(1) for name in rh.CAMERAS}
    for _ in range(8):
        tester.publish_frame(Stamps.take(100), points, images)
        tester.spin_until(lambda: False, 0.1)
    assert tester.spin_until(lambda: int(tester.diagnostics.get("clouds/received", 0)) >= 6, 5)
    assert 0 < max(tester.lidar_rates[-3:]) <= 8 / 2.0 + 0.5, tester.lidar_rates[-3:]
    assert tester.diagnostics["latency/p50"] == "nan"
    # 2 s of steady time later the rate window holds no arrival: the rate is 0, not frozen.
    assert tester.spin_until(lambda: tester.lidar_rates[-1] == 0.0, 5), tester.lidar_rates[-5:]
    assert process.poll() is None


def test_the_first_clock_starts_a_time_line_and_is_not_taken_for_silence(sim_node):
    """Defect 4: the jump of ROS time from 0 to the bag's time read as `no PointCloud2 ... for 1700000000 s`
    and a WARN."""
    from rclpy.time import Time
    from rosgraph_msgs.msg import Clock

    tester, process, _, log, _ = sim_node
    clock = tester.node.create_publisher(Clock, "/clock", 10)
    try:
        assert tester.spin_until(lambda: clock.get_subscription_count() > 0, 5)
        mark = len(tester.levels)
        clock.publish(Clock(clock=Time(seconds=1_700_000_000).to_msg()))
        assert nc.wait_for_log(log, "first /clock", 5, process), log.read_text()[-2000:]
        tester.spin_until(lambda: len(tester.levels) >= mark + 3, 3)
        assert "for 1700000000 s" not in log.read_text()
        assert not any(message.startswith("no cloud") for _, message in tester.levels[mark:]), tester.levels
    finally:
        tester.node.destroy_publisher(clock)


@pytest.mark.parametrize("rate", [0.5, 2.0])
def test_a_bag_played_with_clock_is_served_whole_and_a_silent_camera_timed_out_in_sim_time(sim_node, tmp_path,
                                                                                           rate):
    """Every frame served: the first ones whole, those after the left camera fell silent once the camera
    timeout has passed in sim time. The latency of those is the timeout in sim time at either rate (in wall
    time it would be 2.0 s at half speed and 0.5 s at double)."""
    from .test_bags import write_demo_bag

    tester, process, pipeline, log, domain = sim_node
    write_demo_bag(tmp_path / "bag", "mcap", frames=FRAMES, silent_left_after=SILENT_LEFT_AFTER, gt=False,
                   info_tail=CAMERA_TIMEOUT + 0.5)
    stamps = [1_000_000_000 + k * 100 * MS for k in range(FRAMES)]
    for stamp in stamps:  # the second rate replays the same stamps (the node resynchronises)
        tester.labels.pop(stamp, None)
    command = [str(SEGMENTER.parent / "epmf"), "play", str(tmp_path / "bag"), "--rate", str(rate), "--clock"]
    # The tester spins while the bag plays: its labels queue (sensor-data QoS, depth 5) must not overflow.
    player = subprocess.Popen(command, env=nc.node_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
    tester.spin_until(lambda: player.poll() is not None, 60)
    out, err = player.communicate(timeout=10)
    assert player.returncode == 0, err
    assert "every topic has a subscriber after" in out, out
    assert tester.spin_until(lambda: all(s in tester.labels for s in stamps), 5), \
        f"served {[k for k, s in enumerate(stamps) if s in tester.labels]}; log:\n{log.read_text()[-2000:]}"
    # Frame 0 is served but not compared: its first image may beat its CameraInfo (another topic), and a
    # camera without calibration is left out of that frame rather than fused blank.
    for k, stamp in enumerate(stamps[1:], start=1):
        images = {name: rh.image(k) for name in rh.CAMERAS}
        if k >= SILENT_LEFT_AFTER:
            images["left"] = None
        cloud = from_pointcloud2(tester.labels[stamp][1], extras=("label", "confidence"))
        assert_matches(cloud, rh.points(k, 500), expected(pipeline, rh.points(k, 500), images))
    assert tester.spin_until(lambda: int(tester.diagnostics.get("frames/degraded", 0)) >= FRAMES - SILENT_LEFT_AFTER,
                             5)
    p99 = float(tester.diagnostics["latency/p99"]) / 1000
    assert CAMERA_TIMEOUT - 0.1 < p99 < CAMERA_TIMEOUT + 0.5, f"latency p99 {p99:.2f} s at rate {rate}"
    # Defect 3: after the bag (and its /clock) ended, the rate stayed frozen at its last value.
    assert tester.spin_until(lambda: tester.lidar_rates and tester.lidar_rates[-1] == 0.0, 5), \
        tester.lidar_rates[-5:]
    assert process.poll() is None
