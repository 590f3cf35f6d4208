"""The input contract a model file declares (epmf_ros.core.model_info.InputContract), field by field, through the
one pipeline: each rule against a hand-computed expectation, and the metadata's own round trip."""

from __future__ import annotations

import json
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from epmf_ros.base.errors import InputError
from epmf_ros.core.features import lidar_image
from epmf_ros.core.frame import CameraView, Frame
from epmf_ros.core.fusion import FusionPipeline, Normalization, ViewRules, prepare_view, resize_view
from epmf_ros.core.geometry import CropPolicy, CropWindow, Intrinsics, ViewGeometry, crop_window, project_points
from epmf_ros.core.model_info import CameraContract, InputContract, ModelInfo
from epmf_ros.core.profiles import PROFILES, profile_info
from epmf_ros.core.rig import load_rig

from .conftest import CONFIG
from .test_geometry import T_AXES

NORM = Normalization(lidar_mean=np.zeros(5), lidar_std=np.ones(5))
UNIT = replace(NORM, image_mean=(0.0, 0.0, 0.0), image_std=(1.0, 1.0, 1.0))
CAMERA = Intrinsics.from_k(np.array([[100.0, 0, 80], [0, 100.0, 40], [0, 0, 1]]), 160, 80)


def info_with(contract: InputContract, **fields) -> ModelInfo:
    base = profile_info(PROFILES["nuscenes-epmf"])
    return replace(base, contract=contract, image_mean=(0.485, 0.456, 0.406), image_std=(0.229, 0.224, 0.225),
                   **fields)


def test_a_format_2_file_reads_as_the_default_contract():
    values = json.loads(info_with(InputContract()).to_json())
    del values["contract"]
    values["format"] = 2
    info = ModelInfo.from_json(json.dumps(values))
    assert info.contract == InputContract()
    assert InputContract() == InputContract(image_scaling="imagenet", depth_origin="lidar", keep="image",
                                            canvas="cac", pad_multiple=0, pixel_winner="nearest",
                                            pixel_rounding="floor", min_lidar_x=0.5, cameras=())


def test_contract_round_trips_and_rejects_values_outside_its_closed_sets():
    nuscenes = profile_info(PROFILES["nuscenes-epmf"])
    assert ModelInfo.from_json(nuscenes.to_json()) == nuscenes
    for bad in ({"keep": "everything"}, {"canvas": "square"}, {"pixel_winner": "first"}, {"pad_multiple": -1}):
        values = json.loads(nuscenes.to_json())
        values["contract"].update(bad)
        with pytest.raises(ValueError, match=next(iter(bad))):
            ModelInfo.from_json(json.dumps(values))
    with pytest.raises(ValueError, match="half_angle"):
        InputContract(keep="sector", cameras=(CameraContract("CAM_FRONT"),))
    values = json.loads(nuscenes.to_json())
    values["image_mean"] = [0.5, 0.5, 0.5]
    with pytest.raises(ValueError, match="unit"):
        ModelInfo.from_json(json.dumps(values))
    values = json.loads(nuscenes.to_json())
    values["feature_frame"] = "lidar"
    with pytest.raises(ValueError, match="depth_origin"):
        ModelInfo.from_json(json.dumps(values))


def test_image_canvas_pads_centred_to_the_smallest_multiple_covering_the_image():
    policy = CropPolicy(stride=16, canvas="image")
    none = np.zeros(0, dtype=np.int64)
    # Sequence 08's 370 x 1226: the authors' fixed pad of 7 rows and 3 columns on each side.
    assert crop_window(none, none, 1226, 370, policy) == CropWindow(row=-7, col=-3, height=384, width=1232)
    # The 375 x 1242 frames their symmetric pad cannot serve: 4 rows above, 5 below.
    assert crop_window(none, none, 1242, 375, policy) == CropWindow(row=-4, col=-3, height=384, width=1248)


def test_points_canvas_pads_rows_at_the_bottom_and_columns_floor_half_left():
    policy = CropPolicy(stride=64, canvas="points")
    rows, cols = np.array([95, 605]), np.array([-41, 1021])  # the realdata CAM_FRONT cover, 511 x 1063
    assert crop_window(rows, cols, 960, 450, policy) == CropWindow(row=95, col=-41 - 12, height=512, width=1088)


def _view(image=None):
    return CameraView("CAM_FRONT", image, CAMERA, T_AXES)


def test_points_canvas_shows_the_image_only_inside_the_points_box_and_black_elsewhere():
    image = np.full((80, 160, 3), 255, dtype=np.uint8)
    # Two points at pixels (row 40, col 80) and (row 50, col 100): a 11 x 21 box, padded to 16 x 32.
    points = np.array([[10.0, 0.0, 0.0, 0.5], [10.0, -2.0, -1.0, 0.5]], dtype=np.float32)
    policy = CropPolicy(stride=16, canvas="points", keep="sector", half_angle=60.0)
    inputs = prepare_view(points, _view(image), ViewRules(policy), UNIT)
    assert inputs.window == CropWindow(row=40, col=80 - 5, height=16, width=32)
    shown = inputs.rgb[0, 0] > 0
    assert shown.sum() == 11 * 21 and shown[:11, 5:26].all()
    assert np.allclose(inputs.rgb[0][:, shown], 1.0)  # unit scaling: 255 -> 1, no standardisation


def test_sector_keep_ignores_the_image_bounds_and_kitti_keep_is_strict():
    # Camera x right, z forward (T_AXES: LiDAR x forward, y left, z up).
    points = np.array([
        [10.0, 0.0, 0.0, 0],  # on the axis
        [10.0, -8.0, 0.0, 0],  # 38.7 deg right: outside the 160-px image (u = 160), inside a 40 deg sector
        [10.0, -9.0, 0.0, 0],  # 42 deg right: outside both
        [10.0, 0.0, 9.0, 0],  # far above the image, on the axis horizontally
        [0.4, 0.0, 0.0, 0],  # LiDAR x 0.4 <= 0.5: dropped by the kitti rule
    ], dtype=np.float32)
    sector_rules = ViewRules(CropPolicy(keep="sector", canvas="points", half_angle=40.0))
    sector = prepare_view(points, _view(), sector_rules, NORM)
    assert sector.index.tolist() == [0, 1, 3, 4]
    kitti = prepare_view(points, _view(), ViewRules(CropPolicy(keep="kitti", canvas="image")), NORM)
    assert kitti.index.tolist() == [0]
    projection = project_points(points, T_AXES, CAMERA)
    assert projection.u[1] == pytest.approx(160.0)  # on the border: out under 0 < u < W


def test_last_point_in_cloud_order_wins_its_pixel_when_asked():
    points = np.array([[10, 0, 0, 0.1], [5, 0, 0, 0.2], [7, 0, 0, 0.3], [3, 4, 0, 0.4]], dtype=np.float32)
    geometry = ViewGeometry(index=np.arange(4), rows=np.array([1, 1, 1, 2]), cols=np.array([2, 2, 2, 3]),
                            window=CropWindow(0, 0, 4, 6))
    last = lidar_image(points, geometry, winner="last")
    assert last.winner.tolist() == [False, False, True, True]
    assert np.allclose(last.features[:, 1, 2], [7, 7, 0, 0, 0.3])
    assert lidar_image(points, geometry).winner.tolist() == [False, True, False, True]  # nearest: the default


def test_camera_depth_origin_measures_d_from_the_camera():
    points = np.array([[10.0, 1.0, 0.5, 0.3]], dtype=np.float32)
    T = T_AXES.copy()
    T[:3, 3] = [0.2, -0.3, 1.5]  # the camera 1.5 m behind the LiDAR
    view = CameraView("CAM_FRONT", None, CAMERA, T)
    camera_xyz = T[:3, :3] @ points[0, :3] + T[:3, 3]
    lidar_d = prepare_view(points, view, ViewRules(CropPolicy(), camera_frame_features=True), NORM)
    camera_rules = ViewRules(CropPolicy(), camera_frame_features=True, depth_origin="camera")
    camera_d = prepare_view(points, view, camera_rules, NORM)
    r, c = np.unravel_index(lidar_d.pixel[0], lidar_d.lidar.shape[2:])
    assert lidar_d.lidar[0, 0, r, c] == pytest.approx(np.linalg.norm(points[0, :3]), rel=1e-6)
    assert camera_d.lidar[0, 0, r, c] == pytest.approx(np.linalg.norm(camera_xyz), rel=1e-6)
    assert np.allclose(camera_d.lidar[0, 1:4, r, c], camera_xyz, atol=1e-5)


def test_resize_scales_the_image_antialiased_and_k_so_points_land_where_they_did_scaled():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (80, 160, 3), dtype=np.uint8)
    resized = resize_view(_view(image), (0.5, 0.6))
    assert resized.image.shape == (40, 96, 3)
    assert np.array_equal(resized.image, np.asarray(Image.fromarray(image).resize((96, 40), Image.BILINEAR)))
    points = np.c_[rng.uniform([5, -3, -1], [20, 3, 1], (50, 3)), np.zeros(50)].astype(np.float32)
    before = project_points(points, T_AXES, CAMERA)
    after = project_points(points, T_AXES, resized.intrinsics)
    assert np.allclose(after.u, before.u * 0.6) and np.allclose(after.v, before.v * 0.5)


def _rig_pipeline(info: ModelInfo, rig_file: str = "nuscenes.yaml") -> FusionPipeline:
    return FusionPipeline(load_rig(CONFIG / rig_file), SimpleNamespace(info=info))


def test_the_pipeline_resizes_only_the_cameras_the_contract_names():
    pipeline = _rig_pipeline(profile_info(PROFILES["nuscenes-epmf"]))
    assert pipeline.rules["CAM_FRONT"].resize == (0.5, 0.6) and pipeline.rules["CAM_BACK"].resize == (1.0, 1.0)
    assert pipeline.rules["CAM_BACK"].policy.half_angle == 50.0
    assert pipeline.rules["CAM_FRONT"].policy.stride == 64
    rig = pipeline.rig
    points = np.array([[0.0, 10.0, 0.0, 1.0], [0.0, -10.0, 0.0, 1.0]], dtype=np.float32)  # LIDAR_TOP: y forward
    views = {name: rig.camera(name).view(np.zeros((900, 1600, 3), np.uint8)) for name in ("CAM_FRONT", "CAM_BACK")}
    front, back = pipeline.prepare(Frame(points, views))
    assert front.camera == "CAM_FRONT" and front.index.tolist() == [0] and back.index.tolist() == [1]
    assert front.window.height % 64 == 0 and np.all(front.rgb == 0)  # black: unit scaling of a black image


def test_a_rig_camera_the_model_does_not_know_is_one_line_at_construction():
    with pytest.raises(InputError, match="camera image_2 is not one the model was made for") as error:
        _rig_pipeline(profile_info(PROFILES["nuscenes-epmf"]), "kitti.yaml")
    assert "\n" not in str(error.value)


def test_default_contract_policy_is_the_rigs_crop_as_before():
    rig = load_rig(CONFIG / "kitti.yaml")
    info = ModelInfo(kind="epmf", classes=("a", "b"), palette=((0, 0, 0), (1, 1, 1)), lidar_mean=(0,) * 5,
                     lidar_std=(1,) * 5, image_mean=(0, 0, 0), image_std=(1, 1, 1), fixed_size=None)
    pipeline = FusionPipeline(rig, SimpleNamespace(info=info))
    assert pipeline.policy == CropPolicy(stride=32, size=rig.crop.size, extend_above=rig.crop.extend_above)


def test_semantickitti_rig_with_the_pmf_profile_gives_the_authors_384_x_1232_input():
    pipeline = _rig_pipeline(profile_info(PROFILES["semantickitti-pmf"]), "semantickitti.yaml")
    camera = pipeline.rig.cameras[0]
    assert np.array_equal(camera.intrinsics.R, np.eye(3))  # P2 . Tr: no R0_rect in SemanticKITTI's calib.txt
    points = np.array([[10.0, 0.0, -1.0, 0.2], [30.0, 5.0, 0.0, 0.1], [0.3, 0.0, 0.0, 0.5]], dtype=np.float32)
    frame = Frame(points, {"image_2": camera.view(np.zeros((370, 1226, 3), np.uint8))})
    (view,) = pipeline.prepare(frame)
    assert (view.window.row, view.window.col, view.window.height, view.window.width) == (-7, -3, 384, 1232)
    assert view.index.tolist() == [0, 1]  # LiDAR x 0.3 <= 0.5 is not kept


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 300), st.integers(0, 2**31 - 1))
def test_last_winner_is_the_authors_plain_scatter_in_cloud_order(n, seed):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-5, 5, (n, 4)).astype(np.float32)
    rows, cols = rng.integers(0, 4, n), rng.integers(0, 5, n)  # few pixels: many collisions
    geometry = ViewGeometry(index=np.arange(n), rows=rows, cols=cols, window=CropWindow(0, 0, 4, 5))
    expected = np.zeros((5, 4, 5), dtype=np.float32)
    for i in range(n):  # the reference: write every point in cloud order, the last write stays
        expected[:, rows[i], cols[i]] = [np.linalg.norm(points[i, :3]), *points[i, :3], points[i, 3]]
    assert np.allclose(lidar_image(points, geometry, winner="last").features, expected, atol=1e-5)
