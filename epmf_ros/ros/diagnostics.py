"""The node's counts and its /diagnostics key-value pairs (README.md, "/diagnostics", lists the keys).

Kept apart from the node so that what it reports reads as one table: namespaced keys without spaces or
units, rates in Hz, latencies in ms, counts since start.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from epmf_ros.core.sync import SyncStats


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


def diagnostic_values(counts: NodeCounts, stats: SyncStats, rates: dict[str, float], latencies: deque[float],
                      pipeline_times: deque[float]) -> dict[str, str | int]:
    """The /diagnostics key-value pairs: input rates (Hz, per topic), latencies (ms), then the counts."""
    p50, p99 = percentiles(latencies)
    pipeline_p50, _ = percentiles(pipeline_times)
    return {
        **{f"rate/{topic.lstrip('/')}": f"{rate:.2f}" for topic, rate in sorted(rates.items())},
        "latency/p50": f"{p50:.1f}",
        "latency/p99": f"{p99:.1f}",
        "pipeline/p50": f"{pipeline_p50:.1f}",
        "clouds/received": counts.clouds,
        "frames/published": counts.published,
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


def percentiles(seconds: deque[float]) -> tuple[float, float]:
    """p50 and p99 in ms; NaN before the first frame."""
    if not seconds:
        return float("nan"), float("nan")
    p50, p99 = np.percentile(np.array(seconds) * 1000, [50, 99])
    return float(p50), float(p99)
