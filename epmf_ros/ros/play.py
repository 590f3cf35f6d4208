"""`epmf play BAG`: publish a bag's topics on their recorded schedule with rclpy, for machines without
`ros2 bag`. Messages go out as the bag stores them (serialized CDR), so any message type the ROS
installation knows plays, and nothing is decoded on the way.

Before the first message it waits (bounded, `--wait-for-subscribers`, 5 s by default) until every topic has
a matched subscriber, or discovery has settled with some topics unsubscribed: a message published before
discovery matched a subscriber is lost to it. With `--clock [HZ]` it publishes /clock from the bag's time, as
`ros2 bag play --clock` does, so that nodes under use_sim_time run on the bag's clock. `/tf_static` goes out
transient local (latched), as its real publishers and `ros2 bag play` send it, so that a node started after
the bag's first message still receives the TF tree."""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path
from typing import Any

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import NS_PER_S
from epmf_ros.ros.interrupt import StopRequest, init_rclpy


def register(subparsers: Any) -> None:
    """The `epmf play` subcommand and its options."""
    play = subparsers.add_parser(
        "play", help="publish a bag's topics on their recorded schedule",
        description="Publish a rosbag2 (sqlite3 or mcap) with rclpy on its recorded schedule, like "
                    "`ros2 bag play` on a machine without ros2cli.",
    )
    play.add_argument("bag", metavar="BAG", help="rosbag2 folder")
    play.add_argument("--rate", type=float, default=1.0, help="playback speed factor")
    play.add_argument("--loop", action="store_true", help="start again at the end, until interrupted")
    play.add_argument("--topics", nargs="+", metavar="TOPIC", help="play only these topics")
    play.add_argument("--delay", type=float, default=0.5,
                      help="seconds to wait after the wait for subscribers, before the first message")
    play.add_argument("--wait-for-subscribers", type=float, default=WAIT_FOR_SUBSCRIBERS, metavar="SECONDS",
                      help="wait up to this long until every topic has a subscriber, "
                           "or discovery has settled "
                           f"(default {WAIT_FOR_SUBSCRIBERS:g}; 0: don't)")
    play.add_argument("--clock", type=float, nargs="?", const=CLOCK_HZ, default=None, metavar="HZ",
                      help=f"publish /clock from the bag's time at HZ (default {CLOCK_HZ:g}) of wall time, "
                           "for nodes under use_sim_time")
    play.set_defaults(run=run)


WAIT_FOR_SUBSCRIBERS = 5.0  # s; the issue measured 22 of 40 clouds lost without a wait
SETTLE = 1.0  # s without a new match, once some topic matched: discovery has settled
CLOCK_HZ = 40.0  # as `ros2 bag play --clock`


def message_class(msgtype: str) -> type:
    """`sensor_msgs/msg/PointCloud2` -> the rclpy message class."""
    package, _, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        hint = " (the set-up builds it: `make test`, or python interfaces/install_tf2_msgs.py)" \
            if package == "tf2_msgs" else ""
        raise InputError(f"message type {msgtype} is not installed in this ROS environment{hint}") from None


def topic_qos(topic: str) -> Any:
    """Reliable, as `ros2 bag play` offers (it matches reliable and best-effort subscribers alike); /tf_static
    also transient local, as its publishers latch it."""
    from rclpy.qos import QoSProfile

    from epmf_ros.ros.tf_messages import TF_STATIC_TOPIC, static_qos

    return static_qos() if topic == TF_STATIC_TOPIC else QoSProfile(depth=10)


def run(args: argparse.Namespace) -> int:
    """Publish the bag (once, or `--loop` until interrupted); 0 when it played, 1 when nothing was played,
    130 when Ctrl-C or SIGTERM stopped it."""
    if not args.rate > 0:
        raise InputError(f"--rate must be positive, got {args.rate}")
    if args.clock is not None and not args.clock > 0:
        raise InputError(f"--clock must be a positive rate in Hz, got {args.clock:g}")
    if args.wait_for_subscribers < 0 or args.delay < 0:
        raise InputError("--wait-for-subscribers and --delay must not be negative")
    import rclpy

    from epmf_ros.ros.bags import open_bag

    reader = open_bag(Path(args.bag))
    connections = [c for c in reader.connections if not args.topics or c.topic in args.topics]
    missing = sorted(set(args.topics or ()) - {c.topic for c in connections})
    if missing:
        raise InputError(f"{args.bag}: bag has no topic {', '.join(missing)}")
    if not connections:
        raise InputError(f"{args.bag}: bag holds no messages")
    with StopRequest() as stop:
        init_rclpy()
        try:
            node = rclpy.create_node("epmf_play")
            publishers = {
                c.topic: node.create_publisher(message_class(c.msgtype), c.topic, topic_qos(c.topic))
                for c in connections
            }
            clock = SimClock(node, args.clock, args.rate) if args.clock else None
            # sim-time nodes want /clock too
            waited = {**publishers, "/clock": clock.publisher} if clock else publishers
            wait_for_subscribers(waited, args.wait_for_subscribers, stop)
            stop.sleep(args.delay)  # the subscribers' side of discovery completes a little after ours
            total = 0
            while not stop.requested:
                count, seconds = _play_once(reader, connections, publishers, args.rate, stop, clock)
                total += count
                ended = " (interrupted)" if stop.requested else ""
                print(f"played {count} messages in {seconds:.1f} s from {args.bag}{ended}", flush=True)
                if not args.loop:
                    break
            if stop.requested:  # as every interrupted command: a line saying so, and 130
                print("epmf play: interrupted", file=sys.stderr, flush=True)
                return 130
            return 0 if total else 1
        finally:
            reader.close()
            rclpy.try_shutdown()


def wait_for_subscribers(publishers: dict[str, Any], timeout: float, stop: StopRequest) -> None:
    """Wait until every publisher has a matched subscriber, or the matches have not changed for SETTLE s
    after the first, or `timeout` s have passed; say which and how long it took."""
    if timeout <= 0:
        return
    print(f"waiting up to {timeout:g} s for subscribers of {len(publishers)} topics", flush=True)
    start = time.monotonic()
    matched: set[str] = set()
    changed = start
    while not stop.requested and (now := time.monotonic()) - start < timeout:
        now_matched = {topic for topic, p in publishers.items() if p.get_subscription_count()}
        if now_matched != matched:
            matched, changed = now_matched, now
        if len(matched) == len(publishers) or (matched and now - changed >= SETTLE):
            break
        time.sleep(0.05)
    waited = time.monotonic() - start
    unmatched = sorted(set(publishers) - matched)
    if not unmatched:
        print(f"every topic has a subscriber after {waited:.1f} s", flush=True)
    else:
        why = "discovery settled" if matched and waited < timeout else "no more waiting"
        print(f"{why} after {waited:.1f} s; no subscriber on {', '.join(unmatched)}", flush=True)


class SimClock:
    """/clock from the bag's time: sim time = the first message's timestamp + wall time since the start x
    rate, published every 1 / hz s of wall time and just before each message (so no message is ahead of
    it)."""

    def __init__(self, node: Any, hz: float, rate: float):
        from rclpy.qos import QoSProfile
        from rosgraph_msgs.msg import Clock

        self.message = Clock
        self.publisher = node.create_publisher(Clock, "/clock", QoSProfile(depth=1))
        self.period = 1.0 / hz
        self.rate = rate
        self.next_tick = 0.0
        self.last = 0  # ns of the last /clock published

    def publish(self, sim_ns: int) -> None:
        # Never back: a tick that woke late may already be past the next message's timestamp.
        self.last = max(int(sim_ns), self.last)
        msg = self.message()
        msg.clock.sec, msg.clock.nanosec = divmod(self.last, NS_PER_S)
        self.publisher.publish(msg)

    def run_until(self, wall: float, start: float, first_ns: int, stop: StopRequest) -> bool:
        """Tick until wall time `wall`; True when stopped."""
        while (left := wall - time.monotonic()) > 0:
            if self.next_tick <= time.monotonic():
                self.publish(first_ns + (time.monotonic() - start) * self.rate * NS_PER_S)
                self.next_tick = time.monotonic() + self.period
            if stop.sleep(min(left, self.next_tick - time.monotonic())):
                return True
        return stop.requested


def _play_once(reader: Any, connections: list, publishers: dict, rate: float, stop: StopRequest,
               clock: SimClock | None = None) -> tuple[int, float]:
    start = time.monotonic()
    first = None
    count = 0
    if clock is not None:
        clock.last = 0  # each pass (--loop) starts the bag's time again: the one jump back
    for connection, timestamp, raw in reader.messages(connections=connections):
        first = timestamp if first is None else first
        due = start + (timestamp - first) / NS_PER_S / rate
        if clock is not None:
            if clock.run_until(due, start, first, stop):
                break
            clock.publish(timestamp)
        elif stop.sleep(due - time.monotonic()):
            break
        publishers[connection.topic].publish(bytes(raw))
        count += 1
    return count, time.monotonic() - start
