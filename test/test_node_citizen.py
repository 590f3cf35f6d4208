"""The segmenter as one node of a vehicle stack (issue 33): two instances in namespaces /car1 and /car2 from
one rig file keyed `/**`, /car1 with its LiDAR remapped; remaps, namespaces, the input's fields kept, the
class-filtered cloud, QoS overrides, lazy outputs and processing-time diagnostics, seen through rclpy
clients as the real tools see them."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from . import node_clients as nc
from . import ros_helpers as rh
from .test_node import SEGMENTER, Stamps, Tester, cloud_msg, export_small_model, stop

rclpy = pytest.importorskip("rclpy")

REMAPPED = "/velodyne_points"  # /car1's `-r /points:=/velodyne_points`
DROPPED = ["unlabeled", "car"]  # /car1's output.filtered.drop_classes (indices 0 and 1)
CAR1 = {  # rig keys and rclpy's QoS overrides of /car1 only (`-p`), beside the shared file
    "output.filtered.drop_classes": f"[{','.join(DROPPED)}]",
    "qos_overrides./car1/segmenter/labels.publisher.durability": "transient_local",
    "diagnostics.processing_warn_ms": 0.001,
}
CAR2 = {"output.lazy": "true"}


def rig_for_every_node(folder, model) -> object:
    """The test rig keyed `/**`, as a file shared by namespaced instances must be."""
    path = rh.write_rig(folder, model.name, **{"output.overlay": False})
    document = yaml.safe_load(path.read_text())
    path.write_text(yaml.safe_dump({"/**": document["segmenter"]}))
    return path


def minus_p(values: dict) -> list[str]:
    return [arg for key, value in values.items() for arg in ("-p", f"{key}:={value}")]


class Statuses:
    """/diagnostics statuses by name, and a publisher of /car1's remapped cloud."""

    def __init__(self, tester: Tester) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import PointCloud2

        self.by_name: dict[str, object] = {}
        tester.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_array, 50)
        self.remapped = tester.node.create_publisher(PointCloud2, REMAPPED, 10)

    def _on_array(self, msg) -> None:
        for status in msg.status:
            self.by_name[status.name] = status

    def values(self, name: str) -> dict[str, str]:
        status = self.by_name.get(name)
        return {kv.key: kv.value for kv in status.values} if status else {}


@pytest.fixture(scope="module")
def cars(tmp_path_factory):
    """(tester, statuses, {car: (process, log)}): /car1 and /car2 from one file, /car1's LiDAR remapped."""
    if not SEGMENTER.exists():
        pytest.skip(f"{SEGMENTER} not installed")
    folder = tmp_path_factory.mktemp("cars")
    rig_file = rig_for_every_node(folder, export_small_model(folder / "small.onnx"))
    domain = nc.random_domain()
    extra = {"car1": ["-r", f"/points:={REMAPPED}", *minus_p(CAR1)], "car2": minus_p(CAR2)}
    nodes = {}
    for car in ("car1", "car2"):
        log = folder / f"{car}.log"
        command = [str(SEGMENTER), "--ros-args", "--params-file", str(rig_file), "-r", f"__ns:=/{car}",
                   *extra[car]]
        nodes[car] = (nc.start(command, log, domain), log)
    tester = Tester(domain)
    statuses = Statuses(tester)
    statuses.rig_file = rig_file  # for a start of its own
    try:
        for car, (process, log) in nodes.items():
            if not nc.wait_for_log(log, "segmenting", 60, process):
                pytest.fail(f"/{car}/segmenter did not come up; its log:\n{log.read_text()}")
        yield tester, statuses, nodes
    finally:
        tester.close()
        for process, _ in nodes.values():
            stop(process)


def publish(tester: Tester, cloud_publisher, stamp: int, cloud) -> None:
    """CameraInfo and images of both cameras (5 ms after the sweep), then the cloud on `cloud_publisher`."""
    from epmf_ros.ros.msgs.camera_info import make_camera_info
    from epmf_ros.ros.msgs.image import make_image
    from epmf_ros.ros.msgs.pointcloud import make_header

    for name in rh.CAMERAS:
        header = make_header(stamp + 5_000_000, name)
        tester.infos[name].publish(make_camera_info(rh.intrinsics(), header))
        tester.images[name].publish(make_image(rh.image(1), header))
    cloud_publisher.publish(cloud)


def test_two_namespaced_instances_give_two_statuses_named_by_their_nodes(cars):
    """Defect 2: both said `segmenter: fusion` with hardware_id `lidar`."""
    tester, statuses, _ = cars
    names = ("/car1/segmenter: fusion", "/car2/segmenter: fusion")
    assert tester.spin_until(lambda: all(name in statuses.by_name for name in names), 10), \
        sorted(statuses.by_name)
    assert {statuses.by_name[name].hardware_id for name in names} == {"lidar"}  # the rig's LiDAR frame


def test_a_remapped_lidar_is_named_by_its_resolved_topic(cars):
    """Defect 1: the log and the diagnostics keys said /points while the subscription was on the remap."""
    tester, statuses, nodes = cars
    process, log = nodes["car1"]
    assert f"segmenting {REMAPPED} with cameras" in log.read_text()
    said = f"no PointCloud2 on {REMAPPED} for"
    assert tester.spin_until(lambda: said in log.read_text(), 5), log.read_text()
    status = "/car1/segmenter: fusion"
    assert tester.spin_until(lambda: getattr(statuses.by_name.get(status), "message", "") ==
                             f"no cloud on {REMAPPED}", 5), statuses.by_name.get(status)
    points = rh.points(1, 300)
    for _ in range(5):
        stamp = Stamps.take(100)
        publish(tester, statuses.remapped, stamp, cloud_msg(points, stamp))
        if tester.spin_until(lambda: f"rate/{REMAPPED[1:]}" in statuses.values("/car1/segmenter: fusion"), 1):
            break
    values = statuses.values("/car1/segmenter: fusion")
    assert f"rate/{REMAPPED[1:]}" in values and "rate/points" not in values, values
    assert "/points" not in log.read_text().replace(REMAPPED, "")
    assert process.poll() is None


def cloud_with_ring_time_and_a_gap(points: np.ndarray, stamp: int):
    """x, y, z (0-11), a 4-byte gap of 0xAB, intensity (16), ring uint16 (20), 2 bytes 0xCD, time (24)."""
    from sensor_msgs.msg import PointCloud2, PointField

    from epmf_ros.ros.msgs.pointcloud import FLOAT32, UINT16, make_header

    dtype = np.dtype({"names": ["x", "y", "z", "intensity", "ring", "time"],
                      "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"],
                      "offsets": [0, 4, 8, 16, 20, 24], "itemsize": 28})
    raw = np.full((len(points), 28), 0xAB, np.uint8)
    raw[:, 22:24] = 0xCD
    table = raw.reshape(-1).view(dtype)
    for k, name in enumerate(("x", "y", "z", "intensity")):
        table[name] = points[:, k]
    table["ring"] = np.arange(len(points)) % 64
    table["time"] = np.linspace(0, 0.1, len(points))
    fields = [PointField(name=name, offset=dtype.fields[name][1], datatype=kind, count=1)
              for name, kind in zip(dtype.names, [FLOAT32] * 4 + [UINT16, FLOAT32], strict=True)]
    return PointCloud2(header=make_header(stamp, "lidar"), height=1, width=len(points), fields=fields,
                       is_bigendian=False, point_step=28, row_step=28 * len(points), data=raw.tobytes(),
                       is_dense=True), raw


class Outputs:
    """/car1's labels and filtered clouds by stamp."""

    def __init__(self, tester: Tester) -> None:
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import PointCloud2

        from epmf_ros.ros.msgs.pointcloud import stamp_ns

        self.labels, self.filtered = {}, {}
        for topic, into in (("labels", self.labels), ("filtered", self.filtered)):
            def keep(msg, into=into) -> None:
                into[stamp_ns(msg.header)] = msg

            tester.node.create_subscription(PointCloud2, f"/car1/segmenter/{topic}", keep,
                                            qos_profile_sensor_data)


def test_the_input_layout_is_kept_and_the_filtered_cloud_holds_the_other_classes(cars):
    from epmf_ros.ros.msgs.pointcloud import from_pointcloud2

    tester, statuses, _ = cars
    outputs = Outputs(tester)
    points = rh.points(3, 2000)
    for _ in range(10):  # best effort: discovery may lose the first frames
        stamp = Stamps.take(200)
        cloud, raw = cloud_with_ring_time_and_a_gap(points, stamp)
        publish(tester, statuses.remapped, stamp, cloud)
        if tester.spin_until(lambda stamp=stamp: stamp in outputs.labels and stamp in outputs.filtered, 2):
            break
    labels, filtered = outputs.labels[stamp], outputs.filtered[stamp]
    assert [f.name for f in labels.fields] == ["x", "y", "z", "intensity", "ring", "time", "label",
                                               "confidence", "rgb"]
    out = np.frombuffer(bytes(labels.data), np.uint8).reshape(len(points), labels.point_step)
    np.testing.assert_array_equal(out[:, :28], raw)  # the input's bytes, gaps and all
    decoded = from_pointcloud2(labels, extras=("label", "confidence"))
    label, seen = decoded.extras["label"], decoded.extras["confidence"] > 0
    rows = seen & ~np.isin(label, [0, 1])  # drop_classes: unlabeled, car; unseen points left out
    assert 0 < rows.sum() < len(points)
    assert filtered.fields == labels.fields and filtered.width == rows.sum()
    kept = np.frombuffer(bytes(filtered.data), np.uint8).reshape(-1, labels.point_step)
    np.testing.assert_array_equal(kept, out[rows])


def test_an_input_field_named_like_a_label_field_is_warned_once(cars):
    from sensor_msgs.msg import PointField

    from epmf_ros.ros.msgs.pointcloud import FLOAT32

    tester, statuses, nodes = cars
    log = nodes["car1"][1]
    points = rh.points(5, 300)
    for _ in range(5):
        stamp = Stamps.take(200)
        cloud, _ = cloud_with_ring_time_and_a_gap(points, stamp)
        in_the_gap = PointField(name="rgb", offset=12, datatype=FLOAT32, count=1)
        cloud.fields = [*cloud.fields, in_the_gap]
        publish(tester, statuses.remapped, stamp, cloud)
        if nc.wait_for_log(log, "the input cloud has fields named rgb", 1):
            break
    assert log.read_text().count("the input cloud has fields named rgb: the output's rgb are the node's") == 1


def test_a_qos_override_makes_the_output_transient_local_for_a_late_subscriber(cars):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2

    tester, statuses, _ = cars
    late = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    tester.node.create_subscription(PointCloud2, "/car1/segmenter/labels", late.append, qos)
    assert tester.spin_until(lambda: late, 5), "no message kept for a late subscriber"


def test_processing_time_over_its_thresholds_turns_the_status_warn_then_error(cars):
    tester, statuses, _ = cars
    name = "/car1/segmenter: fusion"

    def level_after_a_frame(level: int) -> bool:
        stamp = Stamps.take(200)
        publish(tester, statuses.remapped, stamp, cloud_msg(rh.points(2, 500), stamp))
        status = statuses.by_name.get(name)
        return tester.spin_until(lambda: statuses.by_name[name].message.startswith("processing p99")
                                 and int.from_bytes(statuses.by_name[name].level, "little") == level, 0.6) \
            if status else False

    assert any(level_after_a_frame(1) for _ in range(8)), statuses.by_name[name].message
    assert "above 0.001 ms" in statuses.by_name[name].message
    assert nc.set_parameter(tester, "diagnostics.processing_error_ms", 0.002, node="/car1/segmenter")[0]
    assert any(level_after_a_frame(2) for _ in range(8)), statuses.by_name[name].message
    assert float(statuses.values(name)["processing/p99"]) > 0


def test_a_lazy_node_infers_nothing_until_an_output_has_a_subscriber(cars):
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2

    tester, statuses, _ = cars
    name, points = "/car2/segmenter: fusion", rh.points(4, 500)
    for _ in range(4):
        stamp = Stamps.take(200)
        publish(tester, tester.clouds, stamp, cloud_msg(points, stamp))
        tester.spin_until(lambda: False, 0.3)
    skipped = "frames/skipped/no_subscriber"
    assert tester.spin_until(lambda: int(statuses.values(name).get(skipped, 0)) >= 2, 3)
    assert statuses.values(name)["frames/published"] == "0"
    got = []
    tester.node.create_subscription(PointCloud2, "/car2/segmenter/labels", got.append,
                                    qos_profile_sensor_data)
    for _ in range(10):
        stamp = Stamps.take(200)
        publish(tester, tester.clouds, stamp, cloud_msg(points, stamp))
        if tester.spin_until(lambda: got, 1):
            break
    assert got, "no labels once subscribed"
    assert tester.spin_until(lambda: int(statuses.values(name).get("frames/published", 0)) >= 1, 3)


def test_an_unknown_class_name_stops_the_start_with_the_nearest_one(cars):
    import subprocess

    rig_file = cars[1].rig_file
    result = subprocess.run([str(SEGMENTER), "--ros-args", "--params-file", str(rig_file), "-p",
                             "output.filtered.keep_classes:=[cars,road]"], capture_output=True, text=True,
                            env=nc.node_env(nc.random_domain()), timeout=60)
    assert result.returncode == 2, result.stderr
    *_, line = result.stderr.strip().splitlines()  # after the model's INFO lines: the class check follows it
    assert line == (f"segmenter: error: {rig_file}: output.filtered.keep_classes: unknown class 'cars' "
                    "(did you mean 'car'?)")
