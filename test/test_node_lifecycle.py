"""`segmenter_managed`: the segmenter as a lifecycle node, driven through its lifecycle services as
`ros2 lifecycle set` drives it: labels only while active, a failed configure that says why, the model kept
over a deactivate."""

from __future__ import annotations

import pytest

from . import node_clients as nc
from . import ros_helpers as rh
from .test_node import Stamps, Tester, export_small_model, stop, warm_up

rclpy = pytest.importorskip("rclpy")


@pytest.fixture(scope="module")
def managed(tmp_path_factory):
    """(tester, process, pipeline, log, rig folder): a managed node started with a model file that is empty."""
    from epmf_ros.core.engine import Engine
    from epmf_ros.core.fusion import FusionPipeline
    from epmf_ros.core.rig import load_rig

    folder = tmp_path_factory.mktemp("managed")
    export_small_model(folder / "small.onnx")
    (folder / "empty.onnx").write_bytes(b"")
    rig = load_rig(rh.write_rig(folder, "small.onnx"))
    pipeline = FusionPipeline(rig, Engine(rig.model_path, rig.providers, rig.threads, len(rig.classes)))
    rig_file = rh.write_rig(folder, "empty.onnx")
    domain = nc.random_domain()
    log = folder / "managed.log"
    process = nc.start([*nc.SEGMENTER_MANAGED, "--ros-args", "--params-file", str(rig_file)], log, domain)
    tester = Tester(domain)
    try:
        yield tester, process, pipeline, log
    finally:
        tester.close()
        stop(process)


def answered(tester, frames: int = 5) -> int:
    """Frames published at 5 Hz, then up to a second to answer: how many came back labelled."""
    stamps = [Stamps.take(200) for _ in range(frames)]
    images = {name: rh.image(3) for name in rh.CAMERAS}
    for stamp in stamps:
        tester.publish_frame(stamp, rh.points(3), images)
        tester.spin_until(lambda: False, 0.2)
    tester.spin_until(lambda: all(stamp in tester.labels for stamp in stamps), 1.0)
    return sum(stamp in tester.labels for stamp in stamps)


def test_a_failed_configure_says_why_and_leaves_the_node_unconfigured(managed):
    tester, process, _, log = managed
    assert nc.lifecycle_state(tester) == "unconfigured"
    assert tester.spin_until(lambda: tester.diagnostics.get("lifecycle/state") == "unconfigured", 10)
    assert tester.clouds.get_subscription_count() == 0  # nothing subscribed before activate
    assert not nc.change_state(tester, "configure")
    assert nc.lifecycle_state(tester) == "unconfigured"
    assert nc.wait_for_log(log, "configure failed: ", 5)
    (line,) = [line for line in log.read_text().splitlines() if "configure failed: " in line]
    assert "empty.onnx: not a loadable ONNX model" in line
    assert tester.spin_until(lambda: tester.levels and tester.levels[-1][0] == 2, 5)  # ERROR on /diagnostics
    assert "empty.onnx" in tester.levels[-1][1] and process.poll() is None


def test_transitions_publish_labels_only_while_active_and_keep_the_model_over_a_deactivate(managed):
    tester, process, pipeline, log = managed
    # Unconfigured, the rig's values may still change: the next configure reads them.
    assert nc.set_parameter(tester, "model.path", "small.onnx") == (True, "")
    assert nc.change_state(tester, "configure") and nc.lifecycle_state(tester) == "inactive"
    assert tester.spin_until(lambda: tester.diagnostics.get("lifecycle/state") == "inactive", 5)
    assert answered(tester, 3) == 0 and tester.clouds.get_subscription_count() == 0

    assert nc.change_state(tester, "activate") and nc.lifecycle_state(tester) == "active"
    assert warm_up(tester, pipeline), log.read_text()
    assert answered(tester) >= 3  # best effort on a loaded machine may lose one or two
    assert tester.spin_until(lambda: tester.diagnostics.get("lifecycle/state") == "active", 5)

    assert nc.change_state(tester, "deactivate") and nc.lifecycle_state(tester) == "inactive"
    assert answered(tester) == 0
    assert nc.change_state(tester, "activate")
    assert warm_up(tester, pipeline, timeout=10)  # no new configure: the model stayed loaded
    assert log.read_text().count("segmenting /points") == 1

    assert nc.change_state(tester, "deactivate") and nc.change_state(tester, "cleanup")
    assert nc.lifecycle_state(tester) == "unconfigured"
    assert tester.spin_until(lambda: tester.diagnostics.get("lifecycle/state") == "unconfigured", 5)
    # Configured again from scratch (the model loaded anew), then shut down while active.
    assert nc.change_state(tester, "configure") and nc.change_state(tester, "activate")
    assert warm_up(tester, pipeline), log.read_text()
    assert log.read_text().count("segmenting /points") == 2
    assert nc.change_state(tester, "shutdown") and nc.lifecycle_state(tester) == "finalized"
    assert answered(tester, 3) == 0
    assert process.poll() is None  # a managed node ends when its process is told to, not at shutdown
    process.terminate()
    assert process.wait(20) == 0
    assert "Traceback" not in log.read_text()
