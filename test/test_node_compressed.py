"""The running node with compressed cameras over DDS: jpeg CompressedImages decoded by its pool, frames
published in stamp order through the two stages, the labels the pipeline gives here on the same decoded
images, and the stage times and pool counts on /diagnostics."""

from __future__ import annotations

import os
import random
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from . import ros_helpers as rh
from .tiny_model import tiny_model

rclpy = pytest.importorskip("rclpy")

from epmf_ros.core.fusion import FusionPipeline  # noqa: E402
from epmf_ros.core.rig import load_rig  # noqa: E402
from epmf_ros.ros.frames import assemble  # noqa: E402
from epmf_ros.ros.msgs.camera_info import make_camera_info  # noqa: E402
from epmf_ros.ros.msgs.image import make_compressed_image  # noqa: E402
from epmf_ros.ros.msgs.pointcloud import (  # noqa: E402
    build_cloud,
    from_pointcloud2,
    make_header,
    make_pointcloud2,
)
from epmf_ros.ros.msgs.pointcloud import stamp_ns as header_ns  # noqa: E402

SEGMENTER = Path(sys.executable).parent / "segmenter"
REPO = Path(__file__).resolve().parents[1]
MS = 1_000_000


class Probe:
    """The test's side of DDS: jpeg CompressedImages, CameraInfos and clouds out; labels, diagnostics in."""

    def __init__(self, domain: int) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import CameraInfo, CompressedImage, PointCloud2

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("compressed_tester", context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: list[tuple[int, object]] = []
        self.diagnostics: dict[str, str] = {}
        self.node.create_subscription(PointCloud2, "/segmenter/labels",
                                      lambda m: self.received.append((header_ns(m.header), m)), 20)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: self.diagnostics.update(
            {kv.key: kv.value for status in m.status for kv in status.values}), 10)
        self.clouds = self.node.create_publisher(PointCloud2, "/points", 10)
        self.images = {n: self.node.create_publisher(CompressedImage, f"/{n}/image", 10) for n in rh.CAMERAS}
        self.infos = {n: self.node.create_publisher(CameraInfo, f"/{n}/camera_info", 10) for n in rh.CAMERAS}

    def spin_until(self, condition, timeout: float) -> bool:
        return rh.spin_until(self.executor, condition, timeout)

    def connected(self) -> bool:
        return all(p.get_subscription_count() > 0 for p in (self.clouds, *self.images.values()))

    def send(self, frames: int, period_ms: int = 200) -> dict[int, tuple]:
        """`frames` frames, `period_ms` apart: stamp -> (cloud, images, infos) as sent."""
        sent, base = {}, time.time_ns()
        for k in range(frames):
            stamp = base + k * period_ms * MS
            columns = dict(zip("x y z intensity".split(), rh.points(k).T, strict=True))
            cloud = make_pointcloud2(build_cloud(columns), make_header(stamp, "lidar"))
            images = {n: make_compressed_image(rh.image(10 * k + i), make_header(stamp + 5 * MS, n))
                      for i, n in enumerate(rh.CAMERAS)}
            infos = {n: make_camera_info(rh.intrinsics(), make_header(stamp + 5 * MS, n)) for n in rh.CAMERAS}
            for n in rh.CAMERAS:
                self.infos[n].publish(infos[n])
                self.images[n].publish(images[n])
            self.clouds.publish(cloud)
            sent[stamp] = (cloud, images, infos)
            self.spin_until(lambda: False, period_ms / 1000)
        return sent

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def test_compressed_frames_are_served_in_order_with_the_pipelines_labels(tmp_path):
    if not SEGMENTER.exists():
        pytest.skip(f"{SEGMENTER} not installed")
    from epmf_ros.core.engine import Engine
    from epmf_ros.core.sync import Match, MatchedSet

    model = tiny_model(tmp_path / "tiny.onnx")
    overrides = {f"camera.{name}.compressed": True for name in rh.CAMERAS}
    overrides.update({"input.decode_threads": 2, "output.max_pending": 8, "output.overlay": False})
    rig_file = rh.write_rig(tmp_path, model, **overrides)
    domain = random.randint(1, 100)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    log = open(tmp_path / "node.log", "w")
    process = subprocess.Popen([str(SEGMENTER), "--ros-args", "--params-file", str(rig_file)], stdout=log,
                               stderr=subprocess.STDOUT, env=env, cwd=REPO)
    probe = Probe(domain)
    try:
        assert probe.spin_until(probe.connected, 60), (tmp_path / "node.log").read_text()
        sent = probe.send(8)
        served = probe.spin_until(
            lambda: len(probe.received) >= 5 and "stage/decode/p50" in probe.diagnostics, 60)
        assert served, (len(probe.received), (tmp_path / "node.log").read_text()[-2000:])
        stamps = [s for s, _ in probe.received]
        assert stamps == sorted(stamps) and set(stamps) <= set(sent)  # in order, each a frame sent
        rig = load_rig(rig_file, require_model=True)
        pipeline = FusionPipeline(rig, Engine(model, threads=1))
        for stamp, msg in probe.received[:3]:
            cloud, images, infos = sent[stamp]
            matches = {n: Match(stamp + 5 * MS, images[n], infos[n]) for n in rh.CAMERAS}
            matched = MatchedSet(stamp, cloud, matches, infos)
            expected = pipeline(assemble(matched, rig).frame)
            assert np.array_equal(from_pointcloud2(msg, ("label",)).extras["label"].ravel(), expected.labels)
        assert int(probe.diagnostics["decode/decoded"]) + int(probe.diagnostics["decode/deferred"]) >= 10
    finally:
        probe.close()
        process.terminate()
        process.wait(10)
        log.close()
