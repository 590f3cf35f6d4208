"""Facts of the platform, each stated once: the cores this process may use and nanoseconds per second."""

from __future__ import annotations

import os

NS_PER_S = 1_000_000_000  # stamps are integer nanoseconds (ROS, rosbags, datasets)


def available_cores() -> int:
    """Cores this process may run on (the affinity mask, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1
