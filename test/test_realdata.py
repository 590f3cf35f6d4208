"""Geometry on data nobody here made: the KITTI and nuScenes frames in ../shared/realdata.

Point counts are exact on purpose: they are geometry of stored inputs (float64 projection, no network), and
the pixel coordinates came out bit identical under OpenBLAS's Haswell, Sandybridge and Prescott kernels and
with numpy's AVX2/FMA3/AVX-512 paths disabled; a point would need to lie within an ulp of a pixel edge."""

import json
import shutil
import subprocess
import sys

import numpy as np

from epmf_ros.core.frame import CameraView
from epmf_ros.core.fusion import Normalization, ViewRules, prepare_view
from epmf_ros.core.geometry import cac, project_points
from epmf_ros.core.rig import load_rig

from .conftest import CONFIG, REPO

NUSCENES = "nuscenes_n015_1532402927"
CAMERAS = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")


def test_every_kitti_point_falls_inside_the_image(realdata):
    rig = load_rig(CONFIG / "kitti.yaml")
    camera = rig.cameras[0]
    points = np.fromfile(realdata / "kitti_000008" / "velodyne.bin", dtype=np.float32).reshape(-1, 4)
    assert len(points) == 17_238
    projection = project_points(points, camera.T_cam_lidar, camera.intrinsics)
    view = cac(projection, 1242, 375, rig.crop)
    assert len(view.index) == 17_238
    assert 120 < np.min(projection.v) < 122  # the points cover the lower two thirds of the image
    assert (view.window.row, view.window.height, view.window.width) == (119, 256, 1248)


def test_kitti_calibration_matches_the_published_one(realdata):
    calib = json.loads((realdata / "kitti_000008" / "calib.json").read_text())
    camera = load_rig(CONFIG / "kitti.yaml").cameras[0]
    assert np.allclose(camera.intrinsics.P, calib["P2"])
    assert np.allclose(camera.intrinsics.R, calib["R0_rect"])
    assert np.allclose(camera.T_cam_lidar[:3], calib["Tr_velo_to_cam"], atol=1e-9)


def test_nuscenes_points_inside_one_and_two_cameras(realdata):
    rig = load_rig(CONFIG / "nuscenes.yaml")
    points = np.fromfile(realdata / NUSCENES / "LIDAR_TOP.bin", dtype=np.float32).reshape(-1, 5)[:, :4]
    assert len(points) == 34_688
    seen = np.zeros(len(points), dtype=int)
    per_camera = {}
    for camera in rig.cameras:
        projection = project_points(points, camera.T_cam_lidar, camera.intrinsics)
        view = cac(projection, camera.intrinsics.width, camera.intrinsics.height, rig.crop)
        seen[view.index] += 1
        per_camera[camera.name] = len(view.index)
    assert (seen >= 1).sum() == 20_206
    assert (seen >= 2).sum() == 1_946
    assert per_camera == {"CAM_FRONT": 3067, "CAM_FRONT_RIGHT": 3079, "CAM_FRONT_LEFT": 3704, "CAM_BACK": 4826,
                          "CAM_BACK_LEFT": 4097, "CAM_BACK_RIGHT": 3379}


def test_nuscenes_inputs_build_for_every_view(realdata):
    import cv2

    rig = load_rig(CONFIG / "nuscenes.yaml")
    points = np.fromfile(realdata / NUSCENES / "LIDAR_TOP.bin", dtype=np.float32).reshape(-1, 5)[:, :4]
    normalization = Normalization(rig.lidar_mean, rig.lidar_std)
    for camera in rig.cameras:
        image = cv2.imread(str(realdata / NUSCENES / f"{camera.name}.jpg"))[:, :, ::-1]
        rules = ViewRules(rig.crop, camera_frame_features=True)
        inputs = prepare_view(points, camera.view(image), rules, normalization)
        assert inputs.lidar.shape[2:] == inputs.rgb.shape[2:]
        assert inputs.window.height % 32 == 0 and inputs.window.width % 32 == 0
        assert np.isfinite(inputs.lidar).all() and np.isfinite(inputs.rgb).all()


def run_overlay(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "epmf_ros.tools.cli", "overlay", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def test_overlay_cli_on_nuscenes(realdata, artifacts_dir):
    out = artifacts_dir / "overlay_nuscenes"
    shutil.rmtree(out, ignore_errors=True)  # the last run's pictures: overlay keeps a folder that holds files
    images = [f"--image={name}={realdata / NUSCENES / (name + '.jpg')}" for name in CAMERAS]
    result = run_overlay("--rig", str(CONFIG / "nuscenes.yaml"), "--points", str(realdata / NUSCENES / "LIDAR_TOP.bin"),
                         "--point-columns", "5", *images, "--out", str(out), "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["points"] == 34_688 and report["in_any_view"] == 20_206 and report["in_two_or_more"] == 1_946
    assert report["cameras"]["CAM_BACK"]["in_view"] == 4826
    assert set(report["cameras"]["CAM_FRONT"]["crop"]) == {"row", "col", "height", "width"}
    assert sorted(p.name for p in out.glob("*.png")) == sorted(f"{name}.png" for name in CAMERAS)


def test_overlay_cli_on_kitti(realdata, artifacts_dir):
    import cv2

    out = artifacts_dir / "overlay_kitti"
    shutil.rmtree(out, ignore_errors=True)  # the last run's pictures: overlay keeps a folder that holds files
    frame = realdata / "kitti_000008"
    result = run_overlay("--rig", str(CONFIG / "kitti.yaml"), "--points", str(frame / "velodyne.bin"),
                         "--image", f"image_2={frame / 'image_2.png'}", "--out", str(out), "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["in_any_view"] == 17_238
    assert report["cameras"]["image_2"]["crop"] == {"row": 119, "col": 0, "height": 256, "width": 1248}
    picture = cv2.imread(str(out / "image_2.png"))
    original = cv2.imread(str(frame / "image_2.png"))
    image, scale = picture[:original.shape[0]], picture[original.shape[0]:]  # the depth scale below the image
    assert image.shape == original.shape and np.any(image != original) and 0 < len(scale) < 60


def test_overlay_bad_input_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"\x00" * 10)
    for args in (["--points", str(bad)], ["--points", str(tmp_path / "absent.bin")],
                 ["--points", str(bad), "--image", "nocamera=x.png"]):
        result = run_overlay("--rig", str(CONFIG / "kitti.yaml"), *args, "--out", str(tmp_path / "o"))
        assert result.returncode == 2
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr


def test_camera_view_rejects_wrong_image_size(realdata):
    import pytest

    from epmf_ros.base.errors import InputError

    rig = load_rig(CONFIG / "kitti.yaml")
    view = CameraView("image_2", np.zeros((10, 10, 3), np.uint8), rig.cameras[0].intrinsics, rig.cameras[0].T_cam_lidar)
    with pytest.raises(InputError):
        prepare_view(np.zeros((3, 4), np.float32), view, ViewRules(rig.crop),
                     Normalization(rig.lidar_mean, rig.lidar_std))
