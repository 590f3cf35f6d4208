"""The node with its extrinsics and ego poses from TF (issue 32, items 1 and 2), over real DDS: one node
process for the module, on the rig of a bag converted from the shared KITTI frame with `extrinsics: tf`, no
T_cam_lidar of its own and `ego_motion.source: tf`. Its /tf_static comes from `epmf play` of that bag, a
separate process; frames and /tf are published from here.

In order (the node's TF tree carries over from test to test): /tf_static withheld, frames are served degraded
and /diagnostics names the missing pair; once played, labels equal the YAML rig's; poses on /tf compensate as
Odometry's do; a dynamic transform changed while the node runs changes the projection from the next frame."""

from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from epmf_ros.core.ego_motion import compensated, pose_matrix
from epmf_ros.core.frame import Frame
from epmf_ros.core.tf_tree import TFTree
from epmf_ros.ros.msgs.camera_info import make_camera_info
from epmf_ros.ros.msgs.image import make_image
from epmf_ros.ros.msgs.pointcloud import (
    build_cloud,
    from_pointcloud2,
    make_header,
    make_pointcloud2,
    stamp_ns,
)
from epmf_ros.ros.tf_messages import Transform, feed, make_tf_message

from . import node_clients as nc
from . import ros_helpers as rh
from .conftest import REALDATA, REPO
from .dataset_fixtures import kitti_from_realdata
from .test_node import MS, SEGMENTER, Stamps, stop
from .test_tf_bags import bag_messages

rclpy = pytest.importorskip("rclpy")

CAMERA, LIDAR = "image_2", "velo_link"  # the converted bag's frames
SPEED = 100.0  # m/s along the LiDAR's x: the image, 5 ms after the sweep, sees the scene half a metre on


def pose_at(stamp: int, speed: float = SPEED) -> np.ndarray:
    return pose_matrix([speed * (stamp % 10**12) / 1e9, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])


class TFTester:
    """The test's side of DDS: the rig's sensor topics and /tf, the labels and /diagnostics it receives."""

    __test__ = False

    def __init__(self, domain: int, rig):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, Image, PointCloud2
        from tf2_msgs.msg import TFMessage

        self.domain = domain
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("tf_tester", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        camera = rig.camera(CAMERA)
        self.cloud = self.node.create_publisher(PointCloud2, rig.lidar_topic, 2)
        self.image = self.node.create_publisher(Image, camera.image_topic, 2)
        self.info = self.node.create_publisher(CameraInfo, camera.info_topic, 2)
        self.tf = self.node.create_publisher(TFMessage, "/tf", 100)
        self.labels: dict[int, object] = {}
        self.status: tuple[int, str, dict[str, str]] | None = None  # level, message, values
        self.node.create_subscription(PointCloud2, "/segmenter/labels",
                                      lambda msg: self.labels.__setitem__(stamp_ns(msg.header), msg),
                                      qos_profile_sensor_data)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if status.name.lstrip("/").startswith("segmenter"):  # the node's full name
                level = status.level
                level = int.from_bytes(level, "little") if isinstance(level, bytes) else int(level)
                self.status = (level, status.message, {kv.key: kv.value for kv in status.values})

    def spin_until(self, condition, timeout: float) -> bool:
        return rh.spin_until(self.executor, condition, timeout)

    def connected(self) -> bool:
        return all(p.get_subscription_count() for p in (self.cloud, self.image, self.info, self.tf)) and \
            self.node.count_publishers("/segmenter/labels") > 0

    def poses(self, stamp: int, speed: float = 0.0) -> None:
        """odom -> velo_link around the sweep, as an odometry's /tf; speed 0: identity, nothing moves."""
        for at in (stamp - 50 * MS, stamp, stamp + 5 * MS, stamp + 100 * MS):
            T = pose_at(at, speed) if speed else np.eye(4)
            self.tf.publish(make_tf_message([Transform("odom", LIDAR, at, T)]))

    def frame(self, stamp: int, kitti: dict) -> object | None:
        """CameraInfo and image 5 ms after the sweep, then the cloud; the labels that come back, or None."""
        header = make_header(stamp + 5 * MS, CAMERA)
        self.info.publish(make_camera_info(kitti["intrinsics"], header))
        self.image.publish(make_image(kitti["image"], header))
        time.sleep(0.02)
        points = kitti["points"]
        columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "intensity": points[:, 3]}
        self.cloud.publish(make_pointcloud2(build_cloud(columns), make_header(stamp, LIDAR), True))
        if not self.spin_until(lambda: stamp in self.labels, 10):
            return None
        return from_pointcloud2(self.labels[stamp], extras=("label",)).extras["label"]

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def tf_rig(bag: Path, model: Path) -> Path:
    """The converted bag's rig with extrinsics from TF (its T_cam_lidar taken out) and ego poses from /tf."""
    document = yaml.safe_load((bag / "rig.yaml").read_text())
    params = document["segmenter"]["ros__parameters"]
    del params["camera"][CAMERA]["T_cam_lidar"]
    params.update({"extrinsics": "tf", "model": {"path": str(model), "threads": 1, "prepare": "cpu"},
                   "ego_motion": {"source": "tf", "fixed_frame": "odom", "base_frame": LIDAR},
                   "diagnostics": {"period": 0.3}})
    path = bag.parent / "tf_rig.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """(tester, kitti frame, pipeline, bag, log): the node started on the TF rig, /tf_static not yet sent."""
    if not REALDATA.is_dir():
        pytest.skip(f"real frames not found at {REALDATA}")
    if not SEGMENTER.exists():
        pytest.skip(f"{SEGMENTER} not installed")
    from epmf_ros.core.engine import Engine
    from epmf_ros.core.fusion import FusionPipeline
    from epmf_ros.core.rig import load_rig
    from epmf_ros.ros.bags import read_frames
    from epmf_ros.tools.cli import main as epmf

    folder = tmp_path_factory.mktemp("node_tf")
    seq = kitti_from_realdata(REALDATA / "kitti_000008", folder / "seq")
    bag = folder / "bag"
    assert epmf(["convert", "semantickitti", str(seq), "--out", str(bag), "--no-progress"]) == 0
    model = REPO / "models" / "epmf_synthetic.onnx"
    yaml_rig = load_rig(bag / "rig.yaml")
    (item,) = list(read_frames(bag, yaml_rig))
    view = item.frame.views[CAMERA]
    kitti = {"points": item.frame.points, "image": np.ascontiguousarray(view.image),
             "intrinsics": view.intrinsics}
    pipeline = FusionPipeline(yaml_rig, Engine(model, ("CPUExecutionProvider",), 1, len(yaml_rig.classes),
                                               prepare="cpu"))
    domain, log = nc.random_domain(), folder / "segmenter.log"
    rig_file = tf_rig(bag, model)
    with pytest.MonkeyPatch.context() as patch:
        for key, value in nc.node_env(domain).items():
            patch.setenv(key, value)
        process = nc.start([str(SEGMENTER), "--ros-args", "--params-file", str(rig_file)], log, domain)
        tester = TFTester(domain, yaml_rig)
        try:
            if not tester.spin_until(tester.connected, 60):
                pytest.fail(f"node did not come up; its log:\n{log.read_text()}")
            yield tester, kitti, pipeline, bag, log
        finally:
            tester.close()
            stop(process)


def labels_with(pipeline, kitti: dict, T: np.ndarray) -> np.ndarray:
    view = replace(pipeline.rig.camera(CAMERA).view(kitti["image"], kitti["intrinsics"]), T_cam_lidar=T)
    return pipeline(Frame(points=kitti["points"], views={CAMERA: view})).labels


def served(tester: TFTester, kitti: dict, want, tries: int = 8, speed: float = 0.0,
           before=lambda stamp: None) -> tuple[bool, object]:
    """Frames (fresh stamps) until one comes back as `want(labels, stamp)` says; DDS may lose one on a
    loaded machine. Returns (found, the last labels)."""
    labels = None
    for _ in range(tries):
        stamp = Stamps.take(300)
        before(stamp)
        tester.poses(stamp, speed)
        time.sleep(0.05)
        labels = tester.frame(stamp, kitti)
        if labels is not None and want(labels, stamp):
            return True, labels
    return False, labels


def test_without_tf_static_frames_are_served_degraded_and_diagnostics_name_the_pair(live):
    tester, kitti, _, _, log = live
    key = f"camera/{CAMERA}/tf_missing"

    def named() -> bool:  # a frame whose CameraInfo came: the pair is known (before it, "? <- velo_link")
        return bool(tester.status) and tester.status[2].get(key, "").startswith(f"{CAMERA} <- {LIDAR}")

    for _ in range(5):
        found, labels = served(tester, kitti, lambda labels, _: True)
        assert found, log.read_text()
        assert not labels.any()  # the only camera left out: every point unlabelled
        if tester.spin_until(named, 2):
            break
    assert named(), (tester.status, log.read_text())
    level, message, values = tester.status
    assert level == 1 and f"no transform {CAMERA} <- {LIDAR} (camera {CAMERA}) in TF" in message
    missing = values[key]
    assert missing.startswith(f"{CAMERA} <- {LIDAR}: frame '{CAMERA}' is not in"), missing
    assert int(values["frames/degraded"]) >= 1
    assert f"camera {CAMERA}: no transform {CAMERA} <- {LIDAR} in TF" in log.read_text()


def test_once_tf_static_is_played_labels_equal_the_yaml_rigs(live):
    tester, kitti, pipeline, bag, log = live
    want = labels_with(pipeline, kitti, pipeline.rig.camera(CAMERA).T_cam_lidar)
    assert want.any()
    player = subprocess.run([sys.executable, "-m", "epmf_ros.tools.cli", "play", str(bag), "--topics",
                             "/tf_static", "--delay", "0.3"], cwd=REPO, env=nc.node_env(tester.domain),
                            capture_output=True, text=True, timeout=60)
    assert player.returncode == 0, player.stdout + player.stderr
    found, labels = served(tester, kitti, lambda labels, _: np.array_equal(labels, want))
    assert found, f"labels {np.bincount(labels) if labels is not None else None}; log:\n{log.read_text()}"
    assert f"transform {CAMERA} <- {LIDAR} found in TF: in use from this frame" in log.read_text()
    assert tester.spin_until(lambda: tester.status[2].get(f"camera/{CAMERA}/tf_missing") == "", 5)
    assert "differ by" not in log.read_text()  # no file extrinsic to compare with


def tf_static_tree(bag: Path) -> TFTree:
    tree = TFTree()
    ((_, msg),) = bag_messages(bag)["/tf_static"]
    feed(tree, msg, static=True)
    return tree


def test_poses_on_tf_compensate_the_transform_at_the_cameras_stamp(live):
    tester, kitti, pipeline, bag, log = live
    T = tf_static_tree(bag).lookup(CAMERA, LIDAR)
    still = labels_with(pipeline, kitti, T)

    def want(labels, stamp):
        moved = compensated(T, np.eye(4), pose_at(stamp), pose_at(stamp + 5 * MS))
        return np.array_equal(labels, labels_with(pipeline, kitti, moved))

    found, labels = served(tester, kitti, want, speed=SPEED)
    assert found, log.read_text()
    assert not np.array_equal(labels, still)  # the motion did move the projection


def test_a_dynamic_transform_changed_while_running_changes_the_projection_from_the_next_frame(live):
    tester, kitti, pipeline, bag, log = live
    T_lidar_camera = np.linalg.inv(tf_static_tree(bag).lookup(CAMERA, LIDAR))
    answers = []
    for degrees in (2.0, -2.0):
        a = np.radians(degrees)
        turn = pose_matrix([0.0, 0.0, 0.0], [0.0, np.sin(a / 2), 0.0, np.cos(a / 2)])  # about the camera's y
        sent: dict[int, np.ndarray] = {}

        def publish(stamp, turn=turn, sent=sent):
            msg = make_tf_message([Transform(LIDAR, CAMERA, stamp, T_lidar_camera @ turn)])
            tree = TFTree()
            feed(tree, msg, static=False)  # what the node reads from it, to the bit
            sent[stamp] = tree.lookup(CAMERA, LIDAR, stamp)
            tester.tf.publish(msg)

        found, labels = served(tester, kitti, lambda labels, stamp, sent=sent: np.array_equal(
            labels, labels_with(pipeline, kitti, sent[stamp])), before=publish)
        assert found, log.read_text()
        answers.append(labels)
    assert not np.array_equal(answers[0], answers[1])
