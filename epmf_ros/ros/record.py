"""`epmf record`: write live topics to a rosbag2, for machines without `ros2 bag` (the demo records the
node's labelled output with it, then evaluates the recording)."""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import time
from pathlib import Path
from typing import Any

from epmf_ros.errors import InputError


def message_class(msgtype: str) -> Any:
    """`sensor_msgs/msg/PointCloud2` -> the rclpy message class."""
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def matching_qos(node: Any, topic: str) -> Any:
    """Reliable when every publisher is (a reliable reader misses nothing), else best effort, which also
    hears best-effort sensor publishers."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    publishers = node.get_publishers_info_by_topic(topic)
    reliable = publishers and all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    policy = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(depth=100, reliability=policy)


def record(
    topics: list[str], out: Path, storage: str = "mcap", duration: float | None = None, count: int | None = None,
    discovery_timeout: float = 30.0,
) -> dict[str, int]:
    """Record `topics` until `duration` seconds pass, `count` messages of the first topic arrive, or SIGINT /
    SIGTERM. Returns the number of messages written per topic."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosbags.rosbag2 import StoragePlugin, Writer

    from epmf_ros.ros.bags import jazzy_typestore

    if out.exists():
        raise InputError(f"{out}: exists already; a bag is written to a new folder")
    plugins = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
    rclpy.init()
    node = rclpy.create_node("epmf_record")
    stop = False

    def request_stop(*_: Any) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    types: dict[str, str] = {}
    for i, topic in enumerate(topics):
        name, sep, msgtype = topic.partition("=")
        topics[i] = name
        if sep:
            types[name] = msgtype
    typed_up_front = set(types)
    deadline = time.monotonic() + discovery_timeout
    while not stop and len(types) < len(topics):
        known = dict(node.get_topic_names_and_types())
        for topic in topics:
            if topic in known and topic not in types and node.get_publishers_info_by_topic(topic):
                types[topic] = known[topic][0]
        if time.monotonic() > deadline:
            missing = ", ".join(t for t in topics if t not in types)
            node.destroy_node()
            rclpy.try_shutdown()
            raise InputError(f"no publisher appeared within {discovery_timeout:.0f} s on: {missing}")
        executor.spin_once(timeout_sec=0.1)

    writer = Writer(out, version=Writer.VERSION_LATEST, storage_plugin=plugins[storage])
    writer.open()
    typestore = jazzy_typestore()
    counts = dict.fromkeys(topics, 0)
    for topic in topics:
        connection = writer.add_connection(topic, types[topic], typestore=typestore)

        def write(data: bytes, topic: str = topic, connection: Any = connection) -> None:
            writer.write(connection, time.time_ns(), bytes(data))
            counts[topic] += 1

        # A topic typed up front may have no publisher yet: best effort hears whichever kind comes.
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT) if topic in typed_up_front else (
            matching_qos(node, topic))
        try:
            cls = message_class(types[topic])
        except (ImportError, AttributeError, ValueError):
            raise InputError(f"{topic}: unknown message type {types[topic]!r}") from None
        node.create_subscription(cls, topic, write, qos, raw=True)
    print(f"recording {len(topics)} topics to {out}", file=sys.stderr, flush=True)
    end = None if duration is None else time.monotonic() + duration
    try:
        while not stop and (end is None or time.monotonic() < end) and (count is None or counts[topics[0]] < count):
            executor.spin_once(timeout_sec=0.05)
    finally:
        writer.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return counts


def run(args: argparse.Namespace) -> int:
    counts = record(list(args.topic), Path(args.out), args.storage, args.duration, args.count, args.discovery_timeout)
    summary = ", ".join(f"{topic}: {n}" for topic, n in counts.items())
    print(f"recorded {args.out} ({summary})", file=sys.stderr)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "record", help="record live topics to a rosbag2 (for machines without ros2 bag)",
        description="Writes the given topics to a new rosbag2 until --duration, --count or Ctrl-C.",
    )
    parser.add_argument("--topic", action="append", required=True, metavar="TOPIC[=TYPE]",
                        help="topic to record (repeatable); with its type (sensor_msgs/msg/Image) it is "
                             "subscribed at once, best effort, else after its first publisher appears")
    parser.add_argument("--out", required=True, help="the new bag folder")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--count", type=int, help="stop after this many messages of the first topic")
    parser.add_argument("--discovery-timeout", type=float, default=30.0,
                        help="seconds to wait for each topic's first publisher (default 30)")
    parser.set_defaults(run=run)
