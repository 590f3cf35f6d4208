"""The node's managed parts: what each of them does at the node's lifecycle steps.

Modelled on rclpy's lifecycle managed entities (`LifecycleNodeMixin.add_managed_entity`): a part is built
by the node's `configure` (its constructor is its configure step), and the node loops over its parts for
every later step, so a new part (a TF listener, a decode pool, another output) is one more entry in that
list rather than one more line in each step. Every step defaults to nothing.
"""

from __future__ import annotations

import threading
from typing import Any

JOIN_TIMEOUT = 5.0  # s a part's thread may take to finish the work in flight (a frame, a decode) at cleanup


def join_thread(thread: threading.Thread) -> None:
    """Wait for a part's thread to end, unless it is the caller's own (a part stopped from its own thread)."""
    if thread.is_alive() and thread is not threading.current_thread():
        thread.join(timeout=JOIN_TIMEOUT)


class Part:
    """One piece of a configured node's state, with the lifecycle steps it takes part in."""

    def activate(self) -> None:
        """Frames start flowing (subscriptions made)."""

    def deactivate(self) -> None:
        """Frames stop flowing; what waits is dropped, the model stays loaded."""

    def reset(self, now_ns: int) -> None:
        """A new time line from `now_ns` (ROS time): at configure, at activate and when ROS time jumps,
        everything held from the old time line is forgotten."""

    def apply(self, rig: Any) -> None:
        """The rig with new live values (`ros2 param set`), in force from the next frame."""

    def cleanup(self) -> None:
        """Released: threads joined, publishers destroyed."""
