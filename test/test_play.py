"""`epmf play` against a subscriber that exists before it starts: nothing lost at the start (it waits for
discovery, bounded and said), and /clock from the bag's time with `--clock`."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from . import node_clients as nc

rclpy = pytest.importorskip("rclpy")

EPMF = Path(sys.executable).parent / "epmf"
LISTENER_DEPTH = 100  # more messages than any bag these tests play on one topic
QUIET = 0.5  # s without a message after `epmf play` exited: nothing more is coming
TOPICS = ["/points", "/front/image", "/front/camera_info", "/left/image", "/left/camera_info"]


class Listener:
    """Best-effort subscriptions (as the segmenter's) on the demo bag's topics and /clock, counting what comes.
    Their queues hold more than a test plays: on a loaded core the listener falls behind by more than the
    segmenter's 5 frames and would drop them itself (seen: frames 2-7 of 40 lost after 0 and 1 came), which
    is not what these tests ask of `epmf play`."""

    def __init__(self, domain: int):
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import CameraInfo, Image, PointCloud2

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("play_listener", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.counts = dict.fromkeys(TOPICS, 0)
        self.last_arrival = time.monotonic()
        self.clock: list[int] = []
        best_effort = QoSProfile(depth=LISTENER_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
        types = {"/points": PointCloud2, "/front/image": Image, "/left/image": Image,
                 "/front/camera_info": CameraInfo, "/left/camera_info": CameraInfo}
        for topic, msg_type in types.items():
            self.node.create_subscription(msg_type, topic, lambda msg, topic=topic: self._count(topic),
                                          best_effort)
        self.node.create_subscription(Clock, "/clock", self._on_clock, best_effort)

    def _count(self, topic: str) -> None:
        self.counts[topic] += 1
        self.last_arrival = time.monotonic()

    def _on_clock(self, msg) -> None:
        self.clock.append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def play(self, args: list[str], domain: int) -> str:
        """Run `epmf play`, spinning meanwhile; its stdout."""
        player = subprocess.Popen([str(EPMF), "play", *args], env=nc.node_env(domain), stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        end = 60
        while player.poll() is None and end > 0:
            self.executor.spin_once(timeout_sec=0.01)
            end -= 0.01
        # What is still in flight: until nothing came for QUIET s since it exited (a loaded core delivers
        # the last messages late).
        exited = time.monotonic()
        while time.monotonic() < exited + 10 and time.monotonic() - max(exited, self.last_arrival) < QUIET:
            self.executor.spin_once(timeout_sec=0.01)
        out, err = player.communicate(timeout=10)
        assert player.returncode == 0, err
        return out

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def listener():
    if not EPMF.exists():
        pytest.skip(f"{EPMF} not installed")
    domain = nc.random_domain()
    listening = Listener(domain)
    try:
        yield listening, domain
    finally:
        listening.close()


def test_play_waits_for_its_subscribers_and_loses_no_first_message(listener, tmp_path):
    from .test_bags import write_demo_bag

    listening, domain = listener
    write_demo_bag(tmp_path / "bag", "mcap", frames=40, gt=False)
    out = listening.play([str(tmp_path / "bag"), "--rate", "4", "--delay", "0"], domain)  # the wait alone
    assert "waiting up to 5 s for subscribers of 5 topics" in out
    assert "every topic has a subscriber after" in out
    assert listening.counts == dict.fromkeys(TOPICS, 40), listening.counts


def test_clock_follows_the_bags_time(listener, tmp_path):
    from .test_bags import write_demo_bag

    listening, domain = listener
    write_demo_bag(tmp_path / "bag", "mcap", frames=10, gt=False)
    listening.play([str(tmp_path / "bag"), "--rate", "2", "--clock", "100"], domain)
    clock = listening.clock
    # From the first message's time (cloud 0 recorded at 1.002 s) to the last one's (1.910 s), never back.
    assert clock and all(b >= a for a, b in zip(clock, clock[1:], strict=False))
    assert 1_000_000_000 <= clock[0] <= 1_010_000_000 and 1_900_000_000 <= clock[-1] <= 1_911_000_000
    # 100 Hz of wall time at rate 2 over 0.45 s: about 45 ticks, beside the one before each of 50 messages
    # (best effort, depth 5: a burst may lose some).
    assert 30 <= len(clock) <= 120, len(clock)
