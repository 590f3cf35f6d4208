"""The node's second stage: the engine infers frame k on a thread of its own while the worker (the first
stage) assembles, prepares and paints frame k+1, and the decode pool decodes frame k+2's images.

A pipeline of bounded depth, in order:
- `output.max_pending` frames wait for the worker (frame_worker.py; the oldest dropped beyond it, counted
  `frames/dropped/inference_behind`);
- one is being prepared by the worker, or, prepared, waits in the one-slot hand-off: `hand` returns only
  when the inference thread has taken it, so the worker takes its next frame (the newest waiting) when the
  previous one starts inferring, never a prepared frame stale by more than one inference;
- one is being inferred and published.
One thread per stage and a hand-off of one slot keep publication in the order of the frames' stamps.
`prepare` stays on the worker's thread: the pipeline's Scratch and canvases are per-pipeline state.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable

from epmf_ros.ros.diagnostics import NodeCounts, percentiles
from epmf_ros.ros.frame_task import FrameJob
from epmf_ros.ros.frame_worker import serve
from epmf_ros.ros.parts import Part, join_thread
from epmf_ros.ros.throttle import Throttle

TIMES_WINDOW = 500  # frames the per-stage percentiles are taken over
STAGES = ("decode", "decode_wait", "take", "paint", "infer", "publish")


class StageTimes:
    """Seconds per stage of the recent frames; `decode` is per image, from the pool (decode.py)."""

    def __init__(self, decode_seconds: deque[float] | None = None) -> None:
        self.times: dict[str, deque[float]] = {name: deque(maxlen=TIMES_WINDOW) for name in STAGES}
        if decode_seconds is not None:
            self.times["decode"] = decode_seconds

    def add(self, times: dict[str, float]) -> None:
        """One frame's stage times (the stages it went through)."""
        for name, seconds in times.items():
            if name in self.times:
                self.times[name].append(seconds)

    def values(self) -> dict[str, str]:
        """/diagnostics pairs: `stage/<name>/p50` and `/p99` in ms, for the stages with a figure."""
        pairs = {}
        for name, seconds in self.times.items():
            if seconds:
                p50, p99 = percentiles(deque(list(seconds)))  # a copy: the pool's threads append to it
                pairs[f"stage/{name}/p50"], pairs[f"stage/{name}/p99"] = f"{p50:.1f}", f"{p99:.1f}"
        return pairs


class InferStage(Part):
    """`finish(job)` on a thread of its own for each job handed over, one at a time, in order."""

    def __init__(self, finish: Callable[[FrameJob], None], counts: NodeCounts, throttle: Throttle,
                 context_ok: Callable[[], bool], times: StageTimes) -> None:
        self.finish, self.counts, self.throttle, self.context_ok = finish, counts, throttle, context_ok
        self.times = times
        self.slot: FrameJob | None = None
        self.let_go = 0  # prepared frames dropped uninferred at stop: the node's account counts them pending
        self.wake = threading.Condition()
        self.running = True
        self.thread = threading.Thread(target=self._work, name="segmenter-inference", daemon=True)
        self.thread.start()

    def hand(self, job: FrameJob) -> None:
        """The worker's thread: put `job` in the slot and wait until the inference thread has taken it (or
        it was dropped: deactivated, stopping)."""
        with self.wake:
            while self.running and self.slot is not None:
                self.wake.wait()
            if not self.running:
                self.let_go += 1
                return
            self.slot = job
            self.wake.notify_all()
            while self.running and self.slot is job:
                self.wake.wait()

    def deactivate(self) -> None:
        """The prepared frame waiting is dropped; the one in inference, if any, finishes (unpublished)."""
        with self.wake:
            self.slot = None
            self.wake.notify_all()

    def cleanup(self) -> None:
        """The thread stopped and joined."""
        self.stop()

    def stop(self) -> None:
        """Idempotent: the thread is told once and joined; a worker waiting in `hand` is let go."""
        with self.wake:
            self.let_go += self.running and self.slot is not None
            self.running = False
            self.slot = None
            self.wake.notify_all()
        join_thread(self.thread)

    def _work(self) -> None:
        while True:
            with self.wake:
                while self.running and self.slot is None:
                    self.wake.wait()
                if not self.running:
                    return
                job, self.slot = self.slot, None
                self.wake.notify_all()
            if not serve(self.finish, job, job.stamp_ns, self.counts, self.throttle, self.context_ok):
                return
            if "infer" in job.times:  # a frame that failed before it was inferred has no stage times
                self.times.add(job.times)
            del job  # its images and tensors go now, not when the next frame comes


def staged(prepare: Callable[[object], FrameJob | None], stage: InferStage) -> Callable[[object], None]:
    """The worker's `process`: prepare the matched set here, then hand it to the inference stage (unless
    it was not to be inferred: None)."""
    def process(matched: object) -> None:
        job = prepare(matched)
        if job is not None:
            stage.hand(job)

    return process
