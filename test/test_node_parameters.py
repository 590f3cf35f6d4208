"""The segmenter's parameters as `ros2 param` sees them: live sets checked by the table and in force from
the next frame, and a dump that is a params file starting the same node again."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from epmf_ros.ros.msgs.image import make_image
from epmf_ros.ros.msgs.pointcloud import from_pointcloud2, make_header

from . import node_clients as nc
from . import ros_helpers as rh
from .test_node import MS, SEGMENTER, Stamps, Tester, expected, export_small_model, stop, warm_up

rclpy = pytest.importorskip("rclpy")


@pytest.fixture(scope="module")
def node(tmp_path_factory):
    """(tester, process, pipeline, log, folder): the unmanaged node, its own domain."""
    if not SEGMENTER.exists():
        pytest.skip(f"{SEGMENTER} not installed")
    from epmf_ros.core.engine import Engine
    from epmf_ros.core.fusion import FusionPipeline
    from epmf_ros.core.rig import load_rig

    folder = tmp_path_factory.mktemp("params")
    model = export_small_model(folder / "small.onnx")
    rig_file = rh.write_rig(folder, model.name)
    rig = load_rig(rig_file)
    pipeline = FusionPipeline(rig, Engine(rig.model_path, rig.providers, rig.threads, len(rig.classes)))
    domain = nc.random_domain()
    log = folder / "segmenter.log"
    process = nc.start([str(SEGMENTER), "--ros-args", "--params-file", str(rig_file)], log, domain)
    tester = Tester(domain)
    try:
        if not tester.spin_until(tester.connected, 30) or not warm_up(tester, pipeline):
            pytest.fail(f"node did not come up; its log:\n{log.read_text()}")
        yield tester, process, pipeline, log, folder, domain
    finally:
        tester.close()
        stop(process)


def labels_with_left_late(tester, late_ms: int, tries: int = 3):
    """A frame whose left image is stamped `late_ms` after the sweep (a camera clock that lags): its labels."""
    points = rh.points(4)
    for _ in range(tries):
        stamp = Stamps.take(300)
        images = {"front": make_image(rh.image(4), make_header(stamp + 5 * MS, "front")),
                  "left": make_image(rh.image(4), make_header(stamp + late_ms * MS, "left"))}
        tester.publish_frame(stamp, points, images)
        if tester.spin_until(lambda stamp=stamp: stamp in tester.labels, 5):
            return from_pointcloud2(tester.labels[stamp][1], extras=("label",)).extras["label"]
    pytest.fail("no answer")


def test_a_refused_set_says_why_and_an_accepted_one_acts_on_the_next_frame(node):
    tester, process, pipeline, log, _, _ = node
    points = rh.points(4)
    whole = expected(pipeline, points, {name: rh.image(4) for name in rh.CAMERAS}).labels
    without_left = expected(pipeline, points, {"front": rh.image(4), "left": None}).labels
    assert not np.array_equal(whole, without_left)

    # rclpy checks the structured range (defect 9) before the node's callback, in its own words.
    assert nc.set_parameter(tester, "sync.slop", 2.0) == (
        False, "Parameter sync.slop out of range Min: 0.0, Max: 1.0, value: 2.0")
    assert nc.set_parameter(tester, "sync.queue_size", 5) == (
        False, "sync.queue_size is read-only on a running node: restart it with the new rig file")
    # The left camera's stamps lag 200 ms: outside the 30 ms slop, so its view is blank ...
    np.testing.assert_array_equal(labels_with_left_late(tester, 205), without_left)
    # ... until its time_offset says so; the very next frame is whole.
    assert nc.set_parameter(tester, "camera.left.time_offset", -0.2) == (True, "")
    np.testing.assert_array_equal(labels_with_left_late(tester, 205), whole)
    assert log.read_text().count("set camera.left.time_offset = -0.2: in force from the next frame") == 1
    # The overlays stop when switched off.
    assert nc.set_parameter(tester, "output.overlay", False) == (True, "")
    labels_with_left_late(tester, 205)
    tester.overlays.clear()
    labels_with_left_late(tester, 205)
    assert not tester.spin_until(lambda: tester.overlays, 1.0)
    assert nc.set_parameter(tester, "camera.left.time_offset", 0.0) == (True, "")
    assert nc.set_parameter(tester, "output.overlay", True) == (True, "")
    assert process.poll() is None


def test_rclpy_qos_overrides_in_the_params_file_do_not_stop_the_start(node, tmp_path):
    """rclpy's own `qos_overrides.<topic>.<endpoint>.<policy>` parameters (QoSOverridingOptions) were refused
    at start as unknown rig keys (issue 33, defect 10)."""
    folder = node[4]
    document = yaml.safe_load((folder / "rig.yaml").read_text())
    params = document["segmenter"]["ros__parameters"]
    params["model.path"] = str(folder / "small.onnx")
    params["qos_overrides"] = {"/points": {"subscription": {"depth": 5}},
                               "/segmenter/labels": {"publisher": {"reliability": "reliable"}}}
    rig_file = tmp_path / "rig.yaml"
    rig_file.write_text(yaml.safe_dump(document))
    log = tmp_path / "segmenter.log"
    process = nc.start([str(SEGMENTER), "--ros-args", "--params-file", str(rig_file)], log, nc.random_domain())
    try:
        assert nc.wait_for_log(log, "segmenting", 60, process), log.read_text()
    finally:
        stop(process)


def flat(tree: dict, prefix: str = "") -> dict:
    """A params file's nested names as the dotted names `ros2 param load` sets."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def test_loading_the_nodes_own_dump_sets_every_parameter_silently(node):
    """Defect 7: `ros2 param load /segmenter dump.yaml` printed `Set parameter X failed: ... read-only` for
    every read-only parameter, although each was set to the value it has."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    tester, process, _, _, _, _ = node
    values = flat(nc.dump_parameters(tester)["/segmenter"]["ros__parameters"])
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()
                                                for name, value in values.items()])
    results = nc.call(tester, SetParameters, "/segmenter/set_parameters", request).results
    failed = {name: r.reason for name, r in zip(values, results, strict=True) if not r.successful}
    assert not failed, failed
    # A read-only parameter set to another value is still refused, saying why.
    assert nc.set_parameter(tester, "sync.queue_size", 7)[0] is False
    assert process.poll() is None


def test_a_dump_starts_the_same_node_again(node, tmp_path):
    """`ros2 param dump /segmenter > dump.yaml`, restart with `--params-file dump.yaml`, dump again: equal.
    The dump lies in another folder than the rig: model.path is dumped resolved."""
    tester, process, pipeline, log, folder, domain = node
    first = nc.dump_parameters(tester)
    params = first["/segmenter"]["ros__parameters"]
    assert params["camera"]["left"]["T_cam_lidar"] == [float(v) for v in rh.T_LEFT]
    assert params["sync"]["slop"] == 0.03 and params["model"]["path"] == str(folder / "small.onnx")
    dump = tmp_path / "dump.yaml"
    dump.write_text(yaml.safe_dump(first, default_flow_style=False))
    stop(process)
    from epmf_ros.core.rig import load_rig, rig_document

    assert rig_document(load_rig(dump)) == rig_document(load_rig(folder / "rig.yaml", require_model=True))
    again = tmp_path / "again.log"
    restarted = nc.start([str(SEGMENTER), "--ros-args", "--params-file", str(dump)], again, domain)
    try:
        assert nc.wait_for_log(again, "segmenting", 60, restarted), again.read_text()
        assert nc.dump_parameters(tester) == first
    finally:
        stop(restarted)
