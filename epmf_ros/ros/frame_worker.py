"""The node's worker thread (its first stage) and the bounded hand-off to it from the executor's callbacks.

Callbacks only stamp and queue matched sets; the worker prepares them, so the executor keeps taking
messages while the network runs. Frames waiting are bounded by `output.max_pending` (besides the one the
worker prepares and the one the engine infers): when the node is slower than the sensor the oldest waiting
frames are dropped and counted, never an unbounded backlog.
A bad frame is dropped with one throttled warning and the next one served. Compressed images are decoded
ahead by the decode pool (decode.py), and the node's `process` only prepares a frame and hands it to the
inference stage (stages.py), so that this thread prepares frame k+1 while the engine infers frame k.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Any

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.rig import Rig
from epmf_ros.core.sync import MatchedSet
from epmf_ros.ros.diagnostics import NodeCounts
from epmf_ros.ros.parts import Part, join_thread
from epmf_ros.ros.throttle import Throttle


class FrameWorker(Part):
    """`process(matched)` on a thread of its own, for each matched set queued, newest first kept."""

    def __init__(self, process: Callable[[MatchedSet], None], rig: Rig, counts: NodeCounts,
                 throttle: Throttle, context_ok: Callable[[], bool]) -> None:
        self.process, self.counts, self.throttle, self.context_ok = process, counts, throttle, context_ok
        self.max_pending = rig.max_pending
        self.pending: deque[MatchedSet] = deque()
        self.wake = threading.Condition()
        self.running = True
        self.thread = threading.Thread(target=self._work, name="segmenter-inference", daemon=True)
        self.thread.start()

    def queue(self, matched: list[MatchedSet]) -> None:
        """Executor thread: hand the sync's matched sets over, dropping the oldest beyond the bound."""
        if not matched:
            return
        with self.wake:
            self.pending.extend(matched)
            while len(self.pending) > self.max_pending:
                self.pending.popleft()  # the oldest: the newest frame is the one worth the CPU
                self.counts.dropped_behind += 1
            self.wake.notify()

    def apply(self, rig: Rig) -> None:
        """A live output.max_pending bounds the next hand-off."""
        self.max_pending = rig.max_pending

    def deactivate(self) -> None:
        """The waiting frames dropped; the one in flight, if any, finishes."""
        with self.wake:
            self.pending.clear()

    def cleanup(self) -> None:
        """The worker stopped and joined."""
        self.stop()

    def stop(self) -> None:
        """Idempotent: the worker is told once and joined; calling again does nothing more."""
        with self.wake:
            self.running = False
            self.wake.notify_all()
        join_thread(self.thread)

    def _work(self) -> None:
        while True:
            with self.wake:
                while self.running and not self.pending:
                    self.wake.wait()
                if not self.running:
                    return
                matched = self.pending.popleft()
            if not self._serve(matched):
                return

    def _serve(self, matched: MatchedSet) -> bool:
        return serve(self.process, matched, matched.stamp_ns, self.counts, self.throttle, self.context_ok)


def serve(process: Callable[[Any], None], item: Any, stamp_ns: int, counts: NodeCounts, throttle: Throttle,
          context_ok: Callable[[], bool]) -> bool:
    """`process(item)` for the frame stamped `stamp_ns`, its failure counted and warned (never taking the
    node down); False: shutting down. The one error policy of every stage's thread (stages.py too)."""
    try:
        process(item)
    except InputError as error:
        counts.dropped_bad += 1
        throttle.warn(f"frame at {stamp_ns / NS_PER_S:.3f} s dropped: {error}")
    except Exception as error:
        if not context_ok():
            return False  # shutting down: the publishers are gone
        counts.dropped_bad += 1
        first = str(error).splitlines()[0] if str(error) else ""
        throttle.warn(f"frame at {stamp_ns / NS_PER_S:.3f} s dropped: {type(error).__name__}: {first}")
    return True
