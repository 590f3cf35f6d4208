"""`epmf record`: write live topics to a rosbag2, for machines without `ros2 bag` (the demo records the
node's labelled output with it, then evaluates the recording)."""

from __future__ import annotations

import argparse
import difflib
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from epmf_ros.base.errors import InputError
from epmf_ros.base.outputs import output_folder
from epmf_ros.ros.interrupt import StopRequest, init_rclpy
from epmf_ros.ros.play import message_class


def checked_type(topic: str, msgtype: str, typestore: Any) -> str:
    """A message type both the bag writer and rclpy know, or an InputError with the nearest known name."""
    if msgtype not in typestore.types:
        close = difflib.get_close_matches(msgtype, list(typestore.types), n=1, cutoff=0.6)
        expected = " (expected package/msg/Name, e.g. sensor_msgs/msg/Image)"
        hint = f" (did you mean {close[0]}?)" if close else expected
        raise InputError(f"{topic}: unknown message type {msgtype!r}{hint}")
    try:
        message_class(msgtype)
    except (InputError, ValueError):
        raise InputError(
            f"{topic}: message type {msgtype} is not installed in this ROS environment") from None
    return msgtype


def parse_topics(topics: list[str], typestore: Any) -> tuple[list[str], dict[str, str]]:
    """`TOPIC[=TYPE]` arguments -> the topic names, and the types given up front (checked)."""
    names, types = [], {}
    for item in topics:
        name, sep, msgtype = item.partition("=")
        if not name.startswith("/"):
            raise InputError(f"--topic {item!r}: expected an absolute topic name such as /points")
        names.append(name)
        if sep:
            types[name] = checked_type(name, msgtype, typestore)
    return names, types


def matching_qos(node: Any, topic: str) -> Any:
    """Reliable when every publisher is (a reliable reader misses nothing), else best effort, which also
    hears best-effort sensor publishers."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    publishers = node.get_publishers_info_by_topic(topic)
    reliable = publishers and all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    policy = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(depth=100, reliability=policy)


def discover(node: Any, executor: Any, topics: list[str], types: dict[str, str], stop: StopRequest,
             timeout: float, typestore: Any) -> dict[str, str]:
    """The type of every topic, from its first publisher; fewer when a stop is requested meanwhile."""
    types = dict(types)
    deadline = time.monotonic() + timeout
    if len(types) < len(topics):
        waiting = ", ".join(t for t in topics if t not in types)
        print(f"waiting up to {timeout:.0f} s for a publisher on {waiting}", file=sys.stderr, flush=True)
    while not stop.requested and len(types) < len(topics):
        known = dict(node.get_topic_names_and_types())
        for topic in topics:
            if topic in known and topic not in types and node.get_publishers_info_by_topic(topic):
                types[topic] = checked_type(topic, known[topic][0], typestore)
        if len(types) < len(topics) and time.monotonic() > deadline:
            missing = ", ".join(t for t in topics if t not in types)
            raise InputError(f"no publisher appeared within {timeout:.0f} s on: {missing}")
        executor.spin_once(timeout_sec=0.1)
    return types


class Recording(NamedTuple):
    counts: dict[str, int]  # messages written, per topic
    interrupted: bool  # SIGINT or SIGTERM ended it, not --duration or --count


def record(
    topics: list[str],
    out: Path,
    storage: str = "mcap",
    duration: float | None = None,
    count: int | None = None,
    discovery_timeout: float = 30.0,
) -> Recording:
    """Record `topics` until `duration` seconds pass, `count` messages of the first topic arrive, or SIGINT /
    SIGTERM. Interrupted at any moment after the bag is opened, the bag is closed whole (metadata included),
    with the topics known by then, possibly empty."""
    from rclpy.executors import SingleThreadedExecutor
    from rosbags.rosbag2 import StoragePlugin, Writer

    from epmf_ros.ros.bags import jazzy_typestore

    output_folder(out, "--out", new=True)
    typestore = jazzy_typestore()
    topics, typed_up_front = parse_topics(topics, typestore)
    plugins = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
    counts = dict.fromkeys(topics, 0)
    with StopRequest() as stop:
        import rclpy

        init_rclpy()
        node = rclpy.create_node("epmf_record")
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        writer = None
        try:
            types = discover(node, executor, topics, typed_up_front, stop, discovery_timeout, typestore)
            writer = Writer(out, version=Writer.VERSION_LATEST, storage_plugin=plugins[storage])
            writer.open()
            for topic in (t for t in topics if t in types):
                _subscribe(node, writer, topic, types[topic], topic in typed_up_front, typestore, counts)
            if not stop.requested:
                print(f"recording {plural(len(types), 'topic')} to {out}", file=sys.stderr, flush=True)
            _spin_until_done(
                executor, stop, duration, lambda: count is not None and counts[topics[0]] >= count)
        finally:
            if writer is not None:
                writer.close()
            node.destroy_node()
            rclpy.try_shutdown()
    return Recording(counts, stop.requested)


def _subscribe(node: Any, writer: Any, topic: str, msgtype: str, typed_up_front: bool, typestore: Any,
               counts: dict[str, int]) -> None:
    """Write every message of `topic` to the bag as it comes (raw bytes, receive time), counted."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    connection = writer.add_connection(topic, msgtype, typestore=typestore)

    def write(data: bytes) -> None:
        writer.write(connection, time.time_ns(), bytes(data))
        counts[topic] += 1

    # A topic typed up front may have no publisher yet: best effort hears whichever kind comes.
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT) if typed_up_front \
        else matching_qos(node, topic)
    node.create_subscription(message_class(msgtype), topic, write, qos, raw=True)


def _spin_until_done(
    executor: Any, stop: StopRequest, duration: float | None, enough: Callable[[], bool]
) -> None:
    """Spin until a stop is requested, `duration` seconds pass, or `enough()`."""
    end = None if duration is None else time.monotonic() + duration
    while not stop.requested and (end is None or time.monotonic() < end) and not enough():
        executor.spin_once(timeout_sec=0.05)


def run(args: argparse.Namespace) -> int:
    counts, interrupted = record(list(args.topic), Path(args.out), args.storage, args.duration, args.count,
                                 args.discovery_timeout)
    summary = ", ".join(f"{topic}: {n}" for topic, n in counts.items())
    print(f"recorded {args.out} ({summary})", file=sys.stderr)
    if interrupted:  # as every interrupted command: a line saying so, and 130
        print(f"epmf record: interrupted: {args.out} holds {plural(sum(counts.values()), 'message')}",
              file=sys.stderr)
        return 130
    return 0


def plural(count: int, noun: str) -> str:
    """`1 topic`, `2 topics`."""
    return f"{count} {noun}" if count == 1 else f"{count} {noun}s"


def register(subparsers: argparse._SubParsersAction) -> None:
    """The `epmf record` subcommand and its options."""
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
                        help="seconds to wait for each topic's first publisher")
    parser.set_defaults(run=run)
