import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from epmf_ros.base.errors import InputError
from epmf_ros.core import rig_params
from epmf_ros.core.ego_motion import quaternion_to_matrix
from epmf_ros.core.rig import Camera, Rig, SyncSettings, flatten, load_rig, parameter_specs, rig_from_parameters
from epmf_ros.core.rig_params import Kind, default_of

from .conftest import CONFIG

MINIMAL = {
    "cameras": ["front"],
    "camera": {
        "front": {
            "image_topic": "/front/image",
            "info_topic": "/front/camera_info",
            "T_cam_lidar": [0, -1, 0, 0, 0, 0, -1, 0, 1, 0, 0, 0, 0, 0, 0, 1],
        }
    },
}


def write(tmp_path: Path, params: dict) -> Path:
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump({"segmenter": {"ros__parameters": params}}))
    return path


def edited(**changes) -> dict:
    params = yaml.safe_load(yaml.safe_dump(MINIMAL))
    for dotted, value in changes.items():
        node = params
        *parents, leaf = dotted.split("__")
        for key in parents:
            node = node.setdefault(key, {})
        if value is None:
            node.pop(leaf)
        else:
            node[leaf] = value
    return params


@pytest.mark.parametrize("name", ["kitti.yaml", "nuscenes.yaml"])
def test_shipped_rigs_load(name):
    rig = load_rig(CONFIG / name)
    assert rig.cameras
    for camera in rig.cameras:
        R = camera.T_cam_lidar[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-5)
        assert camera.intrinsics is not None


def test_every_shipped_rig_loads():
    for path in sorted(CONFIG.glob("*.yaml")):
        if path.name.startswith("train"):
            continue
        load_rig(path)


def test_minimal_rig_takes_defaults(tmp_path):
    rig = load_rig(write(tmp_path, MINIMAL))
    assert rig.camera_names == ("front",)
    assert rig.crop.stride == 32 and rig.crop.size is None
    assert rig.cameras[0].intrinsics is None
    assert len(rig.classes) == 20


def test_translation_and_quaternion_equal_matrix(tmp_path):
    q = np.array([0.5, -0.5, 0.5, 0.5])  # the usual LiDAR-to-camera axis swap
    params = edited(camera__front__T_cam_lidar=None)
    params["camera"]["front"]["translation"] = [0.1, -0.2, 0.3]
    params["camera"]["front"]["rotation"] = q.tolist()
    rig = load_rig(write(tmp_path, params))
    T = rig.cameras[0].T_cam_lidar
    assert np.allclose(T[:3, :3], quaternion_to_matrix(q))
    assert np.allclose(T[:3, 3], [0.1, -0.2, 0.3])
    assert np.allclose(T[:3, :3] @ [1, 0, 0], [0, 0, 1])  # LiDAR forward is camera depth


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (edited(camera__front__T_cam_lidar=[1, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]), "not orthonormal"),
        (edited(camera__front__T_cam_lidar=[1, 0, 0, 0, 1, 0, 0, 0, 1]), "expected 16 values"),
        (edited(camera__front__T_cam_lidar=None), "no extrinsics"),
        (edited(camera__front__colour="red"), "camera.front.colour: unknown key"),
        (edited(lidar__topics="/x"), "lidar.topics: unknown key"),
        (edited(cameras=["front", "back"]), "camera.back.image_topic: missing"),
        (edited(crop__size=[100, 640]), "crop.size"),
        (edited(camera__front__intrinsics={"width": 640, "height": 480, "K": [1, 0, 0, 0, 1, 0]}), "3x3 matrix"),
        (edited(sync__slop="fast"), "sync.slop: expected a number"),
    ],
)
def test_invalid_rig_fails_with_one_line_naming_the_key(tmp_path, params, message):
    with pytest.raises(InputError) as error:
        load_rig(write(tmp_path, params))
    text = str(error.value)
    assert message in text
    assert "\n" not in text
    assert "rig.yaml" in text


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="rig file not found"):
        load_rig(tmp_path / "absent.yaml")
    params = edited(model={"path": "absent.onnx"})
    with pytest.raises(InputError, match="model.path: file not found"):
        load_rig(write(tmp_path, params), require_model=True)


def test_not_a_params_file(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text("cameras: [front]\n")
    with pytest.raises(InputError, match="ros__parameters"):
        load_rig(path)


def test_parameter_specs_cover_every_key_of_the_shipped_rigs():
    from epmf_ros.core.rig import flatten

    for name in ("kitti.yaml", "nuscenes.yaml"):
        params = yaml.safe_load((CONFIG / name).read_text())["segmenter"]["ros__parameters"]
        specs = {spec.name: spec for spec in parameter_specs(params["cameras"])}
        assert set(flatten(params)) <= set(specs)
        assert all(spec.description for spec in specs.values())


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (edited(camera__front__image_topc="/x"), "camera.front.image_topc: unknown key (did you mean "
                                                 "camera.front.image_topic?)"),
        (edited(sync__slpo=0.1), "sync.slpo: unknown key (did you mean sync.slop?)"),
        (edited(lidar__normalisation={"mean": [0.0] * 5}),
         "did you mean lidar.normalization.mean?"),
        (edited(cameras=["frnt"]), "camera 'front' is not in `cameras` [frnt]: is 'frnt' a typo of it"),
        (edited(camera__rear__image_topic="/rear"), "camera 'rear' is not listed in `cameras` [front]"),
    ],
)
def test_a_typo_is_answered_with_the_closest_known_key(tmp_path, params, message):
    with pytest.raises(InputError) as error:
        load_rig(write(tmp_path, params))
    assert message in str(error.value) and "\n" not in str(error.value)


# -- one table: every parameter's default, type and range come from rig_params -------------------------------

def minimal_values() -> dict:
    """MINIMAL as flat parameters, with intrinsics (the other intrinsics.* keys are read only with them)."""
    intrinsics = {"width": 640, "height": 480, "K": [500.0, 0, 320, 0, 500, 240, 0, 0, 1]}
    return flatten(edited(camera__front__intrinsics=intrinsics))


WRONG_TYPE = {Kind.STRING: 3, Kind.BOOL: "yes", Kind.INTEGER: "x", Kind.DOUBLE: "x", Kind.STRING_ARRAY: "x",
              Kind.INTEGER_ARRAY: "x", Kind.DOUBLE_ARRAY: "x"}


@pytest.mark.parametrize("spec", parameter_specs(["front"]), ids=lambda spec: spec.name)
def test_the_parser_takes_each_parameters_type_and_bounds_from_the_table(spec):
    with pytest.raises(InputError, match=re.escape(f"{spec.name}: expected")):
        rig_from_parameters({**minimal_values(), spec.name: WRONG_TYPE[spec.kind]})
    if spec.minimum is not None:
        below = spec.minimum - 1
        with pytest.raises(InputError, match=re.escape(f"{spec.name}: {below!r} is below the minimum {spec.minimum}")):
            rig_from_parameters({**minimal_values(), spec.name: below})
        rig_from_parameters({**minimal_values(), spec.name: spec.minimum})  # the bound itself is in range
    if spec.maximum is not None:
        above = spec.maximum + 1
        with pytest.raises(InputError, match=re.escape(f"{spec.name}: {above!r} is above the maximum {spec.maximum}")):
            rig_from_parameters({**minimal_values(), spec.name: above})
        rig_from_parameters({**minimal_values(), spec.name: spec.maximum})


def same_fields(a, b) -> list[str]:
    """The dataclass fields on which a and b differ (arrays compared by value)."""
    def same(x, y) -> bool:
        return np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y

    return [name for name in type(a).__dataclass_fields__ if not same(getattr(a, name), getattr(b, name))]


def test_the_dataclass_defaults_are_the_parsers():
    parsed = rig_from_parameters(flatten(MINIMAL))
    assert same_fields(Rig(cameras=parsed.cameras, source=parsed.source), parsed) == []
    assert parsed.sync == SyncSettings() and parsed.lidar_topic == default_of("lidar.topic")
    camera = parsed.cameras[0]
    assert same_fields(Camera(camera.name, camera.image_topic, camera.info_topic, camera.T_cam_lidar), camera) == []


def test_a_changed_table_entry_changes_the_parser_and_the_ros_descriptor(monkeypatch):
    changed = tuple(replace(spec, default=0.07, minimum=0.02, maximum=0.5) if spec.name == "sync.slop" else
                    replace(spec, kind=Kind.INTEGER, default=7) if spec.name == "lidar.topic" else spec
                    for spec in rig_params.RIG_PARAMETERS)
    monkeypatch.setattr(rig_params, "RIG_PARAMETERS", changed)
    rig = rig_from_parameters(minimal_values())
    assert rig.sync.slop == 0.07 and rig.lidar_topic == 7  # defaults
    with pytest.raises(InputError, match=r"sync.slop: 0.01 is below the minimum 0.02"):
        rig_from_parameters({**minimal_values(), "sync.slop": 0.01})
    with pytest.raises(InputError, match=r"sync.slop: 0.6 is above the maximum 0.5"):
        rig_from_parameters({**minimal_values(), "sync.slop": 0.6})
    with pytest.raises(InputError, match=r"lidar.topic: expected an integer, got '/points'"):  # type
        rig_from_parameters({**minimal_values(), "lidar.topic": "/points"})

    pytest.importorskip("rcl_interfaces")
    from rcl_interfaces.msg import ParameterType

    from epmf_ros.ros.parameters import descriptor

    specs = {spec.name: spec for spec in rig_params.parameter_specs(["front"])}
    slop = descriptor(specs["sync.slop"])
    assert slop.type == ParameterType.PARAMETER_DOUBLE
    assert slop.additional_constraints.startswith("0.02 <= value <= 0.5; ")
    assert slop.description == specs["sync.slop"].description
    assert descriptor(specs["lidar.topic"]).type == ParameterType.PARAMETER_INTEGER
    stride = descriptor(specs["crop.stride"])
    assert stride.type == ParameterType.PARAMETER_INTEGER and stride.additional_constraints.startswith("1 <= value; ")
    assert descriptor(specs["camera.front.T_cam_lidar"]).type == ParameterType.PARAMETER_DOUBLE_ARRAY


def test_the_labels_topic_is_the_nodes_private_topic_resolved():
    assert rig_from_parameters(flatten(MINIMAL)).labels_topic == "/segmenter/labels"
    assert rig_from_parameters({**flatten(MINIMAL), "output.topic": "/out"}).labels_topic == "/out"


def test_live_values_change_only_the_live_fields_and_refusals_name_the_reason():
    from epmf_ros.core.rig import with_live_values

    rig = rig_from_parameters(minimal_values())
    live = with_live_values(rig, {"sync.slop": 0.1, "camera.front.time_offset": -0.02, "output.overlay": True,
                                  "output.max_pending": 3, "diagnostics.period": 0.25, "sync.lidar_timeout": 2.0})
    assert (live.sync.slop, live.sync.lidar_timeout, live.camera("front").time_offset) == (0.1, 2.0, -0.02)
    assert (live.overlay, live.max_pending, live.diagnostics_period) == (True, 3, 0.25)
    assert same_fields(rig, live) == ["cameras", "sync", "overlay", "max_pending", "diagnostics_period"]
    with pytest.raises(KeyError):
        with_live_values(rig, {"crop.stride": 16})

    pytest.importorskip("rcl_interfaces")
    from epmf_ros.ros.parameters import refusal

    specs = {spec.name: spec for spec in parameter_specs(["front"])}
    assert refusal(specs, "sync.slop", 2.0) == "sync.slop: 2.0 is above the maximum 1.0"
    assert refusal(specs, "sync.slop", 0.2) is None
    assert refusal(specs, "camera.front.time_offset", float("nan")).startswith("camera.front.time_offset: expected")
    assert refusal(specs, "crop.stride", 16) == \
        "crop.stride is read-only on a running node: restart it with the new rig file"
    assert refusal(specs, "use_sim_time", True) is None  # rclpy's own
