"""`epmf play BAG`: publish a bag's topics on their recorded schedule with rclpy, for machines without
`ros2 bag`. Messages go out as the bag stores them (serialized CDR), so any message type the ROS
installation knows plays, and nothing is decoded on the way."""

from __future__ import annotations

import argparse
import importlib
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
                      help="seconds to wait after creating the publishers, for discovery")
    play.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="SECONDS",
                      help="first wait up to this long until every topic has a subscriber (default: don't)")
    play.set_defaults(run=run)


def message_class(msgtype: str) -> type:
    """`sensor_msgs/msg/PointCloud2` -> the rclpy message class."""
    package, _, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        raise InputError(f"message type {msgtype} is not installed in this ROS environment") from None


def run(args: argparse.Namespace) -> int:
    """Publish the bag (once, or `--loop` until interrupted); 0 when it played or Ctrl-C stopped it, 1 when
    nothing was played."""
    if not args.rate > 0:
        raise InputError(f"--rate must be positive, got {args.rate}")
    import rclpy
    from rclpy.qos import QoSProfile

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
            # Reliable, as `ros2 bag play` offers: it matches reliable and best-effort subscribers alike.
            publishers = {c.topic: node.create_publisher(message_class(c.msgtype), c.topic, QoSProfile(depth=10))
                          for c in connections}
            deadline = time.monotonic() + args.wait_for_subscribers
            while time.monotonic() < deadline and not stop.requested and not all(
                    p.get_subscription_count() for p in publishers.values()):
                time.sleep(0.05)
            stop.sleep(args.delay)  # the subscribers' side of discovery completes a little after ours
            total = 0
            while not stop.requested:
                count, seconds = _play_once(reader, connections, publishers, args.rate, stop)
                total += count
                ended = " (interrupted)" if stop.requested else ""
                print(f"played {count} messages in {seconds:.1f} s from {args.bag}{ended}", flush=True)
                if not args.loop:
                    break
            return 0 if total or stop.requested else 1
        finally:
            reader.close()
            rclpy.try_shutdown()


def _play_once(reader: Any, connections: list, publishers: dict, rate: float, stop: StopRequest) -> tuple[int, float]:
    start = time.monotonic()
    first = None
    count = 0
    for connection, timestamp, raw in reader.messages(connections=connections):
        first = timestamp if first is None else first
        if stop.sleep(start + (timestamp - first) / NS_PER_S / rate - time.monotonic()):
            break
        publishers[connection.topic].publish(bytes(raw))
        count += 1
    return count, time.monotonic() - start
