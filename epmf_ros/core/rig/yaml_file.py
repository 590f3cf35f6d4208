"""The rig file: ROS 2 params-file YAML read into a Rig (`load_rig`) and a Rig written back (`rig_document`).

Nested maps in the file are the dotted parameter names ROS 2 uses (`camera.front.image_topic`): `flatten`
turns one into the other, and `parse.rig_from_parameters` reads the flat values.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.input_files import existing_file
from epmf_ros.core.model_info import FeatureFrame
from epmf_ros.core.rig.model import Rig
from epmf_ros.core.rig.parse import rig_from_parameters
from epmf_ros.core.rig_params import NODE_NAME


def load_rig(path: str | Path, require_model: bool = False) -> Rig:
    """Read and validate a rig YAML; every problem raises InputError naming the file and the key."""
    import yaml  # here, not at the top: the torch bench (tools/bench_gpu) imports core where PyYAML is absent

    path = existing_file(path, "rig file")
    try:
        document = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise InputError(f"{path}: not valid YAML ({str(error).splitlines()[0]})") from None
    if not isinstance(document, dict) or len(document) != 1:
        raise InputError(f"{path}: expected one node section `{NODE_NAME}: ros__parameters: ...`")
    (node, section), = document.items()
    if not isinstance(section, dict) or "ros__parameters" not in section:
        raise InputError(f"{path}: section {node!r} has no ros__parameters")
    values = flatten(section["ros__parameters"] or {})
    return rig_from_parameters(values, base_dir=path.parent, source=str(path), require_model=require_model)


def flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    """Nested maps to ROS 2's dotted parameter names."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def _flat(matrix: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(matrix).reshape(-1)]


def _cameras(rig: Rig) -> dict[str, dict[str, Any]]:
    cameras = {}
    for camera in rig.cameras:
        entry: dict[str, Any] = {"image_topic": camera.image_topic, "info_topic": camera.info_topic,
                                 "compressed": camera.compressed, "rectified": camera.rectified,
                                 "time_offset": camera.time_offset, "T_cam_lidar": _flat(camera.T_cam_lidar)}
        if camera.intrinsics is not None:
            i = camera.intrinsics
            entry["intrinsics"] = {"width": i.width, "height": i.height, "K": _flat(i.K), "D": _flat(i.D),
                                   "distortion_model": i.distortion_model, "R": _flat(i.R), "P": _flat(i.P)}
        cameras[camera.name] = entry
    return cameras


def rig_document(rig: Rig, note: str = "") -> str:
    """A Rig as a YAML file load_rig reads back (what `epmf convert` writes beside a bag), comment first."""
    import yaml

    params: dict[str, Any] = {
        "lidar": {"topic": rig.lidar_topic, "frame_id": rig.lidar_frame,
                  "feature_frame": FeatureFrame(rig.feature_frame).value,
                  "normalization": {"mean": _flat(rig.lidar_mean), "std": _flat(rig.lidar_std)}},
        "projection": {"min_depth": rig.min_depth},
        "cameras": list(rig.camera_names),
        "camera": _cameras(rig),
        "classes": list(rig.classes),
        "crop": {"stride": rig.crop.stride, "size": list(rig.crop.size or (0, 0)),
                 "extend_above": rig.crop.extend_above},
        "sync": {"queue_size": rig.sync.queue_size, "slop": rig.sync.slop,
                 "camera_timeout": rig.sync.camera_timeout, "lidar_timeout": rig.sync.lidar_timeout},
    }
    if rig.model_path is not None:
        params["model"] = {"path": str(rig.model_path)}
    if rig.ego_topic:
        params["ego_motion"] = {"topic": rig.ego_topic, "T_ego_lidar": _flat(rig.T_ego_lidar)}
    comment = "".join(f"# {line}\n" for line in note.splitlines())
    document = {NODE_NAME: {"ros__parameters": params}}
    return comment + yaml.safe_dump(document, sort_keys=False, width=200, default_flow_style=None)
