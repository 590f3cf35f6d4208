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
CAR1 = {}  # rig keys of /car1 only (`-p`), beside the shared file
CAR2 = {}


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
    assert tester.spin_until(lambda: f"no PointCloud2 on {REMAPPED} for" in log.read_text(), 5), log.read_text()
    assert tester.spin_until(lambda: statuses.values("/car1/segmenter: fusion"), 5)
    assert statuses.by_name["/car1/segmenter: fusion"].message == f"no cloud on {REMAPPED}"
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
