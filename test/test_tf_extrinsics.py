"""Extrinsics and ego poses from TF (issue 32, items 1 and 2), without DDS: the rig's `extrinsics: tf` keys,
each camera's T_cam_lidar composed through the tree at the cloud's stamp, a missing transform naming its
pair, the file-vs-TF warning, and ego poses from /tf feeding the compensation exactly as Odometry's do."""

from __future__ import annotations

import numpy as np
import pytest

from epmf_ros.base.errors import InputError
from epmf_ros.core.ego_motion import compensated
from epmf_ros.core.rig import rig_from_parameters
from epmf_ros.core.sync import ApproximateSync
from epmf_ros.core.tf_extrinsics import ego_poses, look_up, rig_with, yaml_tf_warning
from epmf_ros.core.tf_tree import TFTree, invert

from .test_tf_tree import T_BASE_LIDAR, T_BASE_MOUNT, T_MOUNT_OPTICAL, rot, vehicle_tree

MS = 1_000_000
FRONT = invert(T_BASE_MOUNT @ T_MOUNT_OPTICAL) @ T_BASE_LIDAR  # camera_optical <- lidar, by hand


def params(**overrides) -> dict:
    values = {"cameras": ["front", "left"], "extrinsics": "tf"}
    for name in ("front", "left"):
        values[f"camera.{name}.image_topic"] = f"/{name}/image"
        values[f"camera.{name}.info_topic"] = f"/{name}/camera_info"
    values.update(overrides)
    return values


def test_a_tf_rig_needs_no_t_cam_lidar_and_a_camera_may_keep_the_files():
    rig = rig_from_parameters(params(**{"camera.left.extrinsics": "yaml",
                                        "camera.left.T_cam_lidar": np.eye(4).ravel().tolist(),
                                        "camera.front.frame_id": "camera_optical"}))
    front, left = rig.cameras
    assert (front.from_tf, front.T_cam_lidar, front.frame_id) == (True, None, "camera_optical")
    assert not left.from_tf and np.array_equal(left.T_cam_lidar, np.eye(4))
    assert rig.uses_tf and not rig.lidar_frame_given
    with pytest.raises(InputError, match="camera front: no extrinsics"):
        rig_from_parameters(params(extrinsics="yaml"))
    with pytest.raises(InputError, match="extrinsics: expected one of yaml, tf"):
        rig_from_parameters(params(extrinsics="urdf"))
    eye = np.eye(4).ravel().tolist()
    both_yaml = {"camera.front.extrinsics": "yaml", "camera.left.extrinsics": "yaml",
                 "camera.front.T_cam_lidar": eye, "camera.left.T_cam_lidar": eye}
    assert not rig_from_parameters(params(**both_yaml)).uses_tf


def test_a_tf_rig_written_out_reads_back_the_same(tmp_path):
    from epmf_ros.core.rig import load_rig, rig_document

    rig = rig_from_parameters(params(**{"camera.left.extrinsics": "yaml", "camera.front.frame_id": "optical",
                                        "camera.left.T_cam_lidar": np.eye(4).ravel().tolist(),
                                        "ego_motion.source": "tf", "ego_motion.base_frame": "lidar"}))
    (tmp_path / "rig.yaml").write_text(rig_document(rig))
    back = load_rig(tmp_path / "rig.yaml")
    assert [(c.extrinsics, c.frame_id) for c in back.cameras] == [("tf", "optical"), ("yaml", "")]
    assert back.camera("front").T_cam_lidar is None
    assert (back.ego_source, back.ego_fixed_frame, back.ego_base_frame) == ("tf", "odom", "lidar")


def test_each_camera_is_looked_up_through_the_chain_from_its_header_frame_and_the_clouds():
    tree = vehicle_tree()
    tree.set_static("base_link", "left_optical", rot("z", 90.0) @ T_MOUNT_OPTICAL)
    rig = rig_from_parameters(params())
    found = look_up(tree, rig, "lidar", {"front": "camera_optical", "left": "left_optical"}, 5 * MS)
    assert np.allclose(found["front"].T, FRONT, atol=1e-12)
    assert found["front"].pair == "camera_optical <- lidar"
    assert np.allclose(found["left"].T, invert(rot("z", 90.0) @ T_MOUNT_OPTICAL) @ T_BASE_LIDAR, atol=1e-12)
    framed, left_out = rig_with(rig, found)
    assert left_out == () and np.allclose(framed.camera("front").T_cam_lidar, FRONT)
    # lidar.frame_id, when the file gives it, is asked for instead of the cloud's frame
    named = rig_from_parameters(params(**{"lidar.frame_id": "lidar"}))
    assert np.allclose(look_up(tree, named, "velodyne", {"front": "camera_optical"}, 0)["front"].T, FRONT)


def test_with_poses_from_tf_the_lidars_mounting_comes_from_tf_unless_the_file_gives_it():
    from epmf_ros.core.tf_extrinsics import MOUNTING

    tree = vehicle_tree()
    rig = rig_from_parameters(params(**{"ego_motion.source": "tf"}))
    found = look_up(tree, rig, "lidar", {"front": "camera_optical"}, 0)
    assert found[MOUNTING].pair == "base_link <- lidar" and np.allclose(found[MOUNTING].T, T_BASE_LIDAR)
    framed, _ = rig_with(rig, found)
    assert np.allclose(framed.T_ego_lidar, T_BASE_LIDAR)
    # not in the tree: that frame's rig has none, and the frame goes uncompensated
    missing = look_up(TFTree(), rig, "lidar", {}, 0)[MOUNTING]
    assert missing.T is None and "frame 'base_link' is not in the tree" in missing.reason
    assert rig_with(rig, {MOUNTING: missing})[0].T_ego_lidar is None
    given = rig_from_parameters(params(**{"ego_motion.source": "tf",
                                          "ego_motion.T_ego_lidar": np.eye(4).ravel().tolist()}))
    assert MOUNTING not in look_up(tree, given, "lidar", {}, 0)


def test_a_missing_transform_names_the_pair_and_leaves_that_camera_out():
    tree = vehicle_tree()
    rig = rig_from_parameters(params())
    found = look_up(tree, rig, "lidar", {"front": "camera_optical", "left": "left_optical"}, 0)
    assert found["left"].T is None and found["left"].pair == "left_optical <- lidar"
    assert "frame 'left_optical' is not in the tree" in found["left"].reason
    framed, left_out = rig_with(rig, found)
    assert left_out == ("left",) and framed.camera_names == ("front",)
    # no CameraInfo yet: no frame to ask for, and the key that would give one
    assert "set camera.left.frame_id" in look_up(tree, rig, "lidar", {}, 0)["left"].reason
    # the transform arrives: the next lookup has it
    tree.set_static("base_link", "left_optical", T_MOUNT_OPTICAL)
    again = look_up(tree, rig, "lidar", {"front": "camera_optical", "left": "left_optical"}, 0)
    assert again["left"].T is not None


def test_a_dynamic_edge_is_interpolated_at_the_clouds_stamp_and_not_extrapolated():
    tree = vehicle_tree()
    tree.add("base_link", "gimbal", 0, rot("z", 0.0, (1.0, 0.0, 1.0)))
    tree.add("base_link", "gimbal", 100 * MS, rot("z", 10.0, (1.0, 0.0, 1.0)))
    tree.set_static("gimbal", "left_optical", T_MOUNT_OPTICAL)
    rig = rig_from_parameters(params())
    frames = {"front": "camera_optical", "left": "left_optical"}
    half = look_up(tree, rig, "lidar", frames, 50 * MS)["left"].T
    by_hand = invert(rot("z", 5.0, (1.0, 0.0, 1.0)) @ T_MOUNT_OPTICAL) @ T_BASE_LIDAR
    assert np.allclose(half, by_hand, atol=1e-9)
    late = look_up(tree, rig, "lidar", frames, 900 * MS)["left"]
    assert late.T is None and "newest sample is 0.800 s" in late.reason


def test_the_files_extrinsic_against_tfs_warns_past_a_centimetre_or_a_tenth_of_a_degree():
    tree = vehicle_tree()
    near = FRONT.copy()
    near[0, 3] += 0.005
    rig = rig_from_parameters(params(**{"camera.front.T_cam_lidar": near.ravel().tolist()}))
    found = look_up(tree, rig, "lidar", {"front": "camera_optical"}, 0)["front"]
    assert yaml_tf_warning(rig, found) == ""
    far = rot("x", 0.2) @ FRONT
    rig = rig_from_parameters(params(**{"camera.front.T_cam_lidar": far.ravel().tolist()}))
    warning = yaml_tf_warning(rig, found)
    assert "camera front: the rig's T_cam_lidar and TF's camera_optical <- lidar differ by 0.0" in warning
    assert "0.20 deg" in warning and "TF's is used" in warning


def tf_and_odometry(stamps: list[int]) -> tuple[list, list]:
    """The same poses as /tf odom -> base_link and as Odometry messages, as `epmf convert nuscenes` writes
    them: the same numbers in both (rosbags' messages; the readers are duck-typed)."""
    from rosbags.typesys import Stores, get_typestore

    from epmf_ros.ros.msgs.odometry import make_odometry_tq
    from epmf_ros.ros.msgs.pointcloud import make_header
    from epmf_ros.ros.tf_messages import make_transform_stamped, tf_message

    store = get_typestore(Stores.ROS2_JAZZY)
    rng = np.random.default_rng(4)
    tf, odometry = [], []
    for stamp in stamps:
        t = rng.uniform(-50, 50, 3)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        tf.append(tf_message([make_transform_stamped("odom", "base_link", stamp, t, q, store)], store))
        odometry.append(make_odometry_tq(t, q, make_header(stamp, "odom", store), "base_link", store))
    return tf, odometry


def test_ego_poses_from_tf_are_the_odometry_poses_and_compensate_alike():
    from epmf_ros.ros.msgs.odometry import from_odometry
    from epmf_ros.ros.tf_messages import feed

    stamps = [0, 40 * MS, 80 * MS, 120 * MS]
    tf, odometry = tf_and_odometry(stamps)
    tree = TFTree()
    tree.set_static("base_link", "lidar", T_BASE_LIDAR)
    from_tf = []
    for msg in tf:
        moved = [(t.child, t.stamp_ns) for t in feed(tree, msg, static=False)]
        from_tf += ego_poses(tree, moved, "odom", "base_link")
    assert [stamp for stamp, _ in from_tf] == stamps
    for (_, pose), msg in zip(from_tf, odometry, strict=True):
        assert np.array_equal(pose, from_odometry(msg))  # bit for bit: the same matrix
    # through the synchroniser, as the node feeds both routes: the same poses at every sensor's stamp
    results = []
    for poses in (from_tf, [(s, from_odometry(m)) for s, m in zip(stamps, odometry, strict=True)]):
        sync = ApproximateSync(["front"], slop=0.05, camera_timeout=0.5, ego_motion=True)
        for stamp, pose in poses:
            sync.add_pose(stamp, pose)
        sync.add_image("front", 62 * MS, "image")
        (matched,) = sync.add_cloud(50 * MS, "cloud") + sync.flush()
        results.append(compensated(FRONT, T_BASE_LIDAR, matched.lidar_pose, matched.camera_poses["front"]))
    assert np.array_equal(results[0], results[1])
    assert not np.allclose(results[0], FRONT)  # the poses did move the transform


def test_ego_poses_follow_a_chain_of_dynamic_edges_and_skip_unrelated_ones():
    tree = TFTree()
    tree.add("map", "odom", 0, rot("z", 0.0))
    tree.add("odom", "base_link", 0, rot("z", 3.0, (2.0, 0.0, 0.0)))
    tree.add("odom", "trailer", 0, rot("z", 1.0))
    assert ego_poses(tree, [("trailer", 0)], "map", "base_link") == []
    ((stamp, pose),) = ego_poses(tree, [("base_link", 0), ("odom", 0)], "map", "base_link")
    assert stamp == 0 and np.allclose(pose, rot("z", 3.0, (2.0, 0.0, 0.0)))
