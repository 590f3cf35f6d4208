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
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.fusion import FusionPipeline, ModelInputs, Segmentation, usable_points
from epmf_ros.core.geometry import unflat_pixel
from epmf_ros.core.plausibility import intensity_warning
from epmf_ros.core.rig import NODE_NAME, Rig, parameter_specs, rig_from_parameters
from epmf_ros.core.stamp_guard import Action, StampGuard
from epmf_ros.core.sync import MatchedSet
from epmf_ros.ros.diagnostics import NodeCounts, diagnostic_values
from epmf_ros.ros.frames import AssembledFrame, assemble, camera_intrinsics, make_sync
from epmf_ros.ros.msgs.image import make_image
from epmf_ros.ros.msgs.pointcloud import build_cloud, make_pointcloud2, pack_rgb, stamp_ns
from epmf_ros.ros.parameters import declare, given_parameters
from epmf_ros.ros.startup import FirstInterruptOnly, check_params_files, init_quietly, params_file

POLL_PERIOD = 0.05  # s between checks for timed-out clouds and a silent LiDAR
WARN_PERIOD = 5.0  # s between two warnings about the same problem
LATENCY_WINDOW = 500  # frames the latency percentiles are taken over
STAMP_TOLERANCE = 1.0  # s a stamp may be off the LiDAR's clock (a cloud this much older: time restarted)
# s of arrivals an input rate is averaged over (at least one diagnostics period): a late diagnostics tick or
# a burst DDS delivers at once must not read as a rate spike.
RATE_WINDOW = 2.0


class Throttle:
    """At most one log line per problem per period; the problem is the message without its numbers."""

    def __init__(self, log: Any, period: float = WARN_PERIOD):
        self.log, self.period, self.last = log, period, {}

    def warn(self, message: str) -> None:
        key = "".join(c for c in message if not c.isdigit())
        now = time.monotonic()
        if now - self.last.get(key, -self.period) >= self.period:
            self.last[key] = now
            self.log.warning(message)


class Segmenter(Node):
    """The node; a bad parameter or model raises InputError from the constructor (main prints one line)."""

    def __init__(self, params_file: Path | None = None):
        # rclpy declares each value the node is started with as given (its public way to show them); _rig
        # validates them and declares the rig's parameters again, typed and ranged by the table.
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True)
        from epmf_ros.core.engine import Engine
        from epmf_ros.core.warmup import rig_input_shapes

        self.rig = rig = self._rig(params_file)  # require_model: model.path names a file
        # The model's class set (ids, names, palette) is the node's; a rig that names classes must agree.
        # The provider choice, a fallback's warning and the variable-canvas note go through the ROS log.
        self.engine = Engine(rig.model_path, rig.providers, rig.threads,
                             expected_classes=len(rig.classes) if rig.classes_given else None,
                             provider_options=rig.provider_options, require_providers=rig.require_providers,
                             logger=self.get_logger(), input_shapes=rig_input_shapes(rig, self.get_logger()))
        self.pipeline = FusionPipeline(rig, self.engine)
        self.palette = np.array(self.engine.info.palette, dtype=np.uint8)
        self.packed_palette = pack_rgb(self.palette)  # one lookup per point instead of packing each
        self.throttle = Throttle(self.get_logger())
        # numpy's RuntimeWarnings (and any other) go to the ROS log, throttled, not raw to stderr.
        warnings.showwarning = self._show_warning
        self.intensity_checked = False  # warn once when the rig's intensities are not the model's scale

        self.sync = make_sync(rig)
        self.guard = StampGuard(rig.lidar_topic, STAMP_TOLERANCE)
        self._sensor_clock = (0, 0)  # (newest sensor stamp, monotonic ns it came at): sensor time meanwhile
        self.pending: deque[MatchedSet] = deque()
        self.wake = threading.Condition()
        self.running = True
        self.counts = NodeCounts()
        self.degraded_at: deque[float] = deque()  # monotonic times of recent degraded frames
        self.arrivals: dict[str, deque[float]] = {}  # monotonic arrival times within the rate window
        self.latencies: deque[float] = deque(maxlen=LATENCY_WINDOW)  # cloud received -> labels published
        self.pipeline_times: deque[float] = deque(maxlen=LATENCY_WINDOW)  # FusionPipeline alone
        self.last_cloud = time.monotonic()
        self.rate_window = max(RATE_WINDOW, rig.diagnostics_period)

        self.labels_pub = self.create_publisher(PointCloud2, rig.output_topic, 5)
        self.overlay_pubs = {
            camera.name: self.create_publisher(Image, f"~/overlay/{camera.name}", 2) for camera in rig.cameras
        } if rig.overlay else {}
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        qos = qos_profile_sensor_data
        self.create_subscription(PointCloud2, rig.lidar_topic, self._on_cloud, qos)
        for camera in rig.cameras:
            image_type = CompressedImage if camera.compressed else Image
            self.create_subscription(image_type, camera.image_topic,
                                     lambda msg, name=camera.name: self._on_image(name, msg), qos)
            self.create_subscription(CameraInfo, camera.info_topic,
                                     lambda msg, name=camera.name: self._on_info(name, msg), qos)
        if rig.ego_topic:  # ego-motion compensation: poses go to the synchroniser beside the sensors
            from nav_msgs.msg import Odometry

            self.create_subscription(Odometry, rig.ego_topic, self._on_pose, qos)
        self.create_timer(POLL_PERIOD, self._on_poll)
        self.create_timer(rig.diagnostics_period, self._publish_diagnostics)
        self.worker = threading.Thread(target=self._work, name="segmenter-inference", daemon=True)
        self.worker.start()
        self.get_logger().info(
            f"segmenting {rig.lidar_topic} with cameras {', '.join(rig.camera_names)} using {rig.model_path.name} "
            f"({self.engine.info.kind}, {', '.join(self.engine.providers)}); output {self.labels_pub.topic_name}"
        )

    # -- parameters ---------------------------------------------------------------------------------
    def _rig(self, params_file: Path | None) -> Rig:
        """Validate the values the node was started with as a Rig (a typo, an unlisted camera or a bad value
        is one InputError naming the file and the key), then declare that rig's parameters, typed by the
        table."""
        given = given_parameters(self)
        base_dir = params_file.parent if params_file else None  # model.path is relative to the rig file
        source = str(params_file) if params_file else f"{NODE_NAME} parameters"
        rig = rig_from_parameters(given, base_dir=base_dir, source=source, require_model=True)
        declare(self, parameter_specs(rig.camera_names), given)
        return rig

    # -- callbacks (executor thread) -----------------------------------------------------------------
    def _count(self, topic: str) -> None:
        self.arrivals.setdefault(topic, deque()).append(time.monotonic())

    def _on_cloud(self, msg: PointCloud2) -> None:
        self.last_cloud = time.monotonic()
        self.counts.clouds += 1
        self._count(self.rig.lidar_topic)
        stamp = stamp_ns(msg.header)
        verdict = self.guard.cloud(stamp, time.monotonic_ns())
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
        self._queue(self.sync.add_cloud(stamp, (msg, time.perf_counter())))
        if self.sync.stats.clouds_dropped_late > late:
            self.throttle.warn(f"{self.rig.lidar_topic}: cloud dropped, its stamp {stamp / NS_PER_S:.3f} s is not "
                               "newer than the last cloud's (stamps must increase)")

    def _on_image(self, camera: str, msg: Any) -> None:
        settings = self.rig.camera(camera)
        self._count(settings.image_topic)
        stamp = stamp_ns(msg.header)
        verdict = self.guard.image(settings.image_topic, stamp + round(settings.time_offset * NS_PER_S),
                                   time.monotonic_ns())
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
        newest = self.sync.now_ns
        if newest is not None:
            if newest != self._sensor_clock[0]:
                self._sensor_clock = (newest, time.monotonic_ns())
            self._queue(self.sync.poll(newest + time.monotonic_ns() - self._sensor_clock[1]))
        silent = time.monotonic() - self.last_cloud
        if silent > self.rig.sync.lidar_timeout:
            self.throttle.warn(f"no PointCloud2 on {self.rig.lidar_topic} for {silent:.0f} s")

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
        self.labels_pub.publish(self._labelled_cloud(msg, assembled, segmentation))
        self.latencies.append(time.perf_counter() - received)
        self.counts.published += 1
        if assembled.missing or segmentation.degraded:
            self.counts.degraded += 1
            self.degraded_at.append(time.monotonic())
            self.throttle.warn(f"degraded frame: no image from {', '.join(assembled.missing)}")
        for view in segmentation.views:
            if view.camera in self.overlay_pubs:
                self._publish_overlay(msg, assembled, view, segmentation)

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

    def _labelled_cloud(self, msg: PointCloud2, assembled: AssembledFrame, seg: Segmentation) -> PointCloud2:
        points = assembled.frame.points
        rgb = self.packed_palette[np.minimum(seg.labels, len(self.palette) - 1)]
        buffer = build_cloud(
            {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "intensity": points[:, 3],
             "label": seg.labels, "confidence": seg.confidence, "rgb": rgb},
            width=assembled.cloud.width, height=assembled.cloud.height,
        )
        return make_pointcloud2(buffer, msg.header, is_dense=assembled.cloud.is_dense)

    def _publish_overlay(self, msg: PointCloud2, assembled: AssembledFrame, view: ModelInputs,
                         seg: Segmentation) -> None:
        from epmf_ros.core.drawing import draw_points

        camera_view = assembled.frame.views[view.camera]
        intrinsics = camera_view.intrinsics
        canvas = camera_view.image
        if canvas is None:
            canvas = np.zeros((intrinsics.height, intrinsics.width, 3), np.uint8)
        rows, cols = unflat_pixel(view.pixel, view.window.width)
        rows, cols = rows + view.window.row, cols + view.window.col
        colors = self.palette[np.minimum(seg.labels[view.index], len(self.palette) - 1)]
        image = make_image(draw_points(canvas, rows, cols, colors), msg.header)
        self.overlay_pubs[view.camera].publish(image)

    # -- diagnostics ----------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        rates = {}
        for topic, times in self.arrivals.items():
            while times and times[0] < now - self.rate_window:
                times.popleft()
            rates[topic] = len(times) / self.rate_window
        values = diagnostic_values(self.counts, self.sync.stats, rates, self.latencies, self.pipeline_times)
        # The level says how the node is doing now: degraded frames of the last rate window, not ever.
        while self.degraded_at and self.degraded_at[0] < now - self.rate_window:
            self.degraded_at.popleft()
        lidar_silent = now - self.last_cloud > self.rig.sync.lidar_timeout
        level, message = DiagnosticStatus.OK, "ok"
        if lidar_silent:
            level, message = DiagnosticStatus.WARN, f"no cloud on {self.rig.lidar_topic}"
        elif self.degraded_at:
            level, message = DiagnosticStatus.WARN, "degraded frames (a camera silent)"
        status = DiagnosticStatus(
            level=level, name=f"{self.get_name()}: fusion", message=message, hardware_id=self.rig.lidar_frame,
            values=[KeyValue(key=key, value=str(value)) for key, value in values.items()],
        )
        array_msg = DiagnosticArray(status=[status])
        array_msg.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array_msg)

    def stop(self) -> None:
        """Idempotent: the worker is told once and joined; calling again does nothing more."""
        with self.wake:
            self.running = False
            self.wake.notify_all()
        if self.worker.is_alive() and self.worker is not threading.current_thread():
            self.worker.join(timeout=5)


def _shutdown(node: Segmenter | None) -> None:
    if node is not None:
        node.stop()
        node.destroy_node()
    rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    """Exit 0 after Ctrl-C, 2 with one line for bad input (parameters, params files, the model), 1 with one
    line for any other start-up failure."""
    argv = sys.argv if argv is None else argv
    interrupts = FirstInterruptOnly()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, interrupts)
    node = None
    try:
        check_params_files(argv)
        init_quietly(argv)
        node = Segmenter(params_file(argv))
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
