"""The `segmenter` node: parameters -> Rig, subscriptions -> sync -> FusionPipeline -> labelled PointCloud2.

Thin glue over its parts, each in a module of its own and each taking part in the lifecycle steps (parts.py,
as rclpy's managed entities): `Intake` (subscriptions and executor-thread callbacks, sync, StampGuard),
`DecodePool` (compressed images decoded as they arrive, decode.py), `FrameWorker` (the bounded queue and
the thread that prepares), `InferStage` (the thread that infers and publishes, stages.py), `FrameTask`
(one frame: checks, pipeline, publish), `Publishers` (labels and overlays, from the node's publisher
factory) and `NodeStats` (counts and recent history for /diagnostics). The node holds the rig, the model
(model.py), the clock watch, the timers and the parameter callbacks. A new part (a TF listener, another
output) is one more entry in `parts`."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType, TimeJump
from rclpy.node import Node
from rclpy.parameter import Parameter

from epmf_ros.base.image_files import pil_build
from epmf_ros.core.rig import NODE_NAME, Rig, with_live_values
from epmf_ros.core.rig_params import default_of
from epmf_ros.ros.clock_watch import ClockWatch, is_first_clock, jump_words, new_time_line, watch_jumps
from epmf_ros.ros.decode import DecodePool, ahead_unless, make_pool
from epmf_ros.ros.diagnostics import (
    DiagnosticsPublisher,
    NodeStats,
    Report,
    account,
    health,
    processing_health,
)
from epmf_ros.ros.frame_checks import FrameChecks
from epmf_ros.ros.frame_task import FrameTask
from epmf_ros.ros.frame_worker import FrameWorker
from epmf_ros.ros.intake import Intake
from epmf_ros.ros.model import class_filter, load_model
from epmf_ros.ros.outputs import Palette
from epmf_ros.ros.parameters import check_set, node_rig, rig_changes, unchanged
from epmf_ros.ros.parts import Part
from epmf_ros.ros.publishers import Publishers
from epmf_ros.ros.qos import output_qos, overriding
from epmf_ros.ros.stages import InferStage, StageTimes, staged
from epmf_ros.ros.startup import GivenPath, run_node
from epmf_ros.ros.tf_listener import TFListener, tf_health
from epmf_ros.ros.throttle import LoggedWarnings, Throttle

POLL_PERIOD = 0.05  # s between checks for timed-out clouds and a silent LiDAR
# s of arrivals an input rate is averaged over (at least one diagnostics period): a late diagnostics tick or
# a burst DDS delivers at once must not read as a rate spike.
RATE_WINDOW = 2.0


class Segmenter(Node):
    """The node. Unmanaged (the default), it configures and activates itself in the constructor, and a bad
    parameter or model raises InputError from there (main prints one line). `ManagedSegmenter`
    (ros/managed.py) runs the same steps as lifecycle transitions.

    Steps: `configure` (rig, model, engine, then the parts), `activate` (a new time line, subscriptions),
    `deactivate` (subscriptions gone, waiting frames dropped), `cleanup` (the parts released in reverse).
    Times are the node's clock (ROS time: sim time under use_sim_time); the timers that drive the checks
    run on the steady clock, so that a /clock that never comes is noticed and said instead of silencing
    them."""

    def __init__(self, params_file: Path | None = None, managed: bool = False, paths: tuple[GivenPath, ...] = ()):
        # rclpy declares each value the node is started with as given (its public way to show them);
        # `configure` validates them and declares the rig's parameters again, typed by the table.
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True)
        self.params_file = params_file
        self.paths = paths  # model.path and other file names as given, resolved where they were given
        self.throttle = Throttle(self.get_logger())
        self.python_warnings = LoggedWarnings(self.throttle)  # to the ROS log; given back at destroy
        self.state = "unconfigured"  # lifecycle state label, for /diagnostics
        self.failure = ""  # the last configure failure, until a configure succeeds
        self.rig: Rig | None = None
        self.engine = self.pipeline = self.intake = self.worker = self.stats = self.tf = None
        self.stage = self.decoding = self.stage_times = None
        self.decode_words = ""
        self.parts: list[Part] = []  # in the order built; cleaned up in reverse
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.clock = ClockWatch(self.get_clock(), self.throttle)
        self.diagnostics = DiagnosticsPublisher(self, steady, default_of("diagnostics.period"), self._report)
        self.create_timer(POLL_PERIOD, self._on_poll, clock=steady)
        # ROS time going back (a bag replayed under sim time) or switching source (use_sim_time set): every
        # time the node holds is from the old time line, so it starts again from the next message.
        self.jump_handle = watch_jumps(self.get_clock(), self._on_time_jump)
        self.add_on_set_parameters_callback(lambda parameters: check_set(parameters, self.rig))
        self.add_post_set_parameters_callback(self._apply_set)
        if not managed:
            try:
                self.configure()
                self.activate()
            except KeyboardInterrupt:  # Ctrl-C while starting: the caller never gets the node to stop
                self.stop()
                raise

    # -- lifecycle steps ------------------------------------------------------------------------------
    def configure(self) -> None:
        """Rig and model loaded and validated, the engine warmed up, the parts made; raises InputError (one
        line), and `cleanup` releases what was made before it."""
        rig = node_rig(self, self.params_file, self.paths)  # require_model: model.path names a file
        self.engine, self.pipeline = load_model(rig, self.get_logger())
        self.rig, engine = rig, self.engine
        publishers = self._make_parts(rig)
        self.diagnostics.set_period(rig.diagnostics_period)
        self.failure, self.state = "", "inactive"
        # Loading the model is no time sim time stood still: the clock is watched from here on (otherwise
        # the first poll warns at once, and the time source's activation jump clears it a moment later).
        self.clock.restart()
        self._new_time_line()
        self.get_logger().info(
            f"segmenting {self.intake.lidar} with cameras {', '.join(rig.camera_names)} using "
            f"{rig.model_path.name} ({engine.info.kind}, {', '.join(engine.providers)}); "
            f"output {publishers.topic}; {self.decode_words + ', ' if self.decode_words else ''}{pil_build()}"
        )

    def _make_parts(self, rig: Rig) -> Publishers:
        """The parts of a configured node; the worker starts before the intake that feeds it."""
        info, logger = self.engine.info, self.get_logger()
        self.stats = self._add(NodeStats())
        publishers = self._add(Publishers(rig, Palette(info.palette), self._output_publisher,
                                          self._destroy_output_publisher, class_filter(rig, info.classes),
                                          logger.warning))
        checks = FrameChecks(rig, info, self.stats.counts, self.throttle, logger,
                             self.resolve_topic_name(rig.lidar_topic))
        if rig.uses_tf:  # extrinsics or ego poses from TF: the intake (made below) takes TF's poses
            self.tf = self._add(TFListener(self, rig, self.throttle, logger,
                                           lambda stamp, pose: self.intake.add_pose(stamp, pose)))
        task = self._add(FrameTask(rig, self.pipeline, checks, self.stats, publishers, self.throttle,
                                   lambda: self.state == "active", self.clock.now_ns,
                                   self.tf.extrinsics if self.tf else None))
        pool, self.decode_words, warning = make_pool(rig, self.engine.providers)
        if warning:
            self.throttle.warn(warning)
        self.decoding = self._add(pool) if pool is not None else None
        self.stage_times = StageTimes(pool.seconds if pool is not None else None)
        stage = InferStage(task.finish, self.stats.counts, self.throttle, self.context.ok, self.stage_times)
        process = staged(task.prepare, stage)
        self.worker = self._add(FrameWorker(process, rig, self.stats.counts, self.throttle, self.context.ok))
        self.stage = self._add(stage)  # after the worker: cleaned up first, so a worker in `hand` is let go
        self.intake = self._add(Intake(self, rig, self.stats, self.worker.queue, self.throttle,
                                       self.clock.now_ns, ahead=self._ahead(pool)))
        return publishers

    def _ahead(self, pool: DecodePool | None) -> Callable[[Any], Any] | None:
        """What the intake does with a compressed image: to the pool, at once unless frames wait."""
        return None if pool is None else ahead_unless(pool, lambda: bool(self.worker.pending))

    def _add(self, part: Any) -> Any:
        self.parts.append(part)  # at once: a configure that fails later cleans up what was made
        return part

    def activate(self) -> None:
        """A new time line, then the subscriptions: frames flow from here on."""
        self._new_time_line()
        for part in self.parts:
            part.activate()
        self.state = "active"

    def deactivate(self) -> None:
        """No more subscriptions, the waiting frames dropped: the frame in the worker, if any, is the last
        one published (the managed node's publishers are off from here too). The model stays loaded."""
        self.state = "inactive"
        for part in self.parts:
            part.deactivate()

    def cleanup(self) -> None:
        """Worker stopped, publishers released, then the engine; the node is as before `configure`."""
        for part in reversed(self.parts):
            part.cleanup()
        self.parts = []
        self.engine = self.pipeline = self.intake = self.worker = self.stats = self.tf = self.rig = None
        self.stage = self.decoding = self.stage_times = None
        self.state = "unconfigured"

    def stop(self) -> None:
        """Idempotent: the worker is told once and joined, and the node's account of its clouds logged once
        (where each went: the demo and a log reader find it there, not only on /diagnostics)."""
        if self.worker is not None and self.worker.running:
            self.stage.stop()  # first: a worker waiting to hand a frame over is let go
            self.worker.stop()
            if self.decoding is not None:
                self.decoding.stop()
            pending = len(self.worker.pending) + self.stage.let_go  # waiting, and prepared but not inferred
            line = account(self.stats.counts, self.intake.sync.stats, pending)
            if self.context.ok():
                self.get_logger().info(line)
            else:  # rclpy's SIGINT handler shut the context: its logger would also fail on /rosout
                print(f"[{self.get_name()}] {line}", file=sys.stderr, flush=True)

    def destroy_node(self) -> None:
        """The process's warnings hook given back, then rclpy's destroy."""
        self.python_warnings.restore()
        super().destroy_node()

    def _new_time_line(self) -> None:
        """The one reset (configure, activate, a time jump): each part forgets the old time line."""
        now = self.clock.now_ns()
        for part in self.parts:
            part.reset(now)

    def _output_publisher(self, msg_type: type, topic: str, depth: int) -> Any:
        return self.create_publisher(msg_type, topic, output_qos(depth), qos_overriding_options=overriding())

    def _destroy_output_publisher(self, publisher: Any) -> None:
        self.destroy_publisher(publisher)

    # -- parameters -----------------------------------------------------------------------------------
    def set_parameters_atomically(self, parameter_list: list[Parameter]) -> SetParametersResult:
        """rclpy's, with parameters set to the value they have left out (`ros2 param load` of the node's own
        dump): a read-only one, the rig's or rclpy's own QoS overrides, then succeeds silently."""
        changing = [parameter for parameter in parameter_list if not unchanged(self, parameter)]
        if not changing:
            return SetParametersResult(successful=True)
        return super().set_parameters_atomically(changing)

    def _apply_set(self, parameters: list[Parameter]) -> None:
        """After a set was accepted: the new values in force from the next frame, logged once."""
        changes = rig_changes(parameters)
        if not changes or self.rig is None:
            return
        rig = self.rig = with_live_values(self.rig, changes)
        for part in self.parts:
            part.apply(rig)
        if "diagnostics.period" in changes:
            self.diagnostics.set_period(rig.diagnostics_period)
        self.get_logger().info("set " + ", ".join(f"{name} = {value}" for name, value in changes.items())
                               + ": in force from the next frame")

    # -- timers and the clock (executor thread) --------------------------------------------------------
    def _on_time_jump(self, jump: TimeJump) -> None:
        now = self.clock.now_ns()
        if not new_time_line(jump, now):
            return  # time that passed (a gap in a bag): silence is what it says
        self.clock.restart()
        if self.rig is not None:
            words = jump_words(jump, now)
            if is_first_clock(jump, now):
                self.get_logger().info(words)  # what sim time does at start: no warning
            else:
                self.throttle.warn(words)
            self._new_time_line()

    def _on_poll(self) -> None:
        """Steady timer: time-outs by the node's clock, and a word when it is sim time standing still."""
        now = self.clock.now_ns()
        stuck = self.clock.check(now)
        if self.state == "active" and not stuck:
            self.intake.poll(now)

    def _report(self) -> Report:
        """/diagnostics: the state, rates and latencies by the node's clock, the counts, and one level."""
        values: dict[str, Any] = {"lifecycle/state": self.state}
        if self.rig is None:  # a failed configure leaves no rig; a good one clears the failure
            if self.failure:
                return DiagnosticStatus.ERROR, f"configure failed: {self.failure}", values, ""
            return DiagnosticStatus.OK, self.state, values, ""
        rig, now = self.rig, self.clock.now_ns()
        window = max(RATE_WINDOW, rig.diagnostics_period)
        values.update(self.stats.values(self.intake.sync.stats, now, window))
        values.update(self.stage_times.values())  # per stage, ms (stages.py)
        if self.decoding is not None:
            values.update({f"decode/{name}": count for name, count in vars(self.decoding.counts).items()})
        processing = processing_health(self.stats.processing_p99(), rig.processing_warn_ms,
                                       rig.processing_error_ms)
        level, message = health(self.state, self.clock.silence(), self.intake.cloud_silence(now),
                                rig.sync.lidar_timeout, self.intake.lidar, bool(self.stats.degraded_at),
                                processing)
        if self.tf is not None:
            level, message = tf_health(self.tf, values, level, message)
        return level, message, values, rig.lidar_frame


def main(argv: list[str] | None = None, make_node: Callable[..., Node] = Segmenter) -> int:
    """The `segmenter` console script (startup.run_node): exit 0 after Ctrl-C, 2 with one line for bad
    input, 1 with one line for any other start-up failure. The managed executable passes its own node."""
    return run_node(sys.argv if argv is None else argv, make_node)


if __name__ == "__main__":
    sys.exit(main())
