"""The `segmenter` node: parameters -> Rig, subscriptions -> sync -> FusionPipeline -> labelled PointCloud2.

Thin glue. Callbacks only stamp and queue messages; one worker thread decodes, infers and publishes, so the
executor keeps taking messages while the network runs. Frames waiting for the worker are bounded by
`output.max_pending`: when inference is slower than the sensor the oldest waiting frames are dropped and
counted, never an unbounded backlog. A bad frame is dropped with one throttled warning and the next served.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockChange, ClockType, JumpThreshold, TimeJump
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.fusion import FusionPipeline, usable_points
from epmf_ros.core.plausibility import intensity_warning, model_rig_warnings
from epmf_ros.core.rig import NODE_NAME, Rig, parameter_specs, rig_from_parameters, with_live_values
from epmf_ros.core.rig_params import default_of
from epmf_ros.core.stamp_guard import Action, StampGuard
from epmf_ros.core.sync import MatchedSet
from epmf_ros.ros.diagnostics import NodeCounts, diagnostic_values
from epmf_ros.ros.frames import assemble, camera_intrinsics, make_sync
from epmf_ros.ros.msgs.pointcloud import stamp_ns
from epmf_ros.ros.outputs import Palette, labelled_cloud, overlay_image
from epmf_ros.ros.parameters import ROS_OWN_PARAMETERS, declare, given_parameters, refusal
from epmf_ros.ros.startup import FirstInterruptOnly, check_params_files, init_quietly, params_file, usage_exit
from epmf_ros.ros.throttle import Throttle

POLL_PERIOD = 0.05  # s between checks for timed-out clouds and a silent LiDAR
LATENCY_WINDOW = 500  # frames the latency percentiles are taken over
STAMP_TOLERANCE = 1.0  # s a stamp may be off the LiDAR's clock (a cloud this much older: time restarted)
CLOCK_SILENCE = 2.0  # s of steady time with sim time standing still before the node says so
TIME_JUMP = 0.1  # s: ROS time going back by more is a new time line (a bag played again under sim time)
# s of arrivals an input rate is averaged over (at least one diagnostics period): a late diagnostics tick or
# a burst DDS delivers at once must not read as a rate spike.
RATE_WINDOW = 2.0


class Segmenter(Node):
    """The node. Unmanaged (the default), it configures and activates itself in the constructor, and a bad
    parameter or model raises InputError from there (main prints one line). `ManagedSegmenter`
    (ros/managed.py) runs the same steps as lifecycle transitions.

    Steps: `configure` (rig, model, engine, publishers, worker), `activate` (subscriptions), `deactivate`
    (subscriptions gone, waiting frames dropped), `cleanup` (worker, engine and publishers released).
    Times are the node's clock (ROS time: sim time under use_sim_time); the timers that drive the checks run
    on the steady clock, so that a /clock that never comes is noticed and said instead of silencing them."""

    def __init__(self, params_file: Path | None = None, managed: bool = False):
        # rclpy declares each value the node is started with as given (its public way to show them);
        # `configure` validates them and declares the rig's parameters again, typed by the table.
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True)
        self.params_file = params_file
        self.throttle = Throttle(self.get_logger())
        # numpy's RuntimeWarnings (and any other) go to the ROS log, throttled, not raw to stderr.
        warnings.showwarning = self._show_warning
        self.state = "unconfigured"  # lifecycle state label, for /diagnostics
        self.failure = ""  # the last configure failure, until a configure succeeds
        self.rig: Rig | None = None
        self.engine = self.pipeline = self.worker = None
        self.labels_pub = None
        self.overlay_pubs: dict[str, Any] = {}
        self.subscriptions_made: list[Any] = []
        self.pending: deque[MatchedSet] = deque()
        self.wake = threading.Condition()
        self.running = False
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.clock_seen = (self._now_ns(), time.monotonic())  # (ROS time, when it last moved): sim time stuck?
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.diagnostics_timer = self.create_timer(default_of("diagnostics.period"), self._publish_diagnostics,
                                                   clock=self.steady)
        self.create_timer(POLL_PERIOD, self._on_poll, clock=self.steady)
        # ROS time going back (a bag replayed under sim time) or switching source (use_sim_time set): every
        # time the node holds is from the old time line, so it starts again from the next message.
        self.jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(seconds=-TIME_JUMP), on_clock_change=True),
            post_callback=self._on_time_jump)
        self.add_on_set_parameters_callback(self._check_set)
        self.add_post_set_parameters_callback(self._apply_set)
        if not managed:
            self.configure()
            self.activate()

    # -- lifecycle steps ------------------------------------------------------------------------------
    def configure(self) -> None:
        """Rig and model loaded and validated, the engine warmed up, publishers and the worker made; raises
        InputError (one line) with nothing left behind."""
        from epmf_ros.core.engine import Engine
        from epmf_ros.core.warmup import rig_input_shapes

        rig = self._rig(self.params_file)  # require_model: model.path names a file
        # The model's class set (ids, names, palette) is the node's; a rig that names classes must agree.
        # The provider choice, a fallback's warning and the variable-canvas note go through the ROS log; the
        # engine runs every camera's input shape once here, so TensorRT builds before the first frame.
        engine = Engine(rig.model_path, rig.providers, rig.threads,
                        expected_classes=len(rig.classes) if rig.classes_given else None,
                        provider_options=rig.provider_options, require_providers=rig.require_providers,
                        prepare=rig.prepare, logger=self.get_logger(),
                        input_shapes=rig_input_shapes(rig, self.get_logger()), warmup=True)
        self.rig, self.engine = rig, engine
        self.pipeline = FusionPipeline(rig, engine)
        for line in model_rig_warnings(rig, engine.info):  # a model made for another rig: say so at configure
            self.get_logger().warning(line)
        self.palette = Palette(engine.info.palette)
        self.intensity_checked = False  # warn once when the rig's intensities are not the model's scale
        self.sync = make_sync(rig)
        self.guard = StampGuard(rig.lidar_topic, STAMP_TOLERANCE)
        self._sensor_clock = (0, 0)  # (newest sensor stamp, ROS ns it came at): sensor time meanwhile
        self.counts = NodeCounts()
        self.degraded_at: deque[int] = deque()  # ROS times of recent degraded frames
        self.arrivals: dict[str, deque[int]] = {}  # ROS arrival times within the rate window
        self.latencies: deque[float] = deque(maxlen=LATENCY_WINDOW)  # cloud received -> labels published
        self.pipeline_times: deque[float] = deque(maxlen=LATENCY_WINDOW)  # FusionPipeline alone (CPU time)
        self.labels_pub = self._output_publisher(PointCloud2, rig.output_topic, 5)
        self._make_overlays(rig.overlay)
        self._set_diagnostics_period(rig.diagnostics_period)
        self.running = True
        self.worker = threading.Thread(target=self._work, name="segmenter-inference", daemon=True)
        self.worker.start()
        self.failure, self.state = "", "inactive"
        # Loading the model is no time sim time stood still: the clock is watched from here on (otherwise the
        # first poll warns at once, and the time source's activation jump clears it again a moment later).
        self.clock_seen = (self._now_ns(), time.monotonic())
        self.get_logger().info(
            f"segmenting {rig.lidar_topic} with cameras {', '.join(rig.camera_names)} using {rig.model_path.name} "
            f"({engine.info.kind}, {', '.join(engine.providers)}); output {self.labels_pub.topic_name}"
        )

    def activate(self) -> None:
        """Subscribe to the rig's topics; frames flow from here on."""
        rig = self.rig
        qos = qos_profile_sensor_data
        subscribe = self.create_subscription
        made = [subscribe(PointCloud2, rig.lidar_topic, self._on_cloud, qos)]
        for camera in rig.cameras:
            image_type = CompressedImage if camera.compressed else Image
            made.append(subscribe(image_type, camera.image_topic,
                                  lambda msg, name=camera.name: self._on_image(name, msg), qos))
            made.append(subscribe(CameraInfo, camera.info_topic,
                                  lambda msg, name=camera.name: self._on_info(name, msg), qos))
        if rig.ego_topic:  # ego-motion compensation: poses go to the synchroniser beside the sensors
            from nav_msgs.msg import Odometry

            made.append(subscribe(Odometry, rig.ego_topic, self._on_pose, qos))
        self.subscriptions_made = made
        self.last_cloud = self._now_ns()
        self.state = "active"

    def deactivate(self) -> None:
        """No more subscriptions, the waiting frames dropped: the frame in the worker, if any, is the last
        one published (the managed node's publishers are off from here too). The model stays loaded."""
        self.state = "inactive"
        for subscription in self.subscriptions_made:
            self.destroy_subscription(subscription)
        self.subscriptions_made = []
        with self.wake:
            self.pending.clear()
        self.sync.reset()

    def cleanup(self) -> None:
        """Worker stopped, engine, pipeline and publishers released; the node is as before `configure`."""
        self.stop()
        for publisher in [self.labels_pub, *self.overlay_pubs.values()]:
            if publisher is not None:
                self._destroy_output_publisher(publisher)
        self.labels_pub, self.overlay_pubs = None, {}
        self.engine = self.pipeline = self.rig = None
        self.state = "unconfigured"

    def _output_publisher(self, msg_type: type, topic: str, depth: int) -> Any:
        return self.create_publisher(msg_type, topic, depth)

    def _destroy_output_publisher(self, publisher: Any) -> None:
        self.destroy_publisher(publisher)

    def _make_overlays(self, wanted: bool) -> None:
        """One overlay publisher per camera, made the first time output.overlay is true (at start or live)."""
        if wanted and not self.overlay_pubs:
            self.overlay_pubs = {camera.name: self._output_publisher(Image, f"~/overlay/{camera.name}", 2)
                                 for camera in self.rig.cameras}

    def _set_diagnostics_period(self, period: float) -> None:
        self.destroy_timer(self.diagnostics_timer)
        self.diagnostics_timer = self.create_timer(period, self._publish_diagnostics, clock=self.steady)

    def _on_time_jump(self, jump: TimeJump) -> None:
        self.clock_seen = (self._now_ns(), time.monotonic())
        if self.rig is None:
            return
        changed = jump.clock_change in (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED)
        self.throttle.warn("ROS time source changed (use_sim_time): resynchronising" if changed else
                           f"ROS time jumped back {-jump.delta.nanoseconds / NS_PER_S:.1f} s (a bag played again?): "
                           "resynchronising")
        self.sync.reset()
        self.guard = StampGuard(self.rig.lidar_topic, STAMP_TOLERANCE)
        self._sensor_clock = (0, 0)
        self.last_cloud = self._now_ns()
        self.degraded_at.clear()
        self.arrivals.clear()

    def _now_ns(self) -> int:
        """The node's clock: ROS time, sim time under use_sim_time."""
        return self.get_clock().now().nanoseconds

    # -- parameters ---------------------------------------------------------------------------------
    def _rig(self, params_file: Path | None) -> Rig:
        """Validate the values the node was started with as a Rig (a typo, an unlisted camera or a bad value
        is one InputError naming the file and the key), then declare that rig's parameters, typed by the
        table. model.path is declared resolved, so that a dump of the parameters starts the node anywhere."""
        given = given_parameters(self)
        base_dir = params_file.parent if params_file else None  # model.path is relative to the rig file
        source = str(params_file) if params_file else f"{NODE_NAME} parameters"
        rig = rig_from_parameters(given, base_dir=base_dir, source=source, require_model=True)
        declare(self, parameter_specs(rig.camera_names), {**given, "model.path": str(rig.model_path)})
        return rig

    def _check_set(self, parameters: list[Parameter]) -> SetParametersResult:
        """The one on-set callback: each value against the table (type, range, live or read-only)."""
        specs = {spec.name: spec for spec in parameter_specs(self.rig.camera_names)} if self.rig else {}
        for parameter in parameters:
            if self.rig is None and parameter.name not in ROS_OWN_PARAMETERS:
                return SetParametersResult(successful=True)  # unconfigured: values read at configure
            reason = refusal(specs, parameter.name, parameter.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _apply_set(self, parameters: list[Parameter]) -> None:
        """After a set was accepted: the new values in force from the next frame, logged once."""
        changes = {p.name: p.value for p in parameters if p.name not in ROS_OWN_PARAMETERS}
        if not changes or self.rig is None:
            return
        rig = self.rig = with_live_values(self.rig, changes)
        self.sync.retune(rig.sync.slop, rig.sync.camera_timeout,
                         {camera.name: camera.time_offset for camera in rig.cameras})
        self._make_overlays(rig.overlay)
        if "diagnostics.period" in changes:
            self._set_diagnostics_period(rig.diagnostics_period)
        self.get_logger().info("set " + ", ".join(f"{name} = {value}" for name, value in changes.items())
                               + ": in force from the next frame")

    # -- callbacks (executor thread) -----------------------------------------------------------------
    def _count(self, topic: str, now: int) -> None:
        self.arrivals.setdefault(topic, deque()).append(now)

    def _on_cloud(self, msg: PointCloud2) -> None:
        now = self.last_cloud = self._now_ns()
        self.counts.clouds += 1
        self._count(self.rig.lidar_topic, now)
        stamp = stamp_ns(msg.header)
        verdict = self.guard.cloud(stamp, now)
        if verdict.action is Action.DROP:
            self.counts.off_clock_clouds += 1
            self.throttle.warn(verdict.reason)
            return
        if verdict.action is Action.RESYNC:
            self.throttle.warn(verdict.reason)
            self.sync.reset()
        elif self.sync.now_ns is not None and self.sync.now_ns - stamp > STAMP_TOLERANCE * NS_PER_S:
            # Images taken before the LiDAR's clock was known, stamped far ahead of it: forget them.
            self.throttle.warn(f"images stamped {(self.sync.now_ns - stamp) / NS_PER_S:.1f} s ahead of the first cloud "
                               f"on {self.rig.lidar_topic}: resynchronising")
            self.sync.reset()
        late = self.sync.stats.clouds_dropped_late
        self._queue(self.sync.add_cloud(stamp, (msg, now)))
        if self.sync.stats.clouds_dropped_late > late:
            self.throttle.warn(f"{self.rig.lidar_topic}: cloud dropped, its stamp {stamp / NS_PER_S:.3f} s is not "
                               "newer than the last cloud's (stamps must increase)")

    def _on_image(self, camera: str, msg: Any) -> None:
        settings = self.rig.camera(camera)
        now = self._now_ns()
        self._count(settings.image_topic, now)
        stamp = stamp_ns(msg.header)
        verdict = self.guard.image(settings.image_topic, stamp + round(settings.time_offset * NS_PER_S), now)
        if verdict.action is Action.DROP:
            self.counts.off_clock_images += 1
            self.throttle.warn(verdict.reason)
            return
        self._queue(self.sync.add_image(camera, stamp, msg))

    def _on_info(self, camera: str, msg: CameraInfo) -> None:
        """Checked before it is latched: a bad one is dropped and the last good one stays in use."""
        try:
            camera_intrinsics(msg, self.rig.camera(camera), self.rig)
        except InputError as error:
            self.counts.bad_info += 1
            self.throttle.warn(f"{error}: dropped, keeping the last good one")
            return
        self.sync.add_info(camera, msg)

    def _show_warning(self, message: Warning | str, category: type[Warning], filename: str, lineno: int,
                      file: Any = None, line: str | None = None) -> None:
        self.throttle.warn(f"{category.__name__}: {message} ({Path(filename).name}:{lineno})")

    def _on_pose(self, msg: Any) -> None:
        from epmf_ros.ros.msgs.odometry import from_odometry

        try:
            self._queue(self.sync.add_pose(stamp_ns(msg.header), from_odometry(msg, self.rig.ego_topic)))
        except InputError as error:
            self.throttle.warn(str(error))

    def _on_poll(self) -> None:
        """Steady timer: time-outs by the node's clock, and a word when that clock is sim time standing still."""
        now = self._now_ns()
        stuck = self._sim_time_stuck(now)
        if self.state != "active" or stuck:
            return
        newest = self.sync.now_ns
        if newest is not None:
            if newest != self._sensor_clock[0]:
                self._sensor_clock = (newest, now)
            self._queue(self.sync.poll(newest + now - self._sensor_clock[1]))
        silent = (now - self.last_cloud) / NS_PER_S
        if silent > self.rig.sync.lidar_timeout:
            self.throttle.warn(f"no PointCloud2 on {self.rig.lidar_topic} for {silent:.0f} s")

    def _sim_time_stuck(self, now: int) -> float:
        """Seconds sim time has stood still (0 when it moves or is not in use), warned when past CLOCK_SILENCE:
        under use_sim_time every timeout waits on /clock, so a missing clock must not read as silence."""
        if now != self.clock_seen[0]:
            self.clock_seen = (now, time.monotonic())
            return 0.0
        still = time.monotonic() - self.clock_seen[1]
        if not self.get_clock().ros_time_is_active or still < CLOCK_SILENCE:
            return 0.0
        self.throttle.warn(f"use_sim_time is true and /clock has not moved for {still:.0f} s (ROS time "
                           f"{now / NS_PER_S:.1f} s): camera timeouts, rates and latencies wait on it")
        return still

    def _queue(self, matched: list[MatchedSet]) -> None:
        if not matched:
            return
        with self.wake:
            self.pending.extend(matched)
            while len(self.pending) > self.rig.max_pending:
                self.pending.popleft()  # the oldest: the newest frame is the one worth the CPU
                self.counts.dropped_behind += 1
            self.wake.notify()

    # -- inference (worker thread) ---------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self.wake:
                while self.running and not self.pending:
                    self.wake.wait()
                if not self.running:
                    return
                matched = self.pending.popleft()
            try:
                self._process(matched)
            except InputError as error:
                self.counts.dropped_bad += 1
                self.throttle.warn(f"frame at {matched.stamp_ns / NS_PER_S:.3f} s dropped: {error}")
            except Exception as error:  # never let one frame take the node down
                if not self.context.ok():
                    return  # shutting down: the publishers are gone
                self.counts.dropped_bad += 1
                self.throttle.warn(f"frame at {matched.stamp_ns / NS_PER_S:.3f} s dropped: "
                                   f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}")

    def _process(self, matched: MatchedSet) -> None:
        msg, received = matched.cloud
        if msg.header.frame_id != self.rig.lidar_frame:
            self.throttle.warn(f"cloud frame_id {msg.header.frame_id!r} is not lidar.frame_id "
                               f"{self.rig.lidar_frame!r}: the rig's extrinsics may not apply")
        assembled = assemble(replace(matched, cloud=msg), self.rig)  # keeps the ego poses the sync found
        self._check_points(assembled.frame.points)
        started = time.perf_counter()
        segmentation = self.pipeline(assembled.frame)
        self.pipeline_times.append(time.perf_counter() - started)
        if self.state != "active":
            return  # deactivated while this frame ran: nothing goes out after the transition
        self.labels_pub.publish(labelled_cloud(msg, assembled, segmentation, self.palette))
        now = self._now_ns()
        self.latencies.append((now - received) / NS_PER_S)
        self.counts.published += 1
        if assembled.missing or segmentation.degraded:
            self.counts.degraded += 1
            self.degraded_at.append(now)
            self.throttle.warn(f"degraded frame: no image from {', '.join(assembled.missing)}")
        for view in segmentation.views:
            if self.rig.overlay and view.camera in self.overlay_pubs:
                self.overlay_pubs[view.camera].publish(overlay_image(msg, assembled, view, segmentation, self.palette))

    def _check_points(self, points: np.ndarray) -> None:
        """Count the points that are no measurement (they stay in place, label 0, confidence 0), and check a
        1/64 sample of each cloud's intensities against the model's scale until that has warned once."""
        usable = usable_points(points)
        if usable is not None:
            unusable = int(len(points) - usable.sum())
            self.counts.unusable_points += unusable
            if unusable == len(points):
                self.throttle.warn(f"{self.rig.lidar_topic}: no point of the cloud is finite and within range: "
                                   "published unlabelled")
        info = self.engine.info
        if not self.intensity_checked and "r" in info.lidar_channels:
            k = info.lidar_channels.index("r")
            intensity = points[::64, 3] if usable is None else points[usable][::64, 3]  # a sample is enough
            warning = intensity_warning(intensity, float(info.lidar_mean[k]), float(info.lidar_std[k]),
                                        self.rig.lidar_topic)
            if warning:
                self.intensity_checked = True
                self.get_logger().warning(warning)

    # -- diagnostics ----------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        """Steady timer: the state, rates and latencies by the node's clock, the counts, and one level."""
        values: dict[str, Any] = {"lifecycle/state": self.state}
        level, message = DiagnosticStatus.OK, self.state
        if self.failure:
            level, message = DiagnosticStatus.ERROR, f"configure failed: {self.failure}"
        if self.rig is not None:
            level, message = self._health(values)
        status = DiagnosticStatus(
            level=level, name=f"{self.get_name()}: fusion", message=message,
            hardware_id=self.rig.lidar_frame if self.rig else "",
            values=[KeyValue(key=key, value=str(value)) for key, value in values.items()],
        )
        array_msg = DiagnosticArray(status=[status])
        array_msg.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array_msg)

    def _health(self, values: dict[str, Any]) -> tuple[bytes, str]:
        """Fill the values of a configured node; its level and message: how it is doing now (degraded frames
        of the last rate window, not ever)."""
        now = self._now_ns()
        window = max(RATE_WINDOW, self.rig.diagnostics_period)
        rates = {}
        for topic, times in self.arrivals.items():
            while times and times[0] < now - window * NS_PER_S:
                times.popleft()
            rates[topic] = len(times) / window
        values.update(diagnostic_values(self.counts, self.sync.stats, rates, self.latencies, self.pipeline_times))
        while self.degraded_at and self.degraded_at[0] < now - window * NS_PER_S:
            self.degraded_at.popleft()
        stuck = time.monotonic() - self.clock_seen[1]
        if self.get_clock().ros_time_is_active and stuck >= CLOCK_SILENCE:
            return DiagnosticStatus.WARN, f"use_sim_time: no /clock for {stuck:.0f} s"
        if self.state != "active":
            return DiagnosticStatus.OK, self.state
        if (now - self.last_cloud) / NS_PER_S > self.rig.sync.lidar_timeout:
            return DiagnosticStatus.WARN, f"no cloud on {self.rig.lidar_topic}"
        if self.degraded_at:
            return DiagnosticStatus.WARN, "degraded frames (a camera silent)"
        return DiagnosticStatus.OK, "ok"

    def stop(self) -> None:
        """Idempotent: the worker is told once and joined; calling again does nothing more."""
        with self.wake:
            self.running = False
            self.wake.notify_all()
        if self.worker is not None and self.worker.is_alive() and self.worker is not threading.current_thread():
            self.worker.join(timeout=5)


def _shutdown(node: Any) -> None:
    if node is not None:
        node.stop()
        node.destroy_node()
    rclpy.try_shutdown()


def main(argv: list[str] | None = None, make_node: Callable[[Path | None], Node] = Segmenter) -> int:
    """Exit 0 after Ctrl-C, 2 with one line for bad input (parameters, params files, the model), 1 with one
    line for any other start-up failure. `make_node` builds the node from the params file (the managed
    executable passes its own)."""
    argv = sys.argv if argv is None else argv
    if (code := usage_exit(argv)) is not None:
        return code
    interrupts = FirstInterruptOnly()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, interrupts)
    node = None
    try:
        check_params_files(argv)
        init_quietly(argv)
        node = make_node(params_file(argv))
        rclpy.spin(node)
    except InputError as error:
        print(f"{NODE_NAME}: error: {error}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as error:  # rcl, DDS, ONNX Runtime failing at start: one line, as for bad input
        text = str(error).strip().splitlines()
        print(f"{NODE_NAME}: error: {type(error).__name__}: {text[0] if text else ''}", file=sys.stderr)
        return 1
    finally:
        interrupts.seen += 1  # from here on every signal is ignored, the first included
        _shutdown(node)
        # Python resets its own handlers to the default (death by SIGINT) while the interpreter finalises,
        # but leaves SIG_IGN alone: a late Ctrl-C must not kill a process that is exiting cleanly.
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)
    return 0


if __name__ == "__main__":
    sys.exit(main())
