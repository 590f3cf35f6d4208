"""A CameraInfo is held to the rig before anything is sized from it (ros/frames.camera_intrinsics)."""

import numpy as np
import pytest

from epmf_ros.base.errors import InputError
from epmf_ros.core.geometry import Intrinsics
from epmf_ros.ros.frames import camera_intrinsics
from epmf_ros.ros.msgs.camera_info import make_camera_info
from epmf_ros.ros.msgs.pointcloud import make_header

from . import ros_helpers as rh

pytest.importorskip("sensor_msgs")


def info(width: int, height: int):
    return make_camera_info(Intrinsics.from_k(np.array(rh.K), width, height), make_header(0, "front"))


def test_without_rig_intrinsics_the_size_limit_applies(tmp_path):
    rig = rh.test_rig(tmp_path, **{"input.max_image_pixels": 320 * 96})
    assert camera_intrinsics(info(320, 96), rig.camera("front"), rig).width == 320
    with pytest.raises(InputError, match="camera front: CameraInfo: image size 321 x 96 exceeds the limit of 30720"):
        camera_intrinsics(info(321, 96), rig.camera("front"), rig)


def test_with_rig_intrinsics_the_size_must_be_the_rigs(tmp_path):
    rig = rh.test_rig(tmp_path, **{"camera.front.intrinsics.width": 320, "camera.front.intrinsics.height": 96,
                                   "camera.front.intrinsics.K": sum(rh.K, [])})
    assert camera_intrinsics(info(320, 96), rig.camera("front"), rig).height == 96
    with pytest.raises(InputError, match="says 640 x 192, the rig's intrinsics 320 x 96"):
        camera_intrinsics(info(640, 192), rig.camera("front"), rig)
