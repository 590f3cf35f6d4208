"""`epmf rig from-bag` (issue 32): a bag converted from the real KITTI and six-camera nuScenes frames gives
back the shipped rigs' calibration through its CameraInfo and TF tree alone, and `epmf segment` labels the
frame with the generated rig exactly as with the shipped one; what a bag lacks is said one line each."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from epmf_ros.core.rig import load_rig
from epmf_ros.tools.cli import main

from .conftest import CONFIG, REPO
from .dataset_fixtures import kitti_from_realdata, nuscenes_from_realdata

SHIPPED = REPO / "models" / "epmf_synthetic.onnx"
NUSCENES = "nuscenes_n015_1532402927"
# the shipped nuScenes rig's order (the authors'); a bag lists its cameras in the order they first fired
NUSCENES_ORDER = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT",
                  "CAM_FRONT_LEFT"]
# TF carries a rotation as a unit quaternion, so only the orthonormal part of a calibration crosses it.
# The published KITTI Tr_velo_to_cam and nuScenes' float32 T_cam_lidar are orthonormal to ~8e-8 (measured:
# |R^T R - I| = 8.2e-8 for KITTI 000008, 3.5e-8 to 5.7e-8 for the six nuScenes cameras), which moves an
# entry by at most 5e-8; what TF can carry is reproduced to 1e-9 (the nuScenes bag's own calibration).
ORTHONORMAL_PART = 1e-7


def from_bag(capsys, bag: Path, out: Path, *args: str) -> tuple[int, str]:
    rc = main(["rig", "from-bag", str(bag), "--out", str(out), "--no-progress", *args])
    return rc, capsys.readouterr().err


def segment(capsys, rig: Path, out: Path, *args: str) -> dict[str, np.ndarray]:
    assert main(["segment", "--rig", str(rig), "--model", str(SHIPPED), "--out", str(out), "--no-progress",
                 *args]) == 0, capsys.readouterr().err
    (saved,) = out.glob("*.npz")
    return dict(np.load(saved))


def assert_the_node_reads(rig: Path) -> None:
    """The params file passes the node's own start-up checks and rcl's parser (as `segmenter --ros-args
    --params-file RIG` reads it)."""
    import subprocess
    import sys

    from epmf_ros.ros.startup import check_params_files

    check_params_files(["--params-file", str(rig)])
    code = ("import rclpy, sys; rclpy.init(args=['x', '--ros-args', '--params-file', sys.argv[1]]); "
            "rclpy.shutdown()")
    result = subprocess.run([sys.executable, "-c", code, str(rig)], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr


def assert_same_intrinsics(a, b) -> None:
    assert (a.width, a.height, a.distortion_model) == (b.width, b.height, b.distortion_model)
    for name in "KPRD":
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def assert_close_intrinsics(a, b) -> None:
    """Equal to the 10 significant digits a shipped rig prints; no coefficients and five zeros are one
    lens."""
    assert (a.width, a.height, a.distortion_model) == (b.width, b.height, b.distortion_model)
    for name in "KPR":
        assert np.allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-10), name
    n = max(len(a.D), len(b.D))
    assert np.array_equal(np.pad(a.D, (0, n - len(a.D))), np.pad(b.D, (0, n - len(b.D))))


def test_kitti_rig_from_a_converted_bag_is_the_shipped_rig(realdata, tmp_path, capsys):
    frame = realdata / "kitti_000008"
    seq = kitti_from_realdata(frame, tmp_path / "seq")
    assert main(["convert", "semantickitti", str(seq), "--out", str(tmp_path / "bag"), "--no-progress"]) == 0
    rc, err = from_bag(capsys, tmp_path / "bag", tmp_path / "kitti.yaml")
    assert rc == 0, err
    made, shipped = load_rig(tmp_path / "kitti.yaml"), load_rig(CONFIG / "kitti.yaml")
    assert made.camera_names == ("image_2",) and made.lidar_frame == "velo_link"
    camera, expected = made.camera("image_2"), shipped.camera("image_2")
    assert camera.rectified and not camera.compressed
    # the bag's CameraInfo is calib.txt's P2 and R0_rect as they are; the shipped file prints 10 digits
    converted = load_rig(tmp_path / "bag" / "rig.yaml").camera("image_2")
    assert_same_intrinsics(camera.intrinsics, converted.intrinsics)
    assert_close_intrinsics(camera.intrinsics, expected.intrinsics)
    assert np.allclose(camera.T_cam_lidar, expected.T_cam_lidar, rtol=0, atol=ORTHONORMAL_PART)
    calib = json.loads((frame / "calib.json").read_text())
    assert np.allclose(camera.T_cam_lidar[:3], calib["Tr_velo_to_cam"], rtol=0, atol=ORTHONORMAL_PART)
    # measured from the frame's returns (all inside the image): range, x, y, z, intensity
    points = np.fromfile(frame / "velodyne.bin", dtype=np.float32).reshape(-1, 4).astype(np.float64)
    features = np.column_stack([np.linalg.norm(points[:, :3], axis=1), points])
    assert np.allclose(made.lidar_mean, features.mean(axis=0).round(4), atol=1e-9)
    assert np.allclose(made.lidar_std, features.std(axis=0).round(4), atol=1e-9)
    assert_the_node_reads(tmp_path / "kitti.yaml")
    text = (tmp_path / "kitti.yaml").read_text()
    assert "# Rig of the vehicle that recorded" in text and "TF image_2 <- velo_link" in text
    inputs = ("--points", str(frame / "velodyne.bin"), "--image", f"image_2={frame / 'image_2.png'}")
    overlay = ["overlay", "--rig", str(tmp_path / "kitti.yaml"), *inputs, "--out", str(tmp_path / "o")]
    assert main(overlay) == 0
    assert (tmp_path / "o" / "image_2.png").is_file()
    ours = segment(capsys, tmp_path / "kitti.yaml", tmp_path / "ours", *inputs)
    theirs = segment(capsys, CONFIG / "kitti.yaml", tmp_path / "theirs", *inputs)
    assert ours.keys() == theirs.keys()
    for key in theirs:
        assert np.array_equal(ours[key], theirs[key]), key


def nuscenes_bag(realdata: Path, tmp_path: Path) -> Path:
    root = nuscenes_from_realdata(realdata / NUSCENES, tmp_path / "nus")
    assert main(["convert", "nuscenes", "--dataroot", str(root), "--scene", "scene-real",
                 "--out", str(tmp_path / "bag"), "--no-progress"]) == 0
    return tmp_path / "bag"


def test_nuscenes_rig_from_a_converted_bag_is_the_shipped_rig(realdata, tmp_path, capsys):
    bag = nuscenes_bag(realdata, tmp_path)
    order = [f"--camera={name}=/{name}/image_rect_compressed" for name in NUSCENES_ORDER]
    rc, err = from_bag(capsys, bag, tmp_path / "nuscenes.yaml", *order)
    assert rc == 0, err
    made, shipped, converted = (load_rig(p) for p in (tmp_path / "nuscenes.yaml", CONFIG / "nuscenes.yaml",
                                                       bag / "rig.yaml"))
    assert made.camera_names == shipped.camera_names and made.feature_frame.value == "camera"
    assert made.ego_topic == converted.ego_topic
    assert np.allclose(made.T_ego_lidar, converted.T_ego_lidar, rtol=0, atol=1e-9)
    for expected in shipped.cameras:
        camera = made.camera(expected.name)
        assert (camera.image_topic, camera.info_topic) == (expected.image_topic, expected.info_topic)
        assert camera.compressed and camera.rectified
        # the bag's CameraInfo is the dataset's calibration as it is; the shipped file prints 10 digits of it
        assert_same_intrinsics(camera.intrinsics, converted.camera(expected.name).intrinsics)
        assert_close_intrinsics(camera.intrinsics, expected.intrinsics)
        assert np.allclose(camera.T_cam_lidar, converted.camera(expected.name).T_cam_lidar, rtol=0, atol=1e-9)
        assert np.allclose(camera.T_cam_lidar, expected.T_cam_lidar, rtol=0, atol=ORTHONORMAL_PART)
    assert "TF CAM_BACK <- base_link <- LIDAR_TOP" in (tmp_path / "nuscenes.yaml").read_text()
    assert_the_node_reads(tmp_path / "nuscenes.yaml")
    frame = realdata / NUSCENES
    inputs = ["--points", str(frame / "LIDAR_TOP.bin"), "--point-columns", "5"]
    inputs += [f"--image={name}={frame / name}.jpg" for name in NUSCENES_ORDER]
    ours = segment(capsys, tmp_path / "nuscenes.yaml", tmp_path / "ours", *inputs)
    theirs = segment(capsys, CONFIG / "nuscenes.yaml", tmp_path / "theirs", *inputs)
    for key in theirs:
        assert np.array_equal(ours[key], theirs[key]), key
    # in the bag's own camera order the merge's choice between two equally sure views may differ, not the
    # labels
    rc, err = from_bag(capsys, bag, tmp_path / "bag_order.yaml")
    assert rc == 0, err
    assert set(load_rig(tmp_path / "bag_order.yaml").camera_names) == set(NUSCENES_ORDER)
    again = segment(capsys, tmp_path / "bag_order.yaml", tmp_path / "again", *inputs)
    assert np.array_equal(again["label"], theirs["label"])
    assert np.array_equal(again["confidence"], theirs["confidence"])


def write_small_bag(path: Path, tf_cameras: tuple[str, ...], info_cameras: tuple[str, ...]) -> None:
    """Two frames of the test rig (front, left) with /tf_static for `tf_cameras` (via base_link) and
    CameraInfo for `info_cameras`."""
    from epmf_ros.core.tf_tree import invert
    from epmf_ros.ros.bags import BagWriter
    from epmf_ros.ros.msgs.camera_info import make_camera_info
    from epmf_ros.ros.msgs.image import make_image
    from epmf_ros.ros.msgs.pointcloud import make_header
    from epmf_ros.ros.tf_messages import Transform, make_tf_message

    from . import ros_helpers as rh
    from .test_bags import cloud_msg

    T_base_lidar = np.eye(4)
    T_base_lidar[:3, 3] = [0.5, 0.0, 1.8]
    with BagWriter(path, "sqlite3") as bag:
        ts = bag.typestore
        static = [Transform("base_link", "lidar", 0, T_base_lidar)]
        for name in tf_cameras:
            T_cam_lidar = np.array(rh.CAMERAS[name], float).reshape(4, 4)
            static.append(Transform("base_link", name, 0, T_base_lidar @ invert(T_cam_lidar)))
        bag.write("/tf_static", make_tf_message(static, ts), 1)
        for k in range(2):
            t = 1_000_000_000 + k * 100_000_000
            bag.write("/points", cloud_msg(rh.points(k, 500), t, ts), t)
            for name in rh.CAMERAS:
                header = make_header(t, name, ts)
                bag.write(f"/{name}/image", make_image(rh.image(k), header, typestore=ts), t + 1)
                if name in info_cameras:
                    bag.write(f"/{name}/camera_info", make_camera_info(rh.intrinsics(), header, ts), t + 1)


def test_what_a_bag_lacks_is_said_one_line_each(tmp_path, capsys):
    from . import ros_helpers as rh

    write_small_bag(tmp_path / "bag", tf_cameras=("front",), info_cameras=("front",))
    rc, err = from_bag(capsys, tmp_path / "bag", tmp_path / "rig.yaml")
    assert rc == 0, err
    assert err.strip().splitlines() == ["epmf rig from-bag: camera left: no CameraInfo on /left/camera_info "
                                        "(left out)"]
    rig = load_rig(tmp_path / "rig.yaml")
    assert rig.camera_names == ("front",) and rig.lidar_topic == "/points"
    assert np.allclose(rig.camera("front").T_cam_lidar, np.array(rh.T_FRONT, float).reshape(4, 4), atol=1e-12)
    # a camera named on the command line keeps its name; TF is asked for its CameraInfo's frame
    rc, err = from_bag(capsys, tmp_path / "bag", tmp_path / "named.yaml", "--camera", "main=/front/image")
    assert rc == 0 and not err.strip(), err
    named = load_rig(tmp_path / "named.yaml")
    assert named.camera_names == ("main",) and named.camera("main").info_topic == "/front/camera_info"
    assert np.allclose(named.camera("main").T_cam_lidar, rig.camera("front").T_cam_lidar, atol=1e-12)
    write_small_bag(tmp_path / "bag2", tf_cameras=(), info_cameras=("front", "left"))
    rc, err = from_bag(capsys, tmp_path / "bag2", tmp_path / "rig2.yaml")
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 3, err
    assert "camera front: no transform between frames 'front' and 'lidar'" in lines[0]
    assert "frame 'front' is not in the tree" in lines[0] and "camera left" in lines[1]
    assert "no usable camera" in lines[2] and not (tmp_path / "rig2.yaml").exists()


@pytest.mark.parametrize("args, message", [
    (["--lidar-topic", "/nope"], "no PointCloud2 topic /nope"),
    (["--camera", "front"], "expected NAME=/image/topic"),
    (["--camera", "front=/front/nope"], "no Image or CompressedImage topic /front/nope"),
    (["--max-clouds", "0"], "--max-clouds must be at least 1"),
])
def test_bad_options_stop_in_one_line(tmp_path, capsys, args, message):
    write_small_bag(tmp_path / "bag", tf_cameras=("front", "left"), info_cameras=("front", "left"))
    rc, err = from_bag(capsys, tmp_path / "bag", tmp_path / "rig.yaml", *args)
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err
