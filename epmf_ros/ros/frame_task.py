"""What the worker does with one matched set: assemble the Frame, check it, segment it, publish, count.

Runs on the worker thread (frame_worker.py). With `output.lazy`, a frame no output has a subscriber for is
counted and not inferred. Each frame's processing time (matched messages to messages published, steady
clock) goes into NodeStats, whose p99 the diagnostics thresholds judge. Per-point deskew is frames.assemble's
(core.deskew, as for bags: fusion stays free of time).

Two halves, a stage each: `prepare` on the worker thread, `finish` on the inference stage's (stages.py),
so the engine infers one frame while the next is prepared; called whole, one runs after the other.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.fusion import FusionPipeline, PreparedFrame
from epmf_ros.core.rig import Rig
from epmf_ros.core.sync import MatchedSet
from epmf_ros.ros.decode import settle
from epmf_ros.ros.diagnostics import NodeStats
from epmf_ros.ros.frame_checks import FrameChecks
from epmf_ros.ros.frames import AssembledFrame, assemble
from epmf_ros.ros.parts import Part
from epmf_ros.ros.publishers import Publishers
from epmf_ros.ros.throttle import Throttle

# (matched set, rig) -> the rig for this frame and the cameras left out of it
Extrinsics = Callable[[MatchedSet, Rig], tuple[Rig, tuple[str, ...]]]


@dataclass
class FrameJob:
    """A frame between the stages: prepared on the worker's thread, inferred and published on the next."""

    stamp_ns: int
    msg: Any  # the PointCloud2
    received: int  # ROS ns the cloud came
    assembled: AssembledFrame
    prepared: PreparedFrame
    times: dict[str, float]  # s per stage: decode_wait, take, paint; infer and publish once finished
    started: float  # perf_counter when the worker took it
    left_out: tuple[str, ...] = ()  # cameras without their transform in TF (tf_listener.py says so)


class FrameTask(Part):
    """One frame from matched messages to published labels; `active()` says whether output may go out."""

    def __init__(self, rig: Rig, pipeline: FusionPipeline, checks: FrameChecks, stats: NodeStats,
                 publishers: Publishers, throttle: Throttle, active: Callable[[], bool],
                 now_ns: Callable[[], int], extrinsics: Extrinsics | None = None) -> None:
        self.rig, self.pipeline, self.checks, self.stats = rig, pipeline, checks, stats
        self.publishers, self.throttle, self.active, self.now_ns = publishers, throttle, active, now_ns
        self.extrinsics = extrinsics  # TF's per-frame T_cam_lidar (tf_listener.py), None: the file's alone

    def apply(self, rig: Rig) -> None:
        """The rig in force (with its live values) for the next frame's assembly."""
        self.rig = rig

    def __call__(self, matched: MatchedSet) -> None:
        """One matched set to published labels; raises InputError for a bad frame (the worker drops it)."""
        job = self.prepare(matched)
        if job is not None:
            self.finish(job)

    def prepare(self, matched: MatchedSet) -> FrameJob | None:
        """The first stage (the worker's thread): the Frame assembled from the messages and the decoded
        images, checked, prepared and painted; None when nobody listens (output.lazy); raises InputError
        for a bad frame."""
        begun = time.perf_counter()
        msg, received = matched.cloud
        if self.rig.lazy and not self.publishers.wanted():
            self.stats.counts.skipped_no_subscriber += 1
            return None
        self.checks.frame_id(msg.header.frame_id)
        waited = settle(matched)  # the pool's decodes of this frame's images, finished
        taken = time.perf_counter()
        rig, left_out = self.extrinsics(matched, self.rig) if self.extrinsics else (self.rig, ())
        assembled = assemble(replace(matched, cloud=msg), rig)  # keeps the ego poses the sync found
        if left_out:  # no transform in TF yet: served without those cameras, as without a silent one
            assembled = replace(assembled, missing=(*assembled.missing, *left_out))
        self.checks.points(assembled.frame.points)
        assembled_at = time.perf_counter()
        prepared = self.pipeline.prepare_frame(assembled.frame)
        times = {"decode_wait": waited, "take": assembled_at - taken,
                 "paint": time.perf_counter() - assembled_at}
        return FrameJob(matched.stamp_ns, msg, received, assembled, prepared, times, begun, left_out)

    def finish(self, job: FrameJob) -> None:
        """The second stage (stages.py's thread): inferred, merged, published and counted."""
        msg, received, assembled = job.msg, job.received, job.assembled
        started = time.perf_counter()
        segmentation = self.pipeline.merge(job.prepared, self.pipeline.infer_views(job.prepared.views))
        job.times["infer"] = time.perf_counter() - started
        self.stats.pipeline_times.append(job.times["paint"] + job.times["infer"])
        if not self.active():
            return  # deactivated while this frame ran: nothing goes out after the transition
        published = time.perf_counter()
        self.publishers.publish_labels(msg, segmentation)
        now = self.now_ns()
        if received:  # ROS time 0: sim time before its first /clock, no time to measure by
            self.stats.latencies.append((now - received) / NS_PER_S)
        self.stats.counts.published += 1
        if assembled.missing or segmentation.degraded:
            self.stats.counts.degraded += 1
            self.stats.degraded_at.append(now)
            silent = [name for name in assembled.missing if name not in job.left_out]  # TFListener: the rest
            if silent:
                self.throttle.warn(f"degraded frame: no image from {', '.join(silent)}")
        self.publishers.publish_overlays(msg, assembled, segmentation)
        job.times["publish"] = time.perf_counter() - published
        self.stats.processing_times.append(time.perf_counter() - job.started)  # both stages, and the hand-off
