"""The rig's parameter table (epmf_ros.core.rig_params) as ROS 2 parameters: descriptors and declaration.

Each descriptor takes its type, range and description from the table entry, so `ros2 param describe
/segmenter sync.slop` shows what the parser checks (the range also structured, for rqt_reconfigure and
Foxglove: rclpy then refuses an out-of-range set with its own words). The entries marked `live` may be set
on a running node; `refusal` checks a set against the table (`check_set` is the node's one on-set
callback), so a read-only parameter comes back with the reason rather than rclpy's generic words, and a
set to the value a parameter has succeeds silently (`unchanged`: `ros2 param load` of the node's own dump);
`node_rig` reads the values a node was started with as its Rig, and says so when the params file has no
section keyed for the node's name (`-r __ns:=/car1` with a file keyed `segmenter:`). Unset optional entries
(`rotation` when `T_cam_lidar` is given) are not declared: a declared, unset parameter makes rclpy answer
`get_parameters` with no values at all, and `ros2 param dump` would print an empty rig.
"""

from __future__ import annotations

import array
import re
from pathlib import Path
from typing import Any

import yaml
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.parameter import Parameter

from epmf_ros.base.errors import InputError
from epmf_ros.core.rig import NODE_NAME, Rig, check_model_file, parameter_specs, rig_from_parameters
from epmf_ros.core.rig_params import Kind, ParamSpec, ParamValues, is_ros_own

PARAMETER_TYPES = {
    Kind.STRING: ParameterType.PARAMETER_STRING,
    Kind.BOOL: ParameterType.PARAMETER_BOOL,
    Kind.INTEGER: ParameterType.PARAMETER_INTEGER,
    Kind.DOUBLE: ParameterType.PARAMETER_DOUBLE,
    Kind.STRING_ARRAY: ParameterType.PARAMETER_STRING_ARRAY,
    Kind.INTEGER_ARRAY: ParameterType.PARAMETER_INTEGER_ARRAY,
    Kind.DOUBLE_ARRAY: ParameterType.PARAMETER_DOUBLE_ARRAY,
}
INT64 = (-(2**63), 2**63 - 1)  # an integer range's open ends
LIVE = "live: may be set on the running node, applied from the next frame"
READ_ONLY = "read-only: read at start (managed: at configure); restart with the new rig file to change it"


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS descriptor of one table entry: type, description, its range structured (a number's) and as
    constraints in words, and whether it may be set live (`ros2 param describe` shows them).

    `read_only` is not given to rclpy to enforce: rclpy checks it before the on-set callback, with words
    that do not say what to do; `refusal` checks the table entry and says it ("... restart it with the new
    rig file")."""
    return ParameterDescriptor(
        name=spec.name,
        type=PARAMETER_TYPES[spec.kind],
        description=spec.description,
        additional_constraints="; ".join(filter(None, [value_range(spec), LIVE if spec.live else READ_ONLY])),
        **structured_range(spec),
    )


def structured_range(spec: ParamSpec) -> dict[str, list]:
    """A number's bounds as rclpy's `floating_point_range` / `integer_range` (an open end: inf, or int64's
    end; step 0: any value); none for an entry without bounds."""
    if spec.minimum is None and spec.maximum is None:
        return {}
    if spec.kind is Kind.DOUBLE:
        low = float("-inf") if spec.minimum is None else float(spec.minimum)
        high = float("inf") if spec.maximum is None else float(spec.maximum)
        return {"floating_point_range": [FloatingPointRange(from_value=low, to_value=high, step=0.0)]}
    if spec.kind is Kind.INTEGER:
        low = INT64[0] if spec.minimum is None else int(spec.minimum)
        high = INT64[1] if spec.maximum is None else int(spec.maximum)
        return {"integer_range": [IntegerRange(from_value=low, to_value=high, step=0)]}
    return {}


def value_range(spec: ParamSpec) -> str:
    """A number's bounds as words: `0.0 <= value <= 1.0`, `value >= 1`; empty without bounds."""
    low = "" if spec.minimum is None else f"{spec.minimum} <= "
    high = "" if spec.maximum is None else f" <= {spec.maximum}"
    return f"{low}value{high}" if low or high else ""


def plain(value: Any) -> Any:
    """A parameter value as the rig parser takes it: rclpy's arrays as lists."""
    return list(value) if isinstance(value, (array.array, tuple)) else value


def typed(spec: ParamSpec, value: Any) -> Any:
    """A value the parser accepted, in the spec's ROS type (YAML's `1` for a double is 1.0); the type itself
    for an unset optional parameter (declared, not set)."""
    if value is None:
        return Parameter.Type(PARAMETER_TYPES[spec.kind])
    if spec.kind is Kind.DOUBLE:
        return float(value)
    if spec.kind is Kind.DOUBLE_ARRAY:
        return [float(v) for v in value]
    return value


def given_parameters(node: Any) -> dict[str, Any]:
    """The values the node was started with (params files, -p), for a node created with
    `automatically_declare_parameters_from_overrides=True`, which declares each of them as it is given."""
    names = node.list_parameters([], 0).names
    return {name: plain(node.get_parameter(name).value) for name in names if not is_ros_own(name)}


def declare(node: Any, specs: list[ParamSpec], given: dict[str, Any]) -> None:
    """Declare every table entry that has a value, with its descriptor, valued as given (already validated)
    or by default. A given value was declared as it came (untyped by the table): that declaration is
    replaced. An optional entry with neither stays undeclared (see the module's docstring)."""
    for spec in specs:
        if node.has_parameter(spec.name):
            node.undeclare_parameter(spec.name)
        value = given.get(spec.name, spec.default)
        if value is not None:
            node.declare_parameter(spec.name, typed(spec, value), descriptor(spec), ignore_override=True)


def refusal(specs: dict[str, ParamSpec], name: str, value: Any) -> str | None:
    """Why `name` may not be set to `value` on the running node (one line), or None when it may: the table's
    type and range for a live entry; a read-only one says to restart."""
    spec = specs.get(name)
    if spec is None:
        return None  # rclpy's own (use_sim_time, qos_overrides.*): rclpy checks those
    if not spec.live:
        return f"{name} is read-only on a running node: restart it with the new rig file"
    source = "set"
    try:
        ParamValues({}, source).checked(spec, plain(value))
    except InputError as error:
        return str(error).removeprefix(f"{source}: ")
    return None


def check_set(parameters: list[Parameter], rig: Rig | None) -> SetParametersResult:
    """The node's one on-set callback: each value against the table (type, range, live or read-only); an
    unconfigured node (`rig` None) takes any value of the rig's, read at configure."""
    specs = {spec.name: spec for spec in parameter_specs(rig.camera_names)} if rig else {}
    for parameter in parameters:
        if rig is None and not is_ros_own(parameter.name):
            return SetParametersResult(successful=True)  # unconfigured: values read at configure
        reason = refusal(specs, parameter.name, parameter.value)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
    return SetParametersResult(successful=True)


def unchanged(node: Any, parameter: Parameter) -> bool:
    """Whether a set would leave a declared parameter as it is (same type, same value): nothing to check,
    nothing to apply, read-only or not."""
    if not node.has_parameter(parameter.name):
        return False
    current = node.get_parameter(parameter.name)
    return current.type_ == parameter.type_ and plain(current.value) == plain(parameter.value)


def rig_changes(parameters: list[Parameter]) -> dict[str, Any]:
    """The rig's values of an accepted set, name -> value (rclpy's own, use_sim_time, left out)."""
    return {p.name: p.value for p in parameters if not is_ros_own(p.name)}


def node_rig(node: Any, params_file: Path | None, paths: tuple = ()) -> Rig:
    """Validate the values the node was started with as a Rig (a typo, an unlisted camera or a bad value
    is one InputError naming the file and the key), then declare that rig's parameters, typed by the
    table. model.path is declared resolved, so that a dump of the parameters starts the node anywhere.
    `paths` (startup.GivenPath): file names resolved where they were given, a missing model named there."""
    given = given_parameters(node)
    if params_file is not None and "cameras" not in given:
        check_section(params_file, node.get_fully_qualified_name())
    for given_path in paths:  # a value set since the start (`ros2 param set` while unconfigured) is its own
        if str(given.get(given_path.key)) == given_path.text and not Path(given_path.text).is_absolute():
            given[given_path.key] = str(given_path.path)
            if given_path.key == "model.path":
                check_model_file(given_path.path, given_path.source)
    base_dir = params_file.parent if params_file else None  # model.path is relative to the rig file
    source = str(params_file) if params_file else f"{NODE_NAME} parameters"
    rig = rig_from_parameters(given, base_dir=base_dir, source=source, require_model=True)
    declare(node, parameter_specs(rig.camera_names), {**given, "model.path": str(rig.model_path)})
    return rig


def section_matches(key: str, node_name: str) -> bool:
    """Whether a params file's section `key` applies to the node `node_name` (fully qualified), as rcl
    matches them: a relative key is taken from the root, `*` is one name, `**` any number of them."""
    tokens = key.strip("/").split("/")
    pattern = "".join("(/[^/]+)*" if token == "**" else "/[^/]+" if token == "*" else "/" + re.escape(token)
                      for token in tokens)
    return re.fullmatch(pattern, node_name) is not None


def check_section(path: Path, node_name: str) -> None:
    """InputError when no section of the params file applies to the node (its values would all be unset,
    and `cameras: missing` said nothing of why): the file's sections and how to key it."""
    try:
        document = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return  # rcl read it: the start-up checks have said what is wrong with it
    if not isinstance(document, dict):
        return
    keys = [str(key) for key in document]
    if not any(section_matches(key, node_name) for key in keys):
        sections = ", ".join(keys) or "none"
        raise InputError(f"{path}: no section for node {node_name} (the file's: {sections}): "
                         f"key it `/**:` (every node) or `{node_name}:`")
