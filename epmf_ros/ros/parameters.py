"""The rig's parameter table (epmf_ros.core.rig_params) as ROS 2 parameters: descriptors and declaration.

Each descriptor takes its type, range and description from the table entry, so `ros2 param describe
/segmenter sync.slop` shows what the parser checks. Every parameter is read-only: the node reads the rig
once, at start, and a later `ros2 param set` would change nothing it does.
"""

from __future__ import annotations

import array
import math
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.parameter import Parameter

from epmf_ros.core.rig_params import Kind, ParamSpec

PARAMETER_TYPES = {
    Kind.STRING: ParameterType.PARAMETER_STRING,
    Kind.BOOL: ParameterType.PARAMETER_BOOL,
    Kind.INTEGER: ParameterType.PARAMETER_INTEGER,
    Kind.DOUBLE: ParameterType.PARAMETER_DOUBLE,
    Kind.STRING_ARRAY: ParameterType.PARAMETER_STRING_ARRAY,
    Kind.INTEGER_ARRAY: ParameterType.PARAMETER_INTEGER_ARRAY,
    Kind.DOUBLE_ARRAY: ParameterType.PARAMETER_DOUBLE_ARRAY,
}
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1
# rclpy's own parameters, declared by every node: not the rig's.
ROS_OWN_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS descriptor of one table entry: type, description, range (numbers with a bound), read-only."""
    described = ParameterDescriptor(
        name=spec.name,
        type=PARAMETER_TYPES[spec.kind],
        description=spec.description,
        read_only=True,
    )
    if spec.minimum is None and spec.maximum is None:
        return described
    if spec.kind is Kind.DOUBLE:
        described.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if spec.minimum is None else float(spec.minimum),
            to_value=math.inf if spec.maximum is None else float(spec.maximum), step=0.0)]
    elif spec.kind is Kind.INTEGER:
        described.integer_range = [IntegerRange(
            from_value=INT64_MIN if spec.minimum is None else int(spec.minimum),
            to_value=INT64_MAX if spec.maximum is None else int(spec.maximum), step=0)]
    return described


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
    return {name: plain(node.get_parameter(name).value) for name in names if name not in ROS_OWN_PARAMETERS}


def declare(node: Any, specs: list[ParamSpec], given: dict[str, Any]) -> None:
    """Declare every table entry with its descriptor, valued as given (already validated) or by default.
    A given value was declared as it came (untyped by the table): that declaration is replaced."""
    for spec in specs:
        if node.has_parameter(spec.name):
            node.undeclare_parameter(spec.name)
        value = given.get(spec.name, spec.default)
        node.declare_parameter(spec.name, typed(spec, value), descriptor(spec), ignore_override=True)
