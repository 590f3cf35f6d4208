"""A synchronised set of ROS messages -> a Frame: the one place the node and the bag reader turn messages into
the pipeline's plain arrays, so both see every frame the same way."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from epmf_ros.base.errors import InputError
from epmf_ros.core.deskew import deskewed_points
from epmf_ros.core.ego_motion import compensated
from epmf_ros.core.frame import Frame
from epmf_ros.core.geometry import Intrinsics
from epmf_ros.core.rig import Camera, Rig
from epmf_ros.core.sync import ApproximateSync, MatchedSet
from epmf_ros.ros.decode import decoded
from epmf_ros.ros.msgs.camera_info import from_camera_info
from epmf_ros.ros.msgs.pointcloud import Cloud, from_pointcloud2


def make_sync(rig: Rig, ego_motion: bool | None = None) -> ApproximateSync:
    """The synchroniser the rig's sync settings and camera time offsets describe; it takes vehicle poses when
    the rig names an ego_motion.topic or takes its poses from TF (or as `ego_motion` says: a bag without
    that topic)."""
    return ApproximateSync(
        rig.camera_names,
        queue_size=rig.sync.queue_size,
        slop=rig.sync.slop,
        camera_timeout=rig.sync.camera_timeout,
        time_offsets={camera.name: camera.time_offset for camera in rig.cameras},
        ego_motion=rig.ego_motion if ego_motion is None else ego_motion,
        sweep=rig.sweep.window if rig.sweep.field else (0.0, 0.0),
    )


@dataclass(frozen=True)
class AssembledFrame:
    frame: Frame
    cloud: Cloud  # the decoded input (width, height, is_dense, extra fields)
    missing: tuple[str, ...]  # cameras fused with a blank image, or left out for want of calibration


def camera_intrinsics(info: object, camera: Camera, rig: Rig) -> Intrinsics:
    """A camera's CameraInfo, validated and held to the rig before anything is sized from it: to the rig's
    image size where the rig gives intrinsics, else to `input.max_image_pixels`."""
    where = f"camera {camera.name}: CameraInfo"
    intrinsics = from_camera_info(info, where, rig.max_image_pixels)
    expected = camera.intrinsics
    if expected is not None and (intrinsics.width, intrinsics.height) != (expected.width, expected.height):
        raise InputError(f"{where} says {intrinsics.width} x {intrinsics.height}, the rig {rig.source} gives "
                         f"intrinsics for {expected.width} x {expected.height} (camera.{camera.name}.intrinsics)")
    return intrinsics


def assemble(matched: MatchedSet, rig: Rig, extras: Sequence[str] = ()) -> AssembledFrame:
    """Decode the cloud and each matched image; a camera without an image gets a blank one (image None).
    A camera with neither CameraInfo nor rig intrinsics is left out (its points stay unlabelled)."""
    time_field = rig.sweep.field if rig.sweep.field in (f.name for f in matched.cloud.fields) else ""
    cloud = from_pointcloud2(matched.cloud, tuple(extras) + ((time_field,) if time_field else ()))
    if len(cloud.points) == 0:
        raise InputError("PointCloud2 is empty")
    # each point carried from its own time to the stamp; the views below then carry the stamp to each camera
    # (T_ego_lidar None: the LiDAR's mounting is to come from TF and was not there at this frame)
    mounted = rig.T_ego_lidar is not None
    deskewed = deskewed_points(cloud.points, cloud.extras.get(time_field), rig.sweep, matched.stamp_ns,
                               matched.sweep_poses if mounted else None, rig.T_ego_lidar)
    views, missing = {}, list(matched.missing)
    for camera in rig.cameras:
        info = matched.infos.get(camera.name)
        intrinsics = camera_intrinsics(info, camera, rig) if info is not None else None
        if intrinsics is None and camera.intrinsics is None:
            if camera.name not in missing:
                missing.append(camera.name)
            continue
        match = matched.matches.get(camera.name)
        image = None
        if match is not None:
            try:
                image = decoded(match.image, camera.compressed)  # decoded ahead where the node has a pool
            except InputError as error:
                raise InputError(f"camera {camera.name}: {error}") from None
        if image is not None and intrinsics is None and image.shape[:2] != (camera.intrinsics.height,
                                                                           camera.intrinsics.width):
            raise InputError(f"camera {camera.name}: image is {image.shape[1]} x {image.shape[0]}, but no CameraInfo "
                             f"came with it and the rig {rig.source} gives intrinsics for {camera.intrinsics.width} "
                             f"x {camera.intrinsics.height} (camera.{camera.name}.intrinsics)")
        view = camera.view(image, intrinsics, match.stamp_ns if match else 0)
        pose = matched.camera_poses.get(camera.name)
        if pose is not None and matched.lidar_pose is not None and mounted:
            # the Frame carries the transform at this camera's stamp, so fusion needs no notion of time
            view = replace(view, T_cam_lidar=compensated(camera.T_cam_lidar, rig.T_ego_lidar,
                                                         matched.lidar_pose, pose))
        views[camera.name] = view
    if deskewed is None:
        frame = Frame(points=cloud.points, views=views, stamp_ns=matched.stamp_ns)
    else:
        frame = Frame(points=deskewed, views=views, stamp_ns=matched.stamp_ns, measured=cloud.points)
    return AssembledFrame(frame, cloud, tuple(missing))

