"""The `segmenter` node over real DDS: one node process (the installed console script) for the module, frames
published from here, labelled clouds checked against FusionPipeline run here on the same frames."""

from __future__ import annotations

import atexit
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from epmf_ros.core.frame import Frame
from epmf_ros.core.geometry import Intrinsics
from epmf_ros.ros.msgs.camera_info import make_camera_info
from epmf_ros.ros.msgs.image import from_image, make_image
from epmf_ros.ros.msgs.pointcloud import (
    build_cloud,
    from_pointcloud2,
    make_header,
    make_pointcloud2,
    stamp_ns,
    unpack_rgb,
)

from . import node_clients as nc
from . import ros_helpers as rh
from .conftest import REPO

rclpy = pytest.importorskip("rclpy")

SEGMENTER = Path(sys.executable).parent / "segmenter"
MS = 1_000_000


_EXPORTED: list[Path] = []  # this process's one export (an xdist worker's own), copied for every later caller


def export_small_model(out: Path) -> Path:
    """`epmf export --init random --preset small`, in-process (the CLI entry point is the same function):
    exported once a process (seed 0, so always the same network), then copied to `out`."""
    pytest.importorskip("torch")
    from epmf_ros.tools.cli import main as epmf

    if not _EXPORTED:
        folder = Path(tempfile.mkdtemp(prefix="epmf-small-model-"))
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
        exported = folder / "small.onnx"
        if epmf(["export", "--init", "random", "--preset", "small", "--out", str(exported)]) != 0:
            pytest.fail("epmf export failed")
        _EXPORTED.append(exported)
    shutil.copyfile(_EXPORTED[0], out)
    return out


class Tester:
    """The test's side of DDS: publishers for the rig's topics, the labels and diagnostics it receives."""

    __test__ = False

    def __init__(self, domain: int):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, Image, PointCloud2

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("segmenter_tester", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clouds = self.node.create_publisher(PointCloud2, "/points", 10)
        self.images = {name: self.node.create_publisher(Image, f"/{name}/image", 10) for name in rh.CAMERAS}
        self.infos = {name: self.node.create_publisher(CameraInfo, f"/{name}/camera_info", 10) for name in rh.CAMERAS}
        self.labels: dict[int, tuple[float, object]] = {}  # stamp -> (receive time, message)
        self.overlays: dict[str, object] = {}  # camera -> latest overlay Image
        self.diagnostics: dict[str, str] = {}
        self.levels: list[tuple[int, str]] = []  # (level, message) of every status received
        self.lidar_rates: list[float] = []
        self.node.create_subscription(PointCloud2, "/segmenter/labels", self._on_labels, qos_profile_sensor_data)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        for name in rh.CAMERAS:
            self.node.create_subscription(Image, f"/segmenter/overlay/{name}",
                                          lambda msg, name=name: self.overlays.__setitem__(name, msg), 2)

    def _on_labels(self, msg) -> None:
        self.labels[stamp_ns(msg.header)] = (time.perf_counter(), msg)

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if status.name.lstrip("/").startswith("segmenter"):
                self.diagnostics = {kv.key: kv.value for kv in status.values}
                self.levels.append((int.from_bytes(status.level, "little") if isinstance(status.level, bytes)
                                    else int(status.level), status.message))
                self.lidar_rates.append(float(self.diagnostics.get("rate/points", 0)))

    def spin_until(self, condition, timeout: float) -> bool:
        return rh.spin_until(self.executor, condition, timeout)

    def connected(self) -> bool:
        pubs = [self.clouds, *self.images.values(), *self.infos.values()]
        return all(p.get_subscription_count() > 0 for p in pubs) and \
            self.node.count_publishers("/segmenter/labels") > 0

    def publish_frame(self, stamp: int, points: np.ndarray, images: dict, info=None, cloud=None,
                      send_info: bool = True) -> None:
        """CameraInfo first (unless not `send_info`), then the images (5 ms after the sweep's stamp), then the
        cloud."""
        for name in images if send_info else ():
            header = make_header(stamp + 5 * MS, name)
            self.infos[name].publish(info if info is not None else make_camera_info(rh.intrinsics(), header))
        time.sleep(0.005)
        for name, image in images.items():
            self.images[name].publish(image if not isinstance(image, np.ndarray)
                                      else make_image(image, make_header(stamp + 5 * MS, name)))
        self.clouds.publish(cloud if cloud is not None else cloud_msg(points, stamp))

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def cloud_msg(points: np.ndarray, stamp: int, width=None, height=1):
    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "intensity": points[:, 3]}
    dense = bool(np.isfinite(points).all())
    return make_pointcloud2(build_cloud(columns, width=width, height=height), make_header(stamp, "lidar"), dense)


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """(tester, node process, in-test pipeline, log path) sharing one random ROS domain. The node paints its
    inputs with the engine's graph (model.prepare: engine), the pipeline here on the CPU: the tests that
    compare their labels compare the two routes as well."""
    if not SEGMENTER.exists():
        pytest.skip(f"{SEGMENTER} not installed: run `.venv/bin/pip install --no-deps --no-build-isolation -e .`")
    from epmf_ros.core.engine import Engine
    from epmf_ros.core.fusion import FusionPipeline
    from epmf_ros.core.rig import load_rig

    folder = tmp_path_factory.mktemp("node")
    model = export_small_model(folder / "small.onnx")
    rig_file = rh.write_rig(folder, model.name, **{"model.prepare": "engine"})
    rig = load_rig(rig_file)
    pipeline = FusionPipeline(rig, Engine(rig.model_path, rig.providers, rig.threads, len(rig.classes),
                                          prepare="cpu"))
    domain = nc.random_domain(1, 100)
    log = folder / "segmenter.log"
    with pytest.MonkeyPatch.context() as patch:  # the environment is restored when the module is done
        patch.setenv("ROS_DOMAIN_ID", str(domain))
        patch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        patch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", str(REPO / "config" / "fastdds_large_messages.xml"))
        with open(log, "w") as out:
            process = subprocess.Popen([str(SEGMENTER), "--ros-args", "--params-file", str(rig_file)],
                                       stdout=out, stderr=subprocess.STDOUT, env=dict(os.environ), cwd=REPO)
        tester = Tester(domain)
        try:
            if not tester.spin_until(tester.connected, 30) or not warm_up(tester, pipeline):
                pytest.fail(f"node did not come up; its log:\n{log.read_text()}")
            yield tester, process, pipeline, log
        finally:
            tester.close()
            stop(process)
            if (REPO / "out").is_dir():
                shutil.copy(log, REPO / "out" / "segmenter-test.log")


def stop(process: subprocess.Popen) -> None:
    process.terminate()
    try:
        process.wait(10)
    except subprocess.TimeoutExpired:
        process.kill()


def warm_up(tester, pipeline, timeout: float = 30.0) -> bool:
    """Frames until one comes back whole: DDS discovery completes on both sides some time after the
    publishers first see the node, and best-effort messages sent before that are lost."""
    points, images = rh.points(99), {name: rh.image(99) for name in rh.CAMERAS}
    want = expected(pipeline, points, images).labels
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        stamp = Stamps.take(500)
        tester.publish_frame(stamp, points, images)
        if tester.spin_until(lambda stamp=stamp: stamp in tester.labels, 1.0):
            labels = from_pointcloud2(tester.labels[stamp][1], extras=("label",)).extras["label"]
            if np.array_equal(labels, want):
                return True
    return False


class Stamps:
    """Stamps that only go forward across the module's tests (the node drops clouds older than the last)."""

    next = time.time_ns()

    @classmethod
    def take(cls, gap_ms: int = 100) -> int:
        cls.next += gap_ms * MS
        return cls.next


def expected(pipeline, points: np.ndarray, images: dict):
    views = {c.name: c.view(images.get(c.name), rh.intrinsics(), 0) for c in pipeline.rig.cameras}
    return pipeline(Frame(points=points, views=views))


def roundtrip(tester, pipeline, points, images, cloud=None, gap_ms=300, tries=3):
    """Publish a frame, wait for its labelled cloud and check it against the pipeline run here.

    The node subscribes best-effort (sensor-data QoS), so DDS may lose a message on a loaded machine; the
    node then rightly fuses a blank view or never sees the cloud. Only such an answer (equal to the
    pipeline's with that camera blank), or none, is retried with a fresh stamp; any other difference fails.
    """
    seg = expected(pipeline, points, images)
    for _ in range(tries):
        stamp = Stamps.take(gap_ms)
        tester.publish_frame(stamp, points, images, cloud=cloud(stamp) if cloud else None)
        if not tester.spin_until(lambda stamp=stamp: stamp in tester.labels, 5):
            continue
        msg = tester.labels[stamp][1]
        decoded = from_pointcloud2(msg, extras=("label", "confidence", "rgb"))
        if not np.array_equal(decoded.extras["label"], seg.labels) and any(
            np.array_equal(decoded.extras["label"], expected(pipeline, points, {**images, name: None}).labels)
            for name in images
        ):
            continue
        assert_matches(decoded, points, seg)
        return msg, decoded, seg
    pytest.fail(f"no whole answer in {tries} tries")


def assert_matches(cloud, points, seg):
    np.testing.assert_array_equal(cloud.points, points)  # same points, same order
    same = (cloud.extras["label"] == seg.labels).mean()
    assert same == 1.0, f"labels differ at {(1 - same) * 100:.2f}% of points"
    np.testing.assert_allclose(cloud.extras["confidence"], seg.confidence, atol=1e-6, rtol=0)


@pytest.mark.parametrize("override, words", [
    ({"sync.slop": -1.0}, "sync.slop: -1.0 is below the minimum 0.0"),
    ({"sync.slpo": 0.1}, "sync.slpo: unknown key"),
    ({"model.path": "missing.onnx"}, "model.path: file not found"),
    ({"camera.front.T_cam_lidar": [1.0] * 15}, "expected 16 values"),
    ({}, "m.onnx: not a loadable ONNX model"),  # the rig is fine, the model file is empty
])
def test_a_bad_parameter_stops_the_node_with_one_line(tmp_path, override, words):
    if not SEGMENTER.exists():
        pytest.skip(f"{SEGMENTER} not installed")
    (tmp_path / "m.onnx").write_bytes(b"")
    rig = rh.write_rig(tmp_path, "m.onnx", **override)
    env = dict(os.environ, ROS_DOMAIN_ID=str(nc.random_domain(1, 100)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = subprocess.run([str(SEGMENTER), "--ros-args", "--params-file", str(rig)], capture_output=True,
                            text=True, env=env, timeout=60)
    assert result.returncode == 2
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("segmenter: error: ") and words in line
    assert override == {} or line.startswith(f"segmenter: error: {rig}: ")  # the rig file is named


def test_labels_match_the_pipeline_run_here(live):
    tester, process, pipeline, log = live
    for seed in range(3):
        points, images = rh.points(seed), {name: rh.image(seed + k) for k, name in enumerate(rh.CAMERAS)}
        msg, cloud, seg = roundtrip(tester, pipeline, points, images)
        assert (seg.labels > 0).mean() > 0.5  # the frame is mostly seen by the cameras
        assert [f.name for f in msg.fields] == ["x", "y", "z", "intensity", "label", "confidence", "rgb"]
        assert [f.datatype for f in msg.fields] == [7, 7, 7, 7, 4, 7, 7] and msg.header.frame_id == "lidar"
        palette = np.array(pipeline.engine.info.palette, np.uint8)
        np.testing.assert_array_equal(unpack_rgb(cloud.extras["rgb"]), palette[seg.labels])
    assert process.poll() is None
    assert "inputs painted on the engine's graph" in log.read_text()
    # output.overlay: one labelled image per camera, the size of the camera's image.
    assert tester.spin_until(lambda: set(tester.overlays) == set(rh.CAMERAS), 5)
    overlay = from_image(tester.overlays["front"])
    assert overlay.shape == (rh.HEIGHT, rh.WIDTH, 3)
    assert not np.array_equal(overlay, rh.image(2))  # points drawn on it


def test_ros2_param_describe_shows_each_parameters_type_and_range_from_the_table(live):
    """What `ros2 param describe /segmenter sync.slop` asks: the node's describe_parameters service."""
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters, SetParameters
    from rclpy.parameter import Parameter

    from epmf_ros.core.rig_params import parameter_specs

    tester, _, _, _ = live
    client = tester.node.create_client(DescribeParameters, "/segmenter/describe_parameters")
    assert client.wait_for_service(timeout_sec=10)
    names = ["sync.slop", "crop.stride", "camera.left.T_cam_lidar"]
    future = client.call_async(DescribeParameters.Request(names=names))
    assert tester.spin_until(future.done, 10)
    slop, stride, extrinsic = future.result().descriptors
    specs = {spec.name: spec for spec in parameter_specs(list(rh.CAMERAS))}
    assert slop.type == ParameterType.PARAMETER_DOUBLE and not slop.read_only
    low, high = specs["sync.slop"].minimum, specs["sync.slop"].maximum
    assert slop.additional_constraints.startswith(f"{low} <= value <= {high}; live")
    assert slop.description == specs["sync.slop"].description
    # Defect 9: the structured ranges rqt_reconfigure and Foxglove read, besides the words.
    (float_range,) = slop.floating_point_range
    assert (float_range.from_value, float_range.to_value) == (low, high)
    assert stride.type == ParameterType.PARAMETER_INTEGER
    (int_range,) = stride.integer_range
    assert int_range.from_value == specs["crop.stride"].minimum and int_range.to_value == 2**63 - 1
    assert stride.additional_constraints.startswith(f"{specs['crop.stride'].minimum} <= value; read-only")
    assert extrinsic.type == ParameterType.PARAMETER_DOUBLE_ARRAY
    # Read once at start: a set is refused, saying why, rather than silently ignored.
    setter = tester.node.create_client(SetParameters, "/segmenter/set_parameters")
    assert setter.wait_for_service(timeout_sec=10)
    stride_16 = Parameter("crop.stride", value=16).to_parameter_msg()
    future = setter.call_async(SetParameters.Request(parameters=[stride_16]))
    assert tester.spin_until(future.done, 10)
    (result,) = future.result().results
    assert not result.successful and result.reason == \
        "crop.stride is read-only on a running node: restart it with the new rig file"


def test_silent_camera_gives_a_blank_view(live):
    tester, _, pipeline, _ = live
    # The left camera's last image is over 1 s old: silent past the 0.4 s timeout, so a blank view.
    roundtrip(tester, pipeline, rh.points(7), {"front": rh.image(7)}, gap_ms=1000)
    assert tester.spin_until(lambda: int(tester.diagnostics.get("camera/left/missing", 0)) >= 1, 5)


# -- bad inputs: each builder gives publish_frame's arguments for one bad frame at `stamp` --------------------

def good_images() -> dict[str, np.ndarray]:
    return {name: rh.image(1) for name in rh.CAMERAS}


def cloud_without_y(stamp: int) -> dict:
    msg = cloud_msg(rh.points(1), stamp)
    msg.fields = [f for f in msg.fields if f.name != "y"]
    return {"cloud": msg}


def cloud_with_short_data(stamp: int) -> dict:
    msg = cloud_msg(rh.points(1), stamp)
    msg.width += 10
    msg.row_step += 10 * msg.point_step
    return {"cloud": msg}


def empty_cloud(stamp: int) -> dict:
    return {"cloud": cloud_msg(np.zeros((0, 4), np.float32), stamp)}


def yuv_image(stamp: int) -> dict:
    msg = make_image(rh.image(1), make_header(stamp + 5 * MS, "front"))
    msg.encoding = "yuv422"
    return {"images": {**good_images(), "front": msg}}


def image_of_the_wrong_size(stamp: int) -> dict:
    return {"images": {**good_images(), "left": np.zeros((50, 100, 3), np.uint8)}}


def all_zero_camera_info(stamp: int) -> dict:
    zero = Intrinsics(width=rh.WIDTH, height=rh.HEIGHT, K=np.zeros((3, 3)), P=np.zeros((3, 4)))
    return {"info": make_camera_info(zero, make_header(stamp, "front"))}


def repeated_stamp(stamp: int) -> dict:
    """The stamp of the good frame just answered (a driver that stamps badly)."""
    return {"cloud": cloud_msg(rh.points(1), stamp - 200 * MS)}


BAD_INPUTS = {cloud_without_y: "no 'y' field", cloud_with_short_data: "data is", empty_cloud: "is empty",
              yuv_image: "yuv422", image_of_the_wrong_size: "100 x 50", all_zero_camera_info: "all zero",
              repeated_stamp: "is not newer"}
SERVED_ANYWAY = {all_zero_camera_info}  # a bad CameraInfo is dropped and the last good one serves the frame


def send_until_warned(tester, log: Path, make_bad, words: str, tries: int = 3) -> int:
    """Publish the bad frame until the node's log names the problem; its stamp. A lost message (best effort)
    means no warning yet, so the frame is sent again."""
    for _ in range(tries):
        stamp = Stamps.take(200)
        bad = make_bad(stamp)
        tester.publish_frame(stamp, rh.points(1), bad.get("images", good_images()), bad.get("info"), bad.get("cloud"))
        if tester.spin_until(lambda: words in log.read_text(), 3):
            return stamp
    pytest.fail(f"no warning with {words!r} in the node's log")


def test_bad_inputs_are_survived_and_the_next_frame_served(live):
    tester, process, pipeline, log = live
    for make_bad, words in BAD_INPUTS.items():
        bad_stamp = send_until_warned(tester, log, make_bad, words)
        assert process.poll() is None, make_bad.__name__
        roundtrip(tester, pipeline, rh.points(2), good_images(), gap_ms=200)
        assert make_bad in SERVED_ANYWAY or bad_stamp not in tester.labels, make_bad.__name__


def test_non_finite_points_are_served_in_place_and_a_silent_lidar_is_warned(live):
    tester, process, pipeline, log = live
    # NaN and inf points in an organised, non-dense cloud are served: unlabelled, in place.
    points = rh.points(3, 3000)
    points[::7, 0] = np.nan
    points[3::11, 2] = np.inf
    msg, cloud, seg = roundtrip(tester, pipeline, points, good_images(),
                                cloud=lambda stamp: cloud_msg(points, stamp, width=1000, height=3))
    assert (msg.width, msg.height, msg.is_dense) == (1000, 3, False)
    assert (seg.labels[::7] == 0).all() and (cloud.extras["confidence"][3::11] == 0).all()
    # LiDAR silent past sync.lidar_timeout (1 s): a warning, and the node still there.
    assert tester.spin_until(lambda: "no PointCloud2 on /points for" in log.read_text(), 4)
    assert process.poll() is None


def test_diagnostic_keys_are_namespaced_and_the_readme_lists_each():
    from collections import deque

    from epmf_ros.core.sync import SyncStats
    from epmf_ros.ros.diagnostics import NodeCounts, diagnostic_values

    values = diagnostic_values(NodeCounts(published=3), SyncStats(missing={"front": 2}), {"/points": 10.0},
                               deque([0.01]), deque([0.005]))
    assert values["frames/published"] == 3 and values["camera/front/missing"] == 2
    assert values["rate/points"] == "10.00" and values["latency/p50"] == "10.0"
    readme = (REPO / "README.md").read_text()
    for key in values:
        assert " " not in key and "(" not in key, key
        general = key.replace("/front/", "/<name>/").replace("rate/points", "rate/<topic>")
        assert f"`{general}`" in readme, general


def counters(tester) -> dict[str, int]:
    return {k: int(v) for k, v in tester.diagnostics.items() if v.isdigit()}


def accounted(c: dict[str, int]) -> int:
    return c["frames/published"] + c["frames/dropped/inference_behind"] + c["frames/dropped/bad_input"] + \
        c["frames/dropped/sync"] + c["frames/dropped/off_clock"]


def test_flood_at_20_hz_stays_bounded_and_counts_drops(live):
    tester, process, _, _ = live
    assert tester.spin_until(lambda: "clouds/received" in tester.diagnostics, 5)
    before = counters(tester)["clouds/received"]
    images = {name: rh.image(4) for name in rh.CAMERAS}
    points = rh.points(4)
    sent: dict[int, float] = {}
    start = time.perf_counter()
    for k in range(60):
        stamp = Stamps.take(50)
        sent[stamp] = time.perf_counter()
        tester.publish_frame(stamp, points, images)
        tester.spin_until(lambda k=k: time.perf_counter() >= start + (k + 1) * 0.05, 1)
    # Every cloud the node took is accounted for: published, or dropped and counted.
    assert tester.spin_until(lambda: counters(tester)["clouds/received"] >= before + 50
                             and accounted(counters(tester)) == counters(tester)["clouds/received"], 5), \
        counters(tester)
    assert process.poll() is None
    latencies = [tester.labels[s][0] - t for s, t in sent.items() if s in tester.labels]
    assert len(latencies) >= 10, "the node answered almost nothing"
    assert max(latencies) < 2.0, f"latency grew to {max(latencies):.2f} s"
    c = counters(tester)
    assert 12 < max(tester.lidar_rates) < 30, f"diagnostics said /points came at {max(tester.lidar_rates)} Hz"
    if len(latencies) < 50:
        assert c["frames/dropped/inference_behind"] > 0
    print(f"flood: {len(latencies)} of 60 answered, latency p50 {np.median(latencies) * 1000:.0f} ms, "
          f"max {max(latencies) * 1000:.0f} ms, counters {c}")


# -- hostile input, hostile clocks, Ctrl-C (issue 15) ---------------------------------------------------------

def answered_whole(tester, pipeline, points, images, publish, tries=3, expect=None) -> bool:
    """`publish(stamp)` sends a frame; True once an answer equals the pipeline's on `images` (or on
    `expect`, the images the node should have used). Retries only frames that got no answer at all."""
    want = expected(pipeline, points, images if expect is None else expect).labels
    for _ in range(tries):
        stamp = Stamps.take(300)
        publish(stamp)
        if tester.spin_until(lambda stamp=stamp: stamp in tester.labels, 5):
            labels = from_pointcloud2(tester.labels[stamp][1], extras=("label",)).extras["label"]
            if np.array_equal(labels, want):
                return True
    return False


def peak_memory_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    pytest.skip("no VmHWM in /proc")


def test_a_huge_camera_info_is_dropped_with_memory_bounded_and_the_next_frame_served(live):
    tester, process, pipeline, log = live
    points, good = rh.points(5), {name: rh.image(5) for name in rh.CAMERAS}
    roundtrip(tester, pipeline, points, good)  # a good CameraInfo is latched
    before = peak_memory_mb(process.pid)
    huge = Intrinsics.from_k(np.array(rh.K), 40_000, 40_000)  # a sane K, an absurd size, no image of it

    def huge_info_then_frame(stamp):
        tester.infos["front"].publish(make_camera_info(huge, make_header(stamp, "front")))
        time.sleep(0.02)
        tester.publish_frame(stamp, points, good, send_info=False)

    assert answered_whole(tester, pipeline, points, good, huge_info_then_frame)  # the last good one served
    assert "camera front: CameraInfo: image size 40000 x 40000 exceeds" in log.read_text()
    assert peak_memory_mb(process.pid) - before < 200, "the node allocated for the claimed size"
    assert process.poll() is None


def test_diagnostics_return_to_ok_once_the_cameras_are_back(live):
    tester, _, pipeline, _ = live
    roundtrip(tester, pipeline, rh.points(7), {"front": rh.image(7)}, gap_ms=1000)  # left silent: degraded
    assert tester.spin_until(lambda: tester.levels and tester.levels[-1][0] == 1, 3), tester.levels[-3:]
    mark = len(tester.levels)
    images = {name: rh.image(7) for name in rh.CAMERAS}
    for _ in range(20):  # whole frames at 5 Hz for 4 s, longer than the 2 s window
        tester.publish_frame(Stamps.take(200), rh.points(7), images)
        tester.spin_until(lambda: False, 0.2)
    assert (0, "ok") in tester.levels[mark:], tester.levels[mark:]
    assert int(tester.diagnostics["frames/degraded"]) >= 1  # the counts stay


def test_unusable_points_are_published_unlabelled_counted_and_warned_once(live):
    tester, _, pipeline, log = live
    good = {name: rh.image(8) for name in rh.CAMERAS}
    for points in (rh.points(8) * np.float32(1e37), np.full((3000, 4), np.nan, np.float32)):
        _, cloud, _ = roundtrip(tester, pipeline, points, good,
                                cloud=lambda stamp, points=points: cloud_msg(points, stamp))
        assert not cloud.extras["label"].any() and not cloud.extras["confidence"].any()
    text = log.read_text()
    assert "/points: no point of the cloud is finite and within range: published unlabelled" in text
    assert "RuntimeWarning" not in text  # no overflow: such values never reach the arithmetic
    assert tester.spin_until(lambda: int(tester.diagnostics.get("points/unusable", 0)) >= 6000, 3)


def test_a_camera_clock_ahead_is_named_and_the_other_camera_still_served(live):
    tester, _, pipeline, log = live
    points = rh.points(9)

    def left_ten_seconds_ahead(stamp):
        images = {"front": make_image(rh.image(9), make_header(stamp + 5 * MS, "front")),
                  "left": make_image(rh.image(9), make_header(stamp + 10_005 * MS, "left"))}
        tester.publish_frame(stamp, points, images)

    assert answered_whole(tester, pipeline, points, {}, left_ten_seconds_ahead, expect={"front": rh.image(9)})
    # By how much, against the LiDAR's clock run on by the wall clock since its last cloud (DDS delays blur it).
    offsets = re.findall(r"/left/image: stamps (\d+\.\d) s ahead of the LiDAR's clock \(/points\)", log.read_text())
    assert offsets and all(9.0 <= float(off) <= 10.5 for off in offsets), offsets


def test_one_far_future_cloud_does_not_cost_the_next_frame_its_images(live):
    tester, _, pipeline, log = live
    points, good = rh.points(10), {name: rh.image(10) for name in rh.CAMERAS}
    roundtrip(tester, pipeline, points, good)

    def future_cloud_then_frame(stamp):
        tester.clouds.publish(cloud_msg(points, stamp + 100 * 1_000_000_000))
        time.sleep(0.02)
        tester.publish_frame(stamp, points, good)

    assert answered_whole(tester, pipeline, points, good, future_cloud_then_frame)
    assert "cloud stamped 100." in log.read_text() and "ahead of the LiDAR's clock" in log.read_text()


def test_integer_intensities_far_from_the_models_normalisation_are_named(live):
    tester, _, pipeline, log = live
    points = rh.points(11)
    points[:, 3] = np.round(points[:, 3] * 255)  # a driver's raw uint8 reflectivity

    def uint8_cloud(stamp):
        columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "intensity": points[:, 3].astype(np.uint8)}
        return make_pointcloud2(build_cloud(columns), make_header(stamp, "lidar"), True)

    roundtrip(tester, pipeline, points, {name: rh.image(11) for name in rh.CAMERAS}, cloud=uint8_cloud)
    assert tester.spin_until(lambda: "/points: intensities reach 2" in log.read_text(), 3)


@pytest.mark.parametrize("argv, words", [
    (["--params-file", "/nonexistent/rig.yaml"], "/nonexistent/rig.yaml: params file not found"),
    (["--params-file", "{broken}"], "not valid YAML"),
    (["-p", "no-equals-sign"], "RCLError"),
])
def test_start_up_failures_are_one_line(tmp_path, argv, words):
    if not SEGMENTER.exists():
        pytest.skip(f"{SEGMENTER} not installed")
    (tmp_path / "broken.yaml").write_text("segmenter: {ros__parameters: [unclosed\n")
    argv = [arg.format(broken=tmp_path / "broken.yaml") for arg in argv]
    env = dict(os.environ, ROS_DOMAIN_ID=str(nc.random_domain(1, 100)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = subprocess.run([str(SEGMENTER), "--ros-args", *argv], capture_output=True, text=True, env=env,
                            timeout=60)
    assert result.returncode in (1, 2), result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("segmenter: error: ") and words in line


def test_repeated_sigints_shut_the_node_down_quietly(live, tmp_path):
    """`ros2 launch` passes Ctrl-C on as a second SIGINT, which lands inside the shutdown."""
    import signal

    _, _, _, log = live
    env = dict(os.environ, ROS_DOMAIN_ID=str(nc.random_domain(101, 200)))  # apart from the module's node
    out = tmp_path / "second.log"
    with open(out, "w") as handle:
        node = subprocess.Popen([str(SEGMENTER), "--ros-args", "--params-file", str(log.parent / "rig.yaml")],
                                stdout=handle, stderr=subprocess.STDOUT, env=env, cwd=REPO)
    try:
        end = time.monotonic() + 60
        while "segmenting" not in out.read_text() and time.monotonic() < end and node.poll() is None:
            time.sleep(0.1)
        assert "segmenting" in out.read_text(), out.read_text()
        # ros2 launch's double SIGINT, and more: one every millisecond until the node is gone, so that some
        # land inside every step of the shutdown (two, at a fixed gap, hit it only sometimes).
        end = time.monotonic() + 3
        while node.poll() is None and time.monotonic() < end:
            node.send_signal(signal.SIGINT)
            time.sleep(0.001)
        assert node.wait(20) == 0, out.read_text()
    finally:
        node.kill() if node.poll() is None else None
    text = out.read_text()
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    # Issue 36, item 3: the node says where its clouds went when it stops (none came: all zero).
    assert ("account: 0 clouds received, 0 published (0 degraded); not published: 0 inference behind, "
            "0 bad input, 0 sync (late or queue overflow), 0 off clock, 0 pending at stop") in text, text


def test_a_ctrl_c_while_the_node_activates_still_says_its_account(live):
    """The Ctrl-C of the test above can land after the configure line, while the node subscribes: the
    process exits 0 as after any Ctrl-C, and its account is said (it was lost when the interrupt left the
    constructor before the node was returned). The interrupt is raised where it landed, so the test is
    deterministic."""
    _, _, _, log = live
    script = ("import sys\n"
              "from epmf_ros.ros import node\n"
              "def interrupted(self):\n"
              "    raise KeyboardInterrupt\n"
              "node.Segmenter.activate = interrupted\n"
              f"sys.exit(node.main(['segmenter', '--ros-args', '--params-file', {str(log.parent / 'rig.yaml')!r}]))\n")
    env = dict(os.environ, ROS_DOMAIN_ID=str(nc.random_domain(101, 200)))
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=REPO,
                            timeout=60)
    text = result.stdout + result.stderr
    assert result.returncode == 0, text
    assert "segmenting" in text and "Traceback" not in text, text
    assert "account: 0 clouds received, 0 published" in text, text


def test_epmf_play_feeds_the_node_from_a_bag(live, tmp_path):
    """bag -> `epmf play` (a separate process) -> node -> labels equal to the pipeline's on the bag's frames.
    The bag's stamps lie far in the past: the node resynchronises when time jumps back."""
    from .test_bags import write_demo_bag

    tester, process, pipeline, log = live
    write_demo_bag(tmp_path / "bag", "mcap", frames=6, gt=False)
    command = [str(SEGMENTER.parent / "epmf"), "play", str(tmp_path / "bag"), "--rate", "0.5",
               "--wait-for-subscribers", "20", "--delay", "1.0"]
    played = subprocess.run(command, env=dict(os.environ), capture_output=True, text=True, timeout=60)
    assert played.returncode == 0, played.stderr
    assert "played 30 messages" in played.stdout  # 6 clouds + 2 cameras x (image + info) x 6
    stamps = [1_000_000_000 + k * 100 * MS for k in range(6)]
    tester.spin_until(lambda: all(s in tester.labels for s in stamps), 3)
    answered = [k for k, s in enumerate(stamps) if s in tester.labels]
    assert len(answered) >= 4, f"answered only frames {answered}"
    for k in answered:
        cloud = from_pointcloud2(tester.labels[stamps[k]][1], extras=("label", "confidence"))
        images = {name: rh.image(k) for name in rh.CAMERAS}
        assert_matches(cloud, rh.points(k, 500), expected(pipeline, rh.points(k, 500), images))
    assert "jumped back" in log.read_text() and process.poll() is None

