"""The node's clock watched: sim time standing still, and ROS time jumping back or changing source.

Under use_sim_time every time-out, rate and latency waits on /clock, so a /clock that never comes must be
said, not read as silence; and a bag played again under sim time starts a new time line, on which nothing
the node held from the old one is valid. So does the first /clock: ROS time jumping forward from 0 (sim
time before any /clock) to a bag's time is no silence of 1.7e9 s. Any other forward jump is time that
passed, and silence is then what it says.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.clock import Clock, ClockChange, JumpHandle, JumpThreshold, TimeJump
from rclpy.duration import Duration

from epmf_ros.base.system import NS_PER_S
from epmf_ros.ros.throttle import Throttle

CLOCK_SILENCE = 2.0  # s of steady time with sim time standing still before the node says so
TIME_JUMP = 0.1  # s: ROS time going back by more is a new time line (a bag played again under sim time)
FIRST_CLOCK_JUMP = 1.0  # s: forward jumps this large are looked at (is it the first /clock?)


class ClockWatch:
    """When the node's clock last moved (by the monotonic clock), and the one test of "sim time is stuck"."""

    def __init__(self, clock: Clock, throttle: Throttle) -> None:
        self.clock, self.throttle = clock, throttle
        self.restart()

    def now_ns(self) -> int:
        """The node's clock: ROS time, sim time under use_sim_time."""
        return self.clock.now().nanoseconds

    def restart(self) -> None:
        """Watch from now: loading a model or a jump is no time that sim time stood still."""
        self.seen = (self.now_ns(), time.monotonic())  # (ROS time, when it last moved)

    def silence(self) -> float:
        """Seconds sim time has stood still when past CLOCK_SILENCE; 0 when it moves or is not in use."""
        still = time.monotonic() - self.seen[1]
        return still if self.clock.ros_time_is_active and still >= CLOCK_SILENCE else 0.0

    def check(self, now: int) -> float:
        """`silence()` after seeing the clock at `now`, warned (throttled) when not 0."""
        if now != self.seen[0]:
            self.seen = (now, time.monotonic())
            return 0.0
        still = self.silence()
        if still:
            self.throttle.warn(f"use_sim_time is true and /clock has not moved for {still:.0f} s (ROS time "
                               f"{now / NS_PER_S:.1f} s): camera timeouts, rates and latencies wait on it")
        return still


def watch_jumps(clock: Clock, callback: Callable[[TimeJump], Any]) -> JumpHandle:
    """Call `callback` after ROS time goes back by more than TIME_JUMP, forward by more than
    FIRST_CLOCK_JUMP, or switches source (use_sim_time set); keep the handle, or the callback goes with it.
    `new_time_line` tells which of these start a new time line."""
    threshold = JumpThreshold(min_forward=Duration(seconds=FIRST_CLOCK_JUMP),
                              min_backward=Duration(seconds=-TIME_JUMP), on_clock_change=True)
    return clock.create_jump_callback(threshold, post_callback=callback)


def is_first_clock(jump: TimeJump, now_ns: int) -> bool:
    """ROS time came forward from exactly 0: sim time's first /clock (`now_ns`: ROS time after the jump)."""
    return jump.delta.nanoseconds > 0 and now_ns - jump.delta.nanoseconds == 0


def new_time_line(jump: TimeJump, now_ns: int) -> bool:
    """Whether a jump starts a new time line: a changed source, time going back, or the first /clock; not a
    forward jump of a running clock (a gap in a bag is silence that really passed)."""
    forward = jump.clock_change not in (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED) \
        and jump.delta.nanoseconds > 0
    return not forward or is_first_clock(jump, now_ns)


def jump_words(jump: TimeJump, now_ns: int) -> str:
    """The log line for a jump that starts a new time line: a changed time source, the first /clock, or how
    far time went back."""
    if jump.clock_change in (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED):
        return "ROS time source changed (use_sim_time): resynchronising"
    if is_first_clock(jump, now_ns):
        return f"first /clock: ROS time starts at {now_ns / NS_PER_S:.1f} s, a new time line"
    return (f"ROS time jumped back {-jump.delta.nanoseconds / NS_PER_S:.1f} s (a bag played again?): "
            "resynchronising")
