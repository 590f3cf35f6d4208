"""The sensor rig: one YAML per rig, in ROS 2 params-file form, parsed into a validated `Rig`.

Each key's type, default, range and description live once, in `core/rig_params.py`. Here, one room each:
`model.py` (the Camera, SyncSettings and Rig dataclasses, defaults from the table), `parse.py` (flat
parameter values into a Rig: `rig_from_parameters`, the only code that knows the keys' meaning),
`calibration.py` (extrinsics, intrinsics, the LiDAR's mounting, and `check_rigid`, the one rigid-transform
check), `yaml_file.py` (`load_rig` for the tools, `flatten`, `rig_document`), `live.py` (`with_live_values`,
the entries the table marks live). The node declares the parameters listed by `parameter_specs` and hands
their values to `rig_from_parameters`. The table's names are re-exported for the modules that import them
from here.
"""

from epmf_ros.core.rig.calibration import check_rigid
from epmf_ros.core.rig.live import with_live_values
from epmf_ros.core.rig.model import Camera, Rig, SyncSettings
from epmf_ros.core.rig.parse import check_model_file, rig_from_parameters
from epmf_ros.core.rig.yaml_file import flatten, load_rig, rig_document
from epmf_ros.core.rig_params import (
    CAMERA_PARAMETERS,
    KITTI_LIDAR_MEAN,
    KITTI_LIDAR_STD,
    MAX_IMAGE_PIXELS,
    NODE_NAME,
    RIG_PARAMETERS,
    ParamSpec,
    is_ros_own,
    parameter_specs,
)

__all__ = [
    "CAMERA_PARAMETERS", "KITTI_LIDAR_MEAN", "KITTI_LIDAR_STD", "MAX_IMAGE_PIXELS", "NODE_NAME",
    "RIG_PARAMETERS", "Camera", "ParamSpec", "Rig", "SyncSettings", "check_model_file", "check_rigid", "flatten",
    "is_ros_own",
    "load_rig", "parameter_specs", "rig_document", "rig_from_parameters", "with_live_values",
]
