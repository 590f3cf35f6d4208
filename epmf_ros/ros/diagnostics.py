"""The node's counts, its recent history, its /diagnostics key-value pairs (README.md, "/diagnostics", lists
the keys) and its one level: how it is doing now.

Kept apart from the node so that what it reports reads as one table: namespaced keys without spaces or
units, rates in Hz, latencies and processing times in ms, counts since start. Rates count the arrivals of
the last window of steady time (whatever the ROS clock does: sim time standing at 0 with no /clock, or
frozen after a bag ended), so a topic that stops reads 0 a window later. Latencies are ROS time from a
cloud's arrival to its labels, so a bag played with --clock is judged by the bag's time; a cloud that came
before the first /clock (ROS time 0 under use_sim_time) is not timed. The status is named by the node's
fully qualified name (`/car1/segmenter: fusion`), its hardware_id the rig's LiDAR frame.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.sync import SyncStats
from epmf_ros.ros.parts import Part
from epmf_ros.ros.qos import output_qos, overriding

LATENCY_WINDOW = 500  # frames the latency percentiles are taken over


@dataclass
class NodeCounts:
    """What the node counted since it started; the synchroniser counts its own drops (SyncStats)."""

    clouds: int = 0
    published: int = 0
    dropped_behind: int = 0  # inference slower than the LiDAR: the oldest waiting frame made way
    dropped_bad: int = 0  # bad input, or any error while processing the frame
    degraded: int = 0  # published with a camera missing
    off_clock_clouds: int = 0
    off_clock_images: int = 0
    bad_info: int = 0  # CameraInfo invalid or too large
    unusable_points: int = 0  # not finite or out of range: published unlabelled
    skipped_no_subscriber: int = 0  # output.lazy: not inferred, no subscription matched any output


def diagnostic_values(counts: NodeCounts, stats: SyncStats, rates: dict[str, float], latencies: deque[float],
                      pipeline_times: deque[float], processing_times: deque[float] | None = None
                      ) -> dict[str, str | int]:
    """The /diagnostics key-value pairs: input rates (Hz, per resolved topic), latencies and times (ms), then
    the counts."""
    p50, p99 = percentiles(latencies)
    pipeline_p50, _ = percentiles(pipeline_times)
    processing_p50, processing_p99 = percentiles(processing_times or deque())
    return {
        **{f"rate/{topic.lstrip('/')}": f"{rate:.2f}" for topic, rate in sorted(rates.items())},
        "latency/p50": f"{p50:.1f}",
        "latency/p99": f"{p99:.1f}",
        "pipeline/p50": f"{pipeline_p50:.1f}",
        "processing/p50": f"{processing_p50:.1f}",
        "processing/p99": f"{processing_p99:.1f}",
        "clouds/received": counts.clouds,
        "frames/published": counts.published,
        "frames/skipped/no_subscriber": counts.skipped_no_subscriber,
        "frames/dropped/inference_behind": counts.dropped_behind,
        "frames/dropped/bad_input": counts.dropped_bad,
        "frames/dropped/sync": stats.clouds_dropped_late + stats.clouds_dropped_overflow,
        "frames/dropped/off_clock": counts.off_clock_clouds,
        "frames/degraded": counts.degraded,
        **{f"camera/{name}/missing": count for name, count in stats.missing.items()},
        "images/dropped/off_clock": counts.off_clock_images,
        "camera_info/dropped": counts.bad_info,
        "points/unusable": counts.unusable_points,
    }


def account(counts: NodeCounts, stats: SyncStats, pending: int) -> str:
    """Where every cloud went, one line for the log at stop: received, published, and each reason a cloud
    was not (`pending`: frames still waiting when the node stopped)."""
    sync = stats.clouds_dropped_late + stats.clouds_dropped_overflow
    lazy = f", {counts.skipped_no_subscriber} skipped (output.lazy: no subscriber)" \
        if counts.skipped_no_subscriber else ""
    return (f"account: {counts.clouds} clouds received, {counts.published} published ({counts.degraded} "
            f"degraded); not published: {counts.dropped_behind} inference behind, {counts.dropped_bad} bad input, "
            f"{sync} sync (late or queue overflow), {counts.off_clock_clouds} off clock, {pending} pending at stop"
            f"{lazy}")


def percentiles(seconds: deque[float]) -> tuple[float, float]:
    """p50 and p99 in ms; NaN before the first frame."""
    if not seconds:
        return float("nan"), float("nan")
    p50, p99 = np.percentile(np.array(seconds) * 1000, [50, 99])
    return float(p50), float(p99)


def _latency_window() -> deque[float]:
    return deque(maxlen=LATENCY_WINDOW)


@dataclass
class NodeStats(Part):
    """The counts since configure, and what happened recently, by the node's clock (ROS ns)."""

    counts: NodeCounts = field(default_factory=NodeCounts)
    degraded_at: deque[int] = field(default_factory=deque)  # ROS times of recent degraded frames
    arrivals: dict[str, deque[int]] = field(default_factory=dict)  # steady ns of arrivals in the rate window
    latencies: deque[float] = field(default_factory=_latency_window)  # cloud received -> labels published (s)
    pipeline_times: deque[float] = field(default_factory=_latency_window)  # FusionPipeline alone (s)
    # One frame on the worker, from its matched messages to its messages published (s, steady clock).
    processing_times: deque[float] = field(default_factory=_latency_window)

    def arrived(self, topic: str) -> None:
        """A message on `topic` (its resolved name) came now, for its rate (by the steady clock)."""
        self.arrivals.setdefault(topic, deque()).append(time.monotonic_ns())

    def processing_p99(self) -> float:
        """The per-frame processing time's p99 (ms) over the window; NaN before the first frame."""
        return percentiles(self.processing_times)[1]

    def reset(self, now_ns: int) -> None:
        """Times from an old time line say nothing of this one; the counts stay."""
        self.degraded_at.clear()
        self.arrivals.clear()

    def values(self, stats: SyncStats, now: int, window: float) -> dict[str, str | int]:
        """The /diagnostics pairs, with rates over the last `window` seconds of steady time and degraded
        frames over the last `window` seconds of the node's clock (`now`, ROS ns)."""
        steady_oldest = time.monotonic_ns() - window * NS_PER_S
        rates = {topic: len(_prune(times, steady_oldest)) / window for topic, times in self.arrivals.items()}
        _prune(self.degraded_at, now - window * NS_PER_S)
        return diagnostic_values(self.counts, stats, rates, self.latencies, self.pipeline_times,
                                 self.processing_times)


def _prune(times: deque[int], oldest: float) -> deque[int]:
    """`times` without those before `oldest` (the oldest first, so from the left)."""
    while times and times[0] < oldest:
        times.popleft()
    return times


def processing_health(p99_ms: float, warn_ms: float, error_ms: float) -> tuple[bytes, str] | None:
    """ERROR or WARN when the processing p99 (ms) exceeds `error_ms` or `warn_ms` (0: that level off);
    None when within both (or before the first frame)."""
    for level, limit in ((DiagnosticStatus.ERROR, error_ms), (DiagnosticStatus.WARN, warn_ms)):
        if limit and p99_ms > limit:  # NaN before the first frame compares False
            return level, f"processing p99 {p99_ms:.1f} ms above {limit:g} ms"
    return None


def health(state: str, clock_silence: float, cloud_silence: float, lidar_timeout: float, lidar_topic: str,
           degraded: bool, processing: tuple[bytes, str] | None = None) -> tuple[bytes, str]:
    """The level and message of a configured node: a stuck sim clock first, then processing over its
    ERROR threshold, a silent LiDAR, processing over its WARN threshold, then degraded frames of the last
    window (not ever)."""
    if clock_silence:
        return DiagnosticStatus.WARN, f"use_sim_time: no /clock for {clock_silence:.0f} s"
    if state != "active":
        return DiagnosticStatus.OK, state
    if processing and processing[0] == DiagnosticStatus.ERROR:
        return processing
    if cloud_silence > lidar_timeout:
        return DiagnosticStatus.WARN, f"no cloud on {lidar_topic}"
    if processing:
        return processing
    if degraded:
        return DiagnosticStatus.WARN, "degraded frames (a camera silent)"
    return DiagnosticStatus.OK, "ok"


Report = tuple[bytes, str, dict[str, Any], str]  # level, message, values, hardware id


class DiagnosticsPublisher:
    """/diagnostics on the node's steady clock (a stuck sim clock must not silence it), one status a tick,
    as `report()` gives it, stamped by the node's clock; its period may change on the running node."""

    def __init__(self, node: Any, steady: Any, period: float, report: Callable[[], Report]) -> None:
        self.node, self.steady, self.report = node, steady, report
        self.publisher = node.create_publisher(DiagnosticArray, "/diagnostics", output_qos(10),
                                               qos_overriding_options=overriding())
        self.timer = node.create_timer(period, self.publish, clock=steady)

    def set_period(self, period: float) -> None:
        self.node.destroy_timer(self.timer)
        self.timer = self.node.create_timer(period, self.publish, clock=self.steady)

    def publish(self) -> None:
        level, message, values, hardware_id = self.report()
        pairs = [KeyValue(key=key, value=str(value)) for key, value in values.items()]
        name = f"{self.node.get_fully_qualified_name()}: fusion"  # /car1/segmenter apart from /car2/segmenter
        status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                                  values=pairs)
        array_msg = DiagnosticArray(status=[status])
        array_msg.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(array_msg)
