"""A CameraInfo is held to the rig before anything is sized from it (ros/frames.camera_intrinsics)."""

import numpy as np
import pytest

from epmf_ros.base.errors import InputError
from epmf_ros.core.geometry import Intrinsics
from epmf_ros.core.sync import Match, MatchedSet
from epmf_ros.ros.frames import assemble, camera_intrinsics
from epmf_ros.ros.msgs.camera_info import make_camera_info
from epmf_ros.ros.msgs.image import make_image
from epmf_ros.ros.msgs.pointcloud import build_cloud, make_header, make_pointcloud2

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
    with pytest.raises(InputError, match=r"says 640 x 192, the rig .*rig\.yaml gives intrinsics for 320 x 96 "
                                         r"\(camera\.front\.intrinsics\)"):
        camera_intrinsics(info(640, 192), rig.camera("front"), rig)


def test_an_image_without_camera_info_is_held_to_the_rigs_intrinsics_and_the_rig_is_named(tmp_path):
    """No CameraInfo yet (it came after the first image): the image size is checked against the rig's intrinsics,
    and the message blames the rig, not a CameraInfo that never arrived."""
    rig = rh.test_rig(tmp_path, **{"camera.front.intrinsics.width": 320, "camera.front.intrinsics.height": 96,
                                   "camera.front.intrinsics.K": sum(rh.K, [])})
    xyzi = rh.points(0)
    columns = {name: xyzi[:, k] for k, name in enumerate(("x", "y", "z", "intensity"))}
    cloud = make_pointcloud2(build_cloud(columns), make_header(0, "lidar"))
    image = make_image(np.zeros((100, 330, 3), np.uint8), make_header(0, "front"))
    matched = MatchedSet(0, cloud, {"front": Match(0, image, None)}, {})
    with pytest.raises(InputError, match=r"image is 330 x 100, but no CameraInfo came with it and the rig "
                                         r".*rig\.yaml gives intrinsics for 320 x 96") as error:
        assemble(matched, rig)
    assert "CameraInfo says" not in str(error.value)
