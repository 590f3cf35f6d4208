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
from epmf_ros.ros.msgs.pointcloud import build_cloud, from_pointcloud2, make_header, make_pointcloud2  # noqa: E402
from epmf_ros.ros.msgs.pointcloud import stamp_ns as header_ns  # noqa: E402

SEGMENTER = Path(sys.executable).parent / "segmenter"
REPO = Path(__file__).resolve().parents[1]
MS = 1_000_000


def test_compressed_frames_are_served_in_order_with_the_pipelines_labels(tmp_path):
    if not SEGMENTER.exists():
        pytest.skip(f"{SEGMENTER} not installed")
    from sensor_msgs.msg import CameraInfo, CompressedImage, PointCloud2

    from epmf_ros.core.engine import Engine
    from epmf_ros.core.sync import Match, MatchedSet

    model = tiny_model(tmp_path / "tiny.onnx")
    overrides = {f"camera.{name}.compressed": True for name in rh.CAMERAS}
    rig_file = rh.write_rig(tmp_path, model, **overrides, **{"input.decode_threads": 2, "output.max_pending": 8,
                                                              "output.overlay": False})
    domain = random.randint(1, 100)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    log = open(tmp_path / "node.log", "w")
    process = subprocess.Popen([str(SEGMENTER), "--ros-args", "--params-file", str(rig_file)], stdout=log,
                               stderr=subprocess.STDOUT, env=env, cwd=REPO)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("compressed_tester", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    received: list[tuple[int, object]] = []
    diagnostics: dict[str, str] = {}
    node.create_subscription(PointCloud2, "/segmenter/labels", lambda m: received.append((header_ns(m.header), m)), 20)
    node.create_subscription(__import__("diagnostic_msgs.msg").msg.DiagnosticArray, "/diagnostics",
                             lambda m: diagnostics.update({kv.key: kv.value for s in m.status for kv in s.values}), 10)
    clouds = node.create_publisher(PointCloud2, "/points", 10)
    images = {n: node.create_publisher(CompressedImage, f"/{n}/image", 10) for n in rh.CAMERAS}
    infos = {n: node.create_publisher(CameraInfo, f"/{n}/camera_info", 10) for n in rh.CAMERAS}

    def spin_until(condition, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not condition():
            executor.spin_once(timeout_sec=0.02)
        return condition()

    try:
        assert spin_until(lambda: clouds.get_subscription_count() > 0 and all(
            p.get_subscription_count() > 0 for p in images.values()), 60), (tmp_path / "node.log").read_text()
        sent = {}
        base = time.time_ns()
        for k in range(8):
            stamp = base + k * 200 * MS
            cloud = make_pointcloud2(build_cloud(dict(zip("x y z intensity".split(), rh.points(k).T, strict=True))),
                                     make_header(stamp, "lidar"))
            frame_images = {n: make_compressed_image(rh.image(10 * k + i), make_header(stamp + 5 * MS, n))
                            for i, n in enumerate(rh.CAMERAS)}
            frame_infos = {n: make_camera_info(rh.intrinsics(), make_header(stamp + 5 * MS, n)) for n in rh.CAMERAS}
            for n in rh.CAMERAS:
                infos[n].publish(frame_infos[n])
                images[n].publish(frame_images[n])
            clouds.publish(cloud)
            sent[stamp] = (cloud, frame_images, frame_infos)
            spin_until(lambda: False, 0.2)
        assert spin_until(lambda: len(received) >= 5 and "stage/decode/p50" in diagnostics, 60), \
            (len(received), (tmp_path / "node.log").read_text()[-2000:])
        stamps = [s for s, _ in received]
        assert stamps == sorted(stamps) and set(stamps) <= set(sent)  # in order, each a frame sent
        rig = load_rig(rig_file, require_model=True)
        pipeline = FusionPipeline(rig, Engine(model, threads=1))
        for stamp, msg in received[:3]:
            cloud, frame_images, frame_infos = sent[stamp]
            matched = MatchedSet(stamp, cloud, {n: Match(stamp + 5 * MS, frame_images[n], frame_infos[n])
                                                for n in rh.CAMERAS}, frame_infos)
            expected = pipeline(assemble(matched, rig).frame)
            got = from_pointcloud2(msg, ("label",)).extras["label"]
            assert np.array_equal(got.ravel(), expected.labels)
        assert int(diagnostics["decode/decoded"]) + int(diagnostics["decode/deferred"]) >= 10
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        process.terminate()
        process.wait(10)
        log.close()
