"""The QoS of the node's endpoints, each overridable by rclpy's
`qos_overrides.<topic>.<publisher|subscription>.<policy>` parameters (QoSOverridingOptions), `<topic>`
being the resolved name (after the namespace and remaps).

Defaults: every subscription sensor data (best effort, volatile, keep last 5), as drivers publish; every
publisher reliable, volatile, keep last its depth. Overridable: history, depth, reliability and durability
(rclpy's `with_default_policies` leaves durability out; a transient-local output for late joiners needs it).
The node's parameters from a params file are declared as given (`automatically_declare_parameters_from_
overrides`); rclpy then finds an override already declared and takes its value, so the two do not clash.
"""

from __future__ import annotations

import copy

from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rclpy.qos_overriding_options import QoSOverridingOptions, QoSPolicyKind

OVERRIDABLE = (QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH, QoSPolicyKind.RELIABILITY,
               QoSPolicyKind.DURABILITY)


def overriding() -> QoSOverridingOptions:
    """The options every endpoint of the node is made with: its policies declared as read-only parameters,
    their values taken from the `qos_overrides.` ones given at start."""
    return QoSOverridingOptions(policy_kinds=OVERRIDABLE)


def input_qos() -> QoSProfile:
    """A fresh sensor-data profile (rclpy writes the overrides into the profile it is given)."""
    return copy.copy(qos_profile_sensor_data)


def output_qos(depth: int) -> QoSProfile:
    """Reliable, volatile, keep last `depth`: rclpy's default for a publisher made with a depth."""
    return QoSProfile(depth=depth)
