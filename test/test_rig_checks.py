"""The rig's checks that several callers share: one rigid-transform check for every extrinsic and mounting,
one test of rclpy's own parameter names, and the live parameters taken from the table."""

from dataclasses import replace

import numpy as np
import pytest
import yaml

from epmf_ros.base.errors import InputError
from epmf_ros.core import rig_params
from epmf_ros.core.rig import check_rigid, flatten, is_ros_own, load_rig, rig_from_parameters
from epmf_ros.core.rig.live import with_live_values
from epmf_ros.core.rig_params import Kind

from .conftest import CONFIG

MIRROR = np.diag([1.0, 1.0, -1.0, 1.0])  # z flipped: determinant -1, R^T R = I
SHEAR = np.array([[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)
LAST_ROW = np.vstack([np.eye(4)[:3], [0.0, 0.0, 1.0, 1.0]])


def rig_values(name: str) -> dict:
    document = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())
    return flatten(document["segmenter"]["ros__parameters"])


def transform_keys() -> list[str]:
    camera = rig_values("synthetic")["cameras"][0]
    return [f"camera.{camera}.T_cam_lidar", "ego_motion.T_ego_lidar"]


@pytest.mark.parametrize("key", transform_keys())
@pytest.mark.parametrize(
    ("T", "message"),
    [
        (MIRROR, "is a reflection (determinant -1.0), not a rotation"),
        (SHEAR, "rotation is not orthonormal (|R^T R - I| = 3)"),
        (LAST_ROW, "last row must be [0, 0, 0, 1]"),
    ],
)
def test_every_extrinsic_and_mounting_has_the_same_rigid_check_and_message(key, T, message):
    with pytest.raises(InputError) as error:
        rig_from_parameters({**rig_values("synthetic"), key: T.reshape(-1).tolist()}, source="rig.yaml")
    assert str(error.value) == f"rig.yaml: {key}: {message}"


def test_the_rigid_check_is_public_for_every_caller():
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # a quarter turn about z
    T[:3, 3] = [0.2, -0.1, 1.5]
    assert check_rigid(T, "tf lidar->camera") is T
    reflection = r"^tf lidar->camera: is a reflection \(determinant -1.0\), not a rotation$"
    with pytest.raises(InputError, match=reflection):
        check_rigid(MIRROR, "tf lidar->camera")
    with pytest.raises(InputError, match=r"^tf: expected a 4x4 matrix, got shape \(3, 3\)$"):
        check_rigid(np.eye(3), "tf")
    with pytest.raises(InputError, match=r"^tf: every value must be finite$"):
        check_rigid(np.full((4, 4), np.nan), "tf")


def test_rclpy_own_parameters_are_an_exact_set_and_the_qos_overrides_prefix():
    assert is_ros_own("use_sim_time") and is_ros_own("start_type_description_service")
    assert is_ros_own("qos_overrides./sim/lidar/points.subscription.depth")
    assert is_ros_own("qos_overrides./segmenter/labels.publisher.durability")
    assert not any(is_ros_own(name) for name in ["qos_overrides", "use_sim_time.x", "sync.slop"])


@pytest.mark.parametrize("name", ["synthetic", "kitti"])
def test_rclpy_qos_overrides_are_not_the_rigs_unknown_keys(name):
    values = rig_values(name)
    topic = values["lidar.topic"]
    plain = rig_from_parameters(values)
    rig = rig_from_parameters({**values, f"qos_overrides.{topic}.subscription.depth": 5,
                               "qos_overrides./segmenter/labels.publisher.reliability": "reliable"})
    assert rig.lidar_topic == plain.lidar_topic == topic
    with pytest.raises(InputError, match="qos_override./x.depth: unknown key"):  # a typo is still refused
        rig_from_parameters({**values, "qos_override./x.depth": 5})


def test_a_rig_file_with_rclpy_qos_overrides_loads(tmp_path):
    document = yaml.safe_load((CONFIG / "kitti.yaml").read_text())
    params = document["segmenter"]["ros__parameters"]
    params["qos_overrides"] = {params["lidar"]["topic"]: {"subscription": {"depth": 5}}}
    (tmp_path / "kitti.yaml").write_text(yaml.safe_dump(document))
    assert load_rig(tmp_path / "kitti.yaml").lidar_topic == "/kitti/velo/pointcloud"


def test_the_node_skips_rclpy_qos_overrides_among_the_given_values():
    pytest.importorskip("rclpy")
    from epmf_ros.ros.parameters import given_parameters

    class Listing:
        names = ["sync.slop", "use_sim_time", "qos_overrides./points.subscription.depth"]

    class Node:
        def list_parameters(self, prefixes, depth):
            return Listing()

        def get_parameter(self, name):
            return type("Parameter", (), {"value": 0.1})()

    assert given_parameters(Node()) == {"sync.slop": 0.1}


def live_keys(cameras) -> list[rig_params.ParamSpec]:
    return [spec for spec in rig_params.parameter_specs(cameras) if spec.live]


def another_value(spec: rig_params.ParamSpec):
    """A value of `spec` within its bounds that is not its default."""
    if spec.kind is Kind.BOOL:
        return not spec.default
    step = 1 if spec.kind is Kind.INTEGER else 0.125
    value = spec.default + step
    return value if spec.maximum is None or value <= spec.maximum else spec.default - step


def rig_fields(rig) -> dict:
    """Every field of a Rig, its cameras' and its sync settings' too, arrays as lists (comparable)."""
    def plain(value):
        if isinstance(value, np.ndarray):
            return value.tolist()
        if hasattr(value, "__dataclass_fields__"):
            return {name: plain(getattr(value, name)) for name in value.__dataclass_fields__}
        if isinstance(value, tuple):
            return [plain(item) for item in value]
        return value

    return plain(rig)


def test_the_live_keys_are_the_tables():
    assert {spec.name for spec in live_keys(["front"])} == {
        "sync.slop", "sync.camera_timeout", "sync.lidar_timeout", "output.overlay", "output.max_pending",
        "diagnostics.period", "camera.front.time_offset", "output.lazy", "diagnostics.processing_warn_ms",
        "diagnostics.processing_error_ms"}


@pytest.mark.parametrize("spec", live_keys(rig_values("nuscenes")["cameras"]), ids=lambda spec: spec.name)
def test_every_live_key_of_the_table_is_applied_as_the_parser_reads_it(spec):
    values = rig_values("nuscenes")
    value = another_value(spec)
    live = with_live_values(rig_from_parameters(values), {spec.name: value})
    parsed = rig_from_parameters({**values, spec.name: value})
    assert rig_fields(live) == rig_fields(parsed)
    assert rig_fields(live) != rig_fields(rig_from_parameters(values))


def test_a_table_entry_made_live_is_applied_with_no_other_change(monkeypatch):
    made_live = tuple(replace(spec, live=True, attribute="sync.queue_size")
                      if spec.name == "sync.queue_size" else spec for spec in rig_params.RIG_PARAMETERS)
    monkeypatch.setattr(rig_params, "RIG_PARAMETERS", made_live)
    rig = rig_from_parameters(rig_values("synthetic"))
    assert with_live_values(rig, {"sync.queue_size": 3}).sync.queue_size == 3
    with pytest.raises(ValueError, match="sync.queue_size: a live parameter names the Rig attribute it sets"):
        replace(made_live[0], name="sync.queue_size", live=True, attribute="")  # fails at import, not at a set
