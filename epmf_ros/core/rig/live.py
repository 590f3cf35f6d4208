"""Live parameters: the rig with new values of the entries the table marks `live` (set on a running node).

Which keys are live, and which attribute each sets, is the table's (`ParamSpec.live`, `.attribute`): an
entry made live there is applied here with no other change.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, TypeVar

from epmf_ros.core import rig_params
from epmf_ros.core.rig.model import Rig
from epmf_ros.core.rig_params import Kind, ParamSpec

T = TypeVar("T")


def live_entries(camera_names: tuple[str, ...] | list[str]) -> dict[str, tuple[str | None, ParamSpec]]:
    """Every live key of a rig with these cameras -> (its camera's name, None for the rig's own entries;
    the entry)."""
    entries: dict[str, tuple[str | None, ParamSpec]] = {
        spec.name: (None, spec) for spec in rig_params.RIG_PARAMETERS if spec.live}
    for name in camera_names:
        entries.update({f"camera.{name}.{spec.name}": (name, spec)
                        for spec in rig_params.CAMERA_PARAMETERS if spec.live})
    return entries


def with_live_values(rig: Rig, values: dict[str, Any]) -> Rig:
    """The rig with new values of its live parameters, already checked against the table (the node's on-set
    check); a key that is not live raises KeyError (the caller refused it before)."""
    entries = live_entries(rig.camera_names)
    cameras = {camera.name: camera for camera in rig.cameras}
    for key, value in values.items():
        camera, spec = entries[key]
        value = float(value) if spec.kind is Kind.DOUBLE else value  # rclpy may hand an integer
        if camera is None:
            rig = _replaced(rig, spec.attribute, value)
        else:
            cameras[camera] = _replaced(cameras[camera], spec.attribute, value)
    return replace(rig, cameras=tuple(cameras.values()))


def _replaced(settings: T, attribute: str, value: Any) -> T:
    """`settings` (a frozen dataclass) with `attribute` set, dotted into nested settings (`sync.slop`)."""
    name, _, rest = attribute.partition(".")
    return replace(settings, **{name: _replaced(getattr(settings, name), rest, value) if rest else value})
