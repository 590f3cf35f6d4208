"""The node's intake: subscriptions and their executor-thread callbacks, up to the worker's queue.

Each callback stamps its message by the node's clock, counts it, asks the StampGuard whether its stamp can
be right and hands it to the synchroniser; matched sets go to the worker (`queue`). The poll releases a
cloud whose cameras timed out, by the sensors' clock extrapolated with the node's (sim time under
use_sim_time). Topics are said by their resolved names (`names`: after the namespace and `-r` remaps), in
the log and in the diagnostics keys, since that is where the subscription is. Each subscription's QoS is
`qos(topic)`, overridable by `qos_overrides.` parameters (qos.py). Room for the round: a TF listener beside
the subscriptions, and poses from TF instead of an Odometry topic.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.qos import QoSProfile
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.rig import Rig
from epmf_ros.core.stamp_guard import Action, StampGuard
from epmf_ros.core.sync import MatchedSet
from epmf_ros.ros.diagnostics import NodeStats
from epmf_ros.ros.frames import camera_intrinsics, make_sync
from epmf_ros.ros.msgs.pointcloud import stamp_ns
from epmf_ros.ros.parts import Part
from epmf_ros.ros.qos import input_qos, overriding
from epmf_ros.ros.throttle import Throttle

STAMP_TOLERANCE = 1.0  # s a stamp may be off the LiDAR's clock (a cloud this much older: time restarted)


class Intake(Part):
    """Subscribed while active; `reset` starts the sync, the guard and the sensor clock again."""

    def __init__(self, node: Any, rig: Rig, stats: NodeStats, queue: Callable[[list[MatchedSet]], None],
                 throttle: Throttle, now_ns: Callable[[], int],
                 ahead: Callable[[Any], Any] | None = None) -> None:
        self.node, self.rig, self.stats, self.queue = node, rig, stats, queue
        self.throttle, self.now_ns = throttle, now_ns
        self.ahead = ahead  # a compressed image -> what the sync holds instead (the decode pool's submit)
        self.sync = make_sync(rig)
        self.subscriptions: list[Any] = []
        topics = [rig.lidar_topic, *(camera.image_topic for camera in rig.cameras)]
        self.names = {topic: node.resolve_topic_name(topic) for topic in topics}  # as subscribed
        self.lidar = self.names[rig.lidar_topic]
        self.reset(now_ns())

    def qos(self, topic: str) -> QoSProfile:
        """The subscription profile of one endpoint before its overrides: sensor data for every one."""
        return input_qos()

    def reset(self, now_ns: int) -> None:
        """Nothing waits in the sync, the LiDAR's clock is unknown again, and silence counts from now."""
        self.sync.reset()
        self.guard = StampGuard(self.lidar, STAMP_TOLERANCE)
        self.sensor_clock = (0, 0)  # (newest sensor stamp, ROS ns it came at): sensor time meanwhile
        self.last_cloud = now_ns

    def apply(self, rig: Rig) -> None:
        """Live slop, camera timeout, time offsets and LiDAR timeout, from the next message."""
        self.rig = rig
        self.sync.retune(rig.sync.slop, rig.sync.camera_timeout,
                         {camera.name: camera.time_offset for camera in rig.cameras})

    def activate(self) -> None:
        """Subscribe to the rig's topics: the cloud, each camera's image and info, the ego poses if any."""
        rig = self.rig
        self.subscriptions = [self._subscribe(PointCloud2, rig.lidar_topic, self.on_cloud)]
        for camera in rig.cameras:
            image_type = CompressedImage if camera.compressed else Image
            self.subscriptions += [
                self._subscribe(image_type, camera.image_topic,
                                lambda msg, name=camera.name: self.on_image(name, msg)),
                self._subscribe(CameraInfo, camera.info_topic,
                                lambda msg, name=camera.name: self.on_info(name, msg)),
            ]
        if rig.odometry_topic:  # ego-motion compensation: poses go to the synchroniser beside the sensors
            from nav_msgs.msg import Odometry

            self.subscriptions.append(self._subscribe(Odometry, rig.odometry_topic, self.on_pose))

    def deactivate(self) -> None:
        """Unsubscribed, and what the sync holds forgotten."""
        for subscription in self.subscriptions:
            self.node.destroy_subscription(subscription)
        self.subscriptions = []
        self.sync.reset()

    def _subscribe(self, msg_type: type, topic: str, callback: Callable[[Any], None]) -> Any:
        return self.node.create_subscription(msg_type, topic, callback, self.qos(topic),
                                             qos_overriding_options=overriding())

    def cloud_silence(self, now: int) -> float:
        """Seconds since the last cloud came (or since the time line began)."""
        return (now - self.last_cloud) / NS_PER_S

    def poll(self, now: int) -> None:
        """Time-outs by the sensors' clock (its newest stamp, moved on by the node's clock since), and a
        word when the LiDAR is silent."""
        newest = self.sync.now_ns
        if newest is not None:
            if newest != self.sensor_clock[0]:
                self.sensor_clock = (newest, now)
            self.queue(self.sync.poll(newest + now - self.sensor_clock[1]))
        silent = self.cloud_silence(now)
        if silent > self.rig.sync.lidar_timeout:
            self.throttle.warn(f"no PointCloud2 on {self.lidar} for {silent:.0f} s")

    def on_cloud(self, msg: PointCloud2) -> None:
        """A cloud: counted, its stamp judged against the LiDAR's clock, then to the sync."""
        now = self.last_cloud = self.now_ns()
        self.stats.counts.clouds += 1
        self.stats.arrived(self.lidar)
        stamp = stamp_ns(msg.header)
        verdict = self.guard.cloud(stamp, now)
        if verdict.action is Action.DROP:
            self.stats.counts.off_clock_clouds += 1
            self.throttle.warn(verdict.reason)
            return
        if verdict.action is Action.RESYNC:
            self.throttle.warn(verdict.reason)
            self.sync.reset()
        elif self.sync.now_ns is not None and self.sync.now_ns - stamp > STAMP_TOLERANCE * NS_PER_S:
            # Images taken before the LiDAR's clock was known, stamped far ahead of it: forget them.
            ahead = (self.sync.now_ns - stamp) / NS_PER_S
            self.throttle.warn(f"images stamped {ahead:.1f} s ahead of the first cloud on "
                               f"{self.lidar}: resynchronising")
            self.sync.reset()
        late = self.sync.stats.clouds_dropped_late
        self.queue(self.sync.add_cloud(stamp, (msg, now)))
        if self.sync.stats.clouds_dropped_late > late:
            self.throttle.warn(f"{self.lidar}: cloud dropped, its stamp {stamp / NS_PER_S:.3f} s "
                               "is not newer than the last cloud's (stamps must increase)")

    def on_image(self, camera: str, msg: Any) -> None:
        """A camera's image: counted, its stamp (with the camera's time offset) judged, then to the sync."""
        settings = self.rig.camera(camera)
        now, topic = self.now_ns(), self.names[settings.image_topic]
        self.stats.arrived(topic)
        stamp = stamp_ns(msg.header)
        verdict = self.guard.image(topic, stamp + round(settings.time_offset * NS_PER_S), now)
        if verdict.action is Action.DROP:
            self.stats.counts.off_clock_images += 1
            self.throttle.warn(verdict.reason)
            return
        if settings.compressed and self.ahead is not None:
            msg = self.ahead(msg)  # decoding starts now, on the pool, while the frame's other messages come
        self.queue(self.sync.add_image(camera, stamp, msg))

    def on_info(self, camera: str, msg: CameraInfo) -> None:
        """Checked before it is latched: a bad one is dropped and the last good one stays in use."""
        try:
            camera_intrinsics(msg, self.rig.camera(camera), self.rig)
        except InputError as error:
            self.stats.counts.bad_info += 1
            self.throttle.warn(f"{error}: dropped, keeping the last good one")
            return
        self.sync.add_info(camera, msg)

    def on_pose(self, msg: Any) -> None:
        """An ego pose (Odometry) to the sync; a bad one is warned and dropped."""
        from epmf_ros.ros.msgs.odometry import from_odometry

        try:
            self.queue(self.sync.add_pose(stamp_ns(msg.header), from_odometry(msg, self.rig.ego_topic)))
        except InputError as error:
            self.throttle.warn(str(error))

    def add_pose(self, stamp: int, pose: Any) -> None:
        """An ego pose (4 x 4, vehicle to fixed frame) from TF (tf_listener.py) to the sync, as on_pose's."""
        self.queue(self.sync.add_pose(stamp, pose))
