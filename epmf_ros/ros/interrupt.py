"""Ctrl-C for the tools that talk to DDS: a flag their loops poll, never an exception mid-call.

rclpy's own handler shuts the context down and then raises KeyboardInterrupt wherever the main thread is, so
a publish or a bag write in flight dies with RCLError or leaves a bag without its metadata. Here SIGINT and
SIGTERM only set `requested`; the loop finishes its step, closes what it opened and returns.
"""

from __future__ import annotations

import signal
import time
from types import FrameType
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """Install with `with StopRequest() as stop:`; pass `rclpy.init(signal_handler_options=NO)` inside."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.requested = True

    def __enter__(self) -> StopRequest:
        for signum in SIGNALS:
            self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        # Once stopping, the process is on its way out: more Ctrl-Cs (a terminal's and `ros2 launch`'s own)
        # must not turn a clean end into a KeyboardInterrupt during the last prints.
        for signum, handler in self._previous.items():
            signal.signal(signum, signal.SIG_IGN if self.requested else handler)

    def sleep(self, seconds: float, step: float = 0.05) -> bool:
        """Sleep up to `seconds`, waking early on a stop request; True when one came."""
        end = time.monotonic() + seconds
        while not self.requested and (left := end - time.monotonic()) > 0:
            time.sleep(min(step, left))
        return self.requested


def init_rclpy() -> None:
    """rclpy.init without rclpy's signal handlers: a StopRequest owns SIGINT and SIGTERM."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
