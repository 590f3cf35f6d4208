"""Input that parses but cannot be what the user meant is caught with one line naming the likely cause."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from epmf_ros.base.errors import InputError
from epmf_ros.core.plausibility import check_point_file, intensity_warning
from epmf_ros.tools.cli import main as epmf

from . import ros_helpers as rh
from .conftest import REPO

NUSCENES_BIN = REPO.parent / "shared" / "realdata" / "nuscenes_n015_1532402927" / "LIDAR_TOP.bin"


def five_columns(n: int) -> np.ndarray:
    """x, y, z, intensity (0-255), ring (0-31), as nuScenes stores a sweep."""
    rng = np.random.default_rng(0)
    xyz = rng.normal(0, 15, (n, 3))
    return np.column_stack([xyz, rng.integers(0, 256, n), rng.integers(0, 32, n)]).astype(np.float32)


def test_a_five_column_file_read_as_four_is_refused_with_the_fix():
    raw = five_columns(4000).reshape(-1)  # 20,000 values: whole rows of 4 as well
    with pytest.raises(InputError, match="ring index.*pass --point-columns 5"):
        check_point_file("cloud.bin", raw, 4)
    assert check_point_file("cloud.bin", raw, 5).shape == (4000, 5)


def test_a_size_that_is_not_whole_rows_names_the_layout_it_fits():
    with pytest.raises(InputError, match="not rows of 4 float32 columns .*pass --point-columns 5"):
        check_point_file("cloud.bin", five_columns(4001).reshape(-1), 4)


def test_a_real_four_column_cloud_passes():
    points = rh.points(0)
    assert check_point_file("cloud.bin", points.reshape(-1), 4).shape == points.shape


def test_the_real_nuscenes_sweep_without_point_columns_is_refused(tmp_path, capsys):
    if not NUSCENES_BIN.is_file():
        pytest.skip(f"{NUSCENES_BIN} absent")
    code = epmf(["overlay", "--rig", str(REPO / "config" / "nuscenes.yaml"), "--points", str(NUSCENES_BIN),
                 "--out", str(tmp_path / "o")])
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "--point-columns 5" in line and not (tmp_path / "o").exists()


def overlay_rig(tmp_path, T_front):
    intrinsics = {f"camera.{name}.intrinsics.{key}": value for name in rh.CAMERAS for key, value in
                  {"width": rh.WIDTH, "height": rh.HEIGHT, "K": sum(rh.K, [])}.items()}
    return rh.write_rig(tmp_path, **intrinsics, **{"camera.front.T_cam_lidar": [float(v) for v in T_front]})


def test_an_inverted_extrinsic_is_named_with_the_inverse_suggested(tmp_path, capsys):
    T = np.array(rh.T_FRONT, float).reshape(4, 4)
    (tmp_path / "points.bin").write_bytes(rh.points(0).tobytes())
    rig = overlay_rig(tmp_path, np.linalg.inv(T).ravel())
    args = ["overlay", "--rig", str(rig), "--points", str(tmp_path / "points.bin"), "--out", str(tmp_path / "o")]
    assert epmf(args) == 0
    err = capsys.readouterr().err
    assert "epmf overlay: warning: camera front: only" in err and "inverse of its T_cam_lidar puts" in err
    assert "camera left" not in err  # its extrinsic is right
    args[2] = str(overlay_rig(tmp_path, T.ravel()))
    args[-1] = str(tmp_path / "o2")  # overlay refuses a folder that holds the first run's pictures
    assert epmf(args) == 0
    assert "warning" not in capsys.readouterr().err


def test_intensities_on_another_scale_than_the_model_are_named():
    mean, std = 0.21, 0.16  # SemanticKITTI's reflectance in [0, 1]
    raw_uint8 = np.random.default_rng(0).integers(0, 256, 5000).astype(np.float32)
    line = intensity_warning(raw_uint8, mean, std, "/points")
    assert line.startswith("/points: intensities reach") and "mean 0.21" in line
    assert intensity_warning(raw_uint8 / 255, mean, std, "/points") is None


def test_an_identity_extrinsic_is_named(tmp_path, capsys):
    (tmp_path / "points.bin").write_bytes(rh.points(0).tobytes())
    rig = overlay_rig(tmp_path, np.eye(4).ravel())
    assert epmf(["overlay", "--rig", str(rig), "--points", str(tmp_path / "points.bin"), "--out",
                 str(tmp_path / "o")]) == 0
    assert "camera front: only 0.0% of the points fall in its view: check its T_cam_lidar" in capsys.readouterr().err


# --- issue 26, defect 12: a model made for another rig says so (node start-up, overlay --model, segment) ---

def test_the_synthetic_model_on_the_six_camera_nuscenes_rig_is_named_by_overlay(realdata, tmp_path):
    from .conftest import CONFIG, REPO
    from .test_realdata import NUSCENES

    frame = realdata / NUSCENES
    points = np.fromfile(frame / "LIDAR_TOP.bin", dtype=np.float32)
    result = subprocess.run(
        [sys.executable, "-m", "epmf_ros.tools.cli", "overlay", "--rig", str(CONFIG / "nuscenes.yaml"),
         "--points", str(frame / "LIDAR_TOP.bin"), "--point-columns", "5", "--out", str(tmp_path / "o"),
         "--model", str(REPO / "models" / "epmf_synthetic.onnx")],
        capture_output=True, text=True, timeout=300)
    assert len(points) and result.returncode == 0, result.stderr
    assert "lidar.feature_frame is camera, the model was trained on lidar-frame features" in result.stderr
    assert "lidar.normalization (this LiDAR's statistics) is not the model's" in result.stderr


def test_the_kitti_pmf_contract_on_the_nuscenes_rig_names_the_cameras_it_keeps_no_point_of(realdata, tmp_path,
                                                                                             capsys):
    from epmf_ros.core.profiles import PROFILES, profile_info
    from epmf_ros.tools.cli import main

    from .conftest import CONFIG
    from .test_evaluate import tiny_model
    from .test_realdata import NUSCENES

    frame = realdata / NUSCENES
    model = tiny_model(tmp_path / "pmf.onnx", profile_info(PROFILES["semantickitti-pmf"]))
    images = [f"--image={c}={frame / f'{c}.jpg'}" for c in ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT",
                                                              "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT")]
    rc = main(["segment", "--rig", str(CONFIG / "nuscenes.yaml"), "--model", str(model), "--points",
               str(frame / "LIDAR_TOP.bin"), "--point-columns", "5", *images, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "cameras CAM_BACK_LEFT, CAM_FRONT_LEFT: the model's input contract keeps no point" in err
    assert "lidar.feature_frame is camera" in err


def test_a_model_of_another_class_set_than_the_rig_names_is_refused():
    from dataclasses import replace

    from epmf_ros.core.plausibility import model_rig_warnings
    from epmf_ros.core.profiles import PROFILES, profile_info
    from epmf_ros.core.rig import load_rig

    from .conftest import CONFIG

    rig = replace(load_rig(CONFIG / "kitti.yaml"), classes_given=True)
    info = profile_info(PROFILES["nuscenes-epmf"])
    with pytest.raises(InputError, match="the rig names 20 classes, the model has 17"):
        model_rig_warnings(rig, info)
    assert model_rig_warnings(rig, profile_info(PROFILES["semantickitti-pmf"])) == []


def test_a_class_set_of_the_same_size_is_refused_naming_the_first_class_that_differs():
    # A 17-class model under a nuScenes rig once read "the rig names 17 classes, the model has 17".
    from dataclasses import replace

    from epmf_ros.core.plausibility import model_rig_warnings
    from epmf_ros.core.profiles import PROFILES, profile_info
    from epmf_ros.core.rig import load_rig

    from .conftest import CONFIG

    info = profile_info(PROFILES["nuscenes-epmf"])
    classes = list(info.classes)
    classes[2] = "cyclist"
    rig = replace(load_rig(CONFIG / "kitti.yaml"), classes=tuple(classes), classes_given=True)
    with pytest.raises(InputError, match=f"class 2 is 'cyclist', the model's '{info.classes[2]}' "
                                         r"\(17 classes each\)"):
        model_rig_warnings(rig, info)


def test_config_kitti_names_the_kitti_model_not_the_synthetic_one():
    from epmf_ros.core.rig import load_rig

    from .conftest import CONFIG

    assert load_rig(CONFIG / "kitti.yaml").model_path.name == "pmf_semantickitti.onnx"


def test_the_node_names_the_synthetic_model_on_the_nuscenes_rig_at_start_up(tmp_path):
    import os
    import random
    import signal
    import time
    from pathlib import Path

    pytest.importorskip("rclpy")
    from .conftest import CONFIG

    segmenter = Path(sys.executable).parent / "segmenter"
    if not segmenter.exists():
        pytest.skip(f"{segmenter} not installed")
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(1, 100)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    log = tmp_path / "stderr.txt"
    with open(log, "w") as handle:
        process = subprocess.Popen([str(segmenter), "--ros-args", "--params-file", str(CONFIG / "nuscenes.yaml"),
                                    "-p", f"model.path:={REPO / 'models' / 'epmf_synthetic.onnx'}"],
                                   stdout=handle, stderr=subprocess.STDOUT, env=env)
        try:
            deadline = time.monotonic() + 90
            while time.monotonic() < deadline and process.poll() is None and "segmenting" not in log.read_text():
                time.sleep(0.2)
        finally:
            process.send_signal(signal.SIGINT)
            process.wait(timeout=30)
    text = log.read_text()
    assert "lidar.feature_frame is camera, the model was trained on lidar-frame features" in text, text
    assert "lidar.normalization (this LiDAR's statistics) is not the model's" in text
