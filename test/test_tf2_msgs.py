"""tf2_msgs/msg/TFMessage in this environment: the distro's or the one the set-up builds (interfaces/).

Each check runs in a fresh interpreter with no ROS variable set, as an entry point or `make demo` starts.
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import textwrap
from pathlib import Path

REAL_HASH_SOURCE = "rosbags' ROS2_JAZZY type store"

# what a fresh shell has: none of what sourcing a workspace or the wheels' start-up hook sets
UNSET = ("PYTHONPATH", "LD_LIBRARY_PATH", "AMENT_PREFIX_PATH", "_ROS_WHEELS_BOOTSTRAP_COMPLETE")
CLEAN = {key: value for key, value in os.environ.items() if key not in UNSET}


def run_clean(code: str, env: dict[str, str] | None = None,
              timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          env=env or CLEAN, cwd="/", timeout=timeout)


def real_hash() -> str:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY).hash_rihs01("tf2_msgs/msg/TFMessage")


def test_tfmessage_imports_in_a_clean_interpreter():
    result = run_clean("""
        from tf2_msgs.msg import TFMessage
        from geometry_msgs.msg import TransformStamped
        print(TFMessage.__module__, TFMessage.get_fields_and_field_types())
    """)
    assert result.returncode == 0, result.stderr
    assert "'transforms': 'sequence<geometry_msgs/TransformStamped>'" in result.stdout


def test_the_built_type_has_the_real_tf2_msgs_type_hash():
    """The hash rosidl computed when the package was built (share/tf2_msgs/msg/TFMessage.json) is the one
    rosbags' own Jazzy type store gives, an independent source: so the distro's tools match our topics."""
    result = run_clean("import tf2_msgs; print(tf2_msgs.__file__)")
    assert result.returncode == 0, result.stderr
    # the prefix the package was installed into (the venv, or a distro's /opt/ros/jazzy) holds share/tf2_msgs
    package = Path(result.stdout.strip()).resolve()
    share = next(p / "share" / "tf2_msgs" for p in package.parents if (p / "share" / "tf2_msgs").is_dir())
    description = json.loads((share / "msg" / "TFMessage.json").read_text())
    hashes = {entry["type_name"]: entry["hash_string"] for entry in description["type_hashes"]}
    assert hashes["tf2_msgs/msg/TFMessage"] == real_hash(), REAL_HASH_SOURCE


def test_a_tfmessage_serialises_and_reads_back_as_rosbags_reads_it():
    """rclpy's CDR bytes of a TFMessage deserialise with rosbags' Jazzy definition: the same wire format."""
    result = run_clean("""
        from geometry_msgs.msg import TransformStamped
        from rclpy.serialization import serialize_message
        from tf2_msgs.msg import TFMessage
        t = TransformStamped()
        t.header.frame_id, t.child_frame_id = "base_link", "lidar"
        t.header.stamp.sec, t.transform.translation.z, t.transform.rotation.w = 7, 1.73, 1.0
        print(serialize_message(TFMessage(transforms=[t])).hex())
    """)
    assert result.returncode == 0, result.stderr
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    message = store.deserialize_cdr(bytes.fromhex(result.stdout.strip()), "tf2_msgs/msg/TFMessage")
    (transform,) = message.transforms
    assert (transform.header.frame_id, transform.child_frame_id) == ("base_link", "lidar")
    assert (transform.header.stamp.sec, transform.transform.translation.z) == (7, 1.73)


SUBSCRIBER = """
    import sys, time
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from tf2_msgs.msg import TFMessage
    rclpy.init()
    node = rclpy.create_node("tf_listener_probe")
    got = []
    qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(TFMessage, "/tf_static", got.append, qos)
    deadline = time.monotonic() + 40
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.2)
    info = node.get_publishers_info_by_topic("/tf_static")
    hashes = sorted({str(i.topic_type_hash) for i in info})
    print("received", [t.child_frame_id for m in got[:1] for t in m.transforms], hashes, flush=True)
"""

PUBLISHER = """
    import time
    import rclpy
    from geometry_msgs.msg import TransformStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from tf2_msgs.msg import TFMessage
    rclpy.init()
    node = rclpy.create_node("tf_static_probe")
    qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    publisher = node.create_publisher(TFMessage, "/tf_static", qos)
    t = TransformStamped()
    t.header.frame_id, t.child_frame_id, t.transform.rotation.w = "base_link", "camera_optical", 1.0
    publisher.publish(TFMessage(transforms=[t]))
    end = time.monotonic() + 30
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.2)
"""


def test_a_tfmessage_crosses_dds_with_the_real_type_hash():
    """Published latched on /tf_static by one process, received by another; the endpoint's type hash, which
    DDS discovery carries from the generated type support, is the real one."""
    env = dict(CLEAN, ROS_DOMAIN_ID=str(random.randint(1, 100)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    publisher = subprocess.Popen([sys.executable, "-c", textwrap.dedent(PUBLISHER)], env=env, cwd="/",
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        result = run_clean(SUBSCRIBER, env=env, timeout=90)
    finally:
        publisher.kill()
        publisher.communicate()
    assert result.returncode == 0, result.stderr
    assert "received ['camera_optical']" in result.stdout, result.stdout + result.stderr
    hash_hex = real_hash().removeprefix("RIHS01_")
    assert hash_hex in result.stdout, result.stdout


def test_the_set_up_uses_a_distros_tf2_msgs_where_one_imports(tmp_path):
    """With a tf2_msgs importable from outside the venv (a sourced ROS 2 Jazzy puts its own on PYTHONPATH),
    the set-up step builds nothing and says whose it uses."""
    distro = tmp_path / "opt" / "ros" / "jazzy" / "lib" / "python3.11" / "site-packages" / "tf2_msgs"
    (distro / "msg").mkdir(parents=True)
    (distro / "__init__.py").write_text("")
    (distro / "msg" / "__init__.py").write_text("class TFMessage:\n    pass\n")
    env = dict(CLEAN, PYTHONPATH=str(distro.parent))
    script = Path(__file__).resolve().parents[1] / "interfaces" / "install_tf2_msgs.py"
    result = subprocess.run([sys.executable, str(script), "--work", str(tmp_path / "work")],
                            capture_output=True, text=True, env=env, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"tf2_msgs: the distro's, {distro / '__init__.py'}"
    assert not (tmp_path / "work").exists()


def test_rclpy_tfmessages_feed_the_tree_as_bag_messages_do():
    """ros/tf_messages is duck-typed: rclpy's TFMessage (the node's) and rosbags' (a bag's) read alike."""
    import numpy as np

    from epmf_ros.core.ego_motion import pose_matrix
    from epmf_ros.core.tf_tree import TFTree
    from epmf_ros.ros.bags import jazzy_typestore
    from epmf_ros.ros.tf_messages import Transform, feed, make_tf_message

    T = pose_matrix([0.9, 0.1, 1.8], [0.01, -0.02, 0.7, 0.71])
    transforms = [Transform("base_link", "lidar", 5_000_000_123, T)]
    for typestore in (None, jazzy_typestore()):
        tree = TFTree()
        (read,) = feed(tree, make_tf_message(transforms, typestore), static=False)
        assert (read.parent, read.child, read.stamp_ns) == ("base_link", "lidar", 5_000_000_123)
        assert np.allclose(tree.lookup("base_link", "lidar", 5_000_000_123), T, atol=1e-15)
