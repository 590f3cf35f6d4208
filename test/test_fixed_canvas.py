"""One input shape per camera (InputContract.fixed_canvas): each canvas placed, at its origin, into the largest
one the camera's intrinsics and keep rule can give, computed once from the rig."""

from __future__ import annotations

import logging
from dataclasses import replace
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from epmf_ros.base.errors import InputError
from epmf_ros.core.bench_frames import random_frame
from epmf_ros.core.frame import Frame
from epmf_ros.core.fusion import FusionPipeline
from epmf_ros.core.profiles import PROFILES, profile_info
from epmf_ros.core.rig import load_rig

from .conftest import CONFIG

NUSCENES = "nuscenes_n015_1532402927"


def _fixed(info):
    return replace(info, contract=replace(info.contract, fixed_canvas=True))


def _nuscenes_pipeline(**rig_changes) -> FusionPipeline:
    rig = replace(load_rig(CONFIG / "nuscenes.yaml"), **rig_changes)
    return FusionPipeline(rig, SimpleNamespace(info=_fixed(profile_info(PROFILES["nuscenes-epmf"]))))


def _real_frame(realdata, rig) -> Frame:
    folder = realdata / NUSCENES
    points = np.fromfile(folder / "LIDAR_TOP.bin", dtype=np.float32).reshape(-1, 5)[:, :4]
    views = {c.name: c.view(cv2.imread(str(folder / f"{c.name}.jpg"))[:, :, ::-1].copy()) for c in rig.cameras}
    return Frame(points, views)


def test_every_camera_shows_one_shape_over_a_20_frame_drive():
    pipeline = _nuscenes_pipeline()
    shapes = {name: set() for name in pipeline.rig.camera_names}
    for seed in range(20):
        for view in pipeline.prepare(random_frame(pipeline.rig, seed)):
            shapes[view.camera].add(view.lidar.shape[2:])
            assert view.rgb.shape[2:] == view.lidar.shape[2:] and view.outside == 0
    assert all(len(seen) == 1 for seen in shapes.values()), shapes
    assert {name: seen.pop() for name, seen in shapes.items()} == {
        name: rules.policy.fixed_canvas for name, rules in pipeline.rules.items()}


def test_the_fixed_canvas_holds_the_variable_one_at_its_origin(realdata):
    variable = FusionPipeline(load_rig(CONFIG / "nuscenes.yaml"),
                              SimpleNamespace(info=profile_info(PROFILES["nuscenes-epmf"])))
    fixed = _nuscenes_pipeline()
    frame = _real_frame(realdata, variable.rig)
    for a, b in zip(variable.prepare(frame), fixed.prepare(frame), strict=True):
        h, w = a.window.height, a.window.width
        assert (b.window.row, b.window.col) == (a.window.row, a.window.col)
        assert np.array_equal(a.index, b.index)
        assert np.array_equal(b.lidar[:, :, :h, :w], a.lidar) and np.array_equal(b.rgb[:, :, :h, :w], a.rgb)
        assert not b.lidar[:, :, h:].any() and not b.lidar[:, :, :, w:].any()  # masked beyond it
        assert not b.rgb[:, :, h:].any() and not b.rgb[:, :, :, w:].any()
        assert np.array_equal(b.pixel // b.window.width, a.pixel // w)  # the same rows and columns
        assert np.array_equal(b.pixel % b.window.width, a.pixel % w)


def test_a_fixed_canvas_larger_than_max_image_pixels_is_refused_at_start():
    with pytest.raises(InputError, match=r"camera CAM_FRONT: fixed canvas 1088 x 896 .*max_image_pixels 100000"):
        _nuscenes_pipeline(max_image_pixels=100_000)


def test_points_outside_the_fixed_canvas_are_reported_once_per_camera_and_dropped(caplog):
    pipeline = _nuscenes_pipeline()
    frame = random_frame(pipeline.rig, 0)
    turn = np.eye(4)
    turn[:3, :3] = cv2.Rodrigues(np.array([0.9, 0.0, 0.0]))[0]  # CAM_FRONT tilted by 52 degrees
    views = dict(frame.views)
    views["CAM_FRONT"] = replace(views["CAM_FRONT"], T_cam_lidar=turn @ views["CAM_FRONT"].T_cam_lidar)
    with caplog.at_level(logging.WARNING, logger="epmf_ros.core.fusion"):
        for _ in range(2):
            front = pipeline.prepare(Frame(frame.points, views))[0]
    assert front.outside > 0 and front.lidar.shape[2:] == pipeline.rules["CAM_FRONT"].policy.fixed_canvas
    assert front.pixel.max() < front.window.height * front.window.width
    (line,) = [r.getMessage() for r in caplog.records]
    assert line.startswith("camera CAM_FRONT:") and "fixed canvas" in line


def test_a_fixed_canvas_file_takes_each_views_extent(small_nuscenes_models):
    from epmf_ros.core.engine import Engine

    variable, fixed = (Engine(small_nuscenes_models[name], threads=1, warmup=False) for name in ("variable", "fixed"))
    assert (variable.info.format, variable.info.input_names) == (4, ("lidar", "rgb", "pixel"))
    assert (fixed.info.format, fixed.info.input_names) == (5, ("lidar", "rgb", "pixel", "extent"))
    assert [i.name for i in fixed.session.get_inputs()][-1] == "extent" and fixed.takes_extent
    lidar, rgb = np.zeros((1, 5, 64, 128), np.float32), np.zeros((1, 3, 64, 128), np.float32)
    with pytest.raises(InputError, match="extent 96 x 128 does not lie inside the 64 x 128 input"):
        fixed.run(lidar, rgb, np.arange(10), extent=(96, 128))


def test_views_of_one_fixed_canvas_with_other_extents_batch_as_one_by_one(small_nuscenes_models):
    from epmf_ros.core.engine import Engine

    engine = Engine(small_nuscenes_models["fixed"], threads=1, warmup=False)
    rng = np.random.default_rng(0)
    lidar = rng.normal(size=(2, 5, 128, 192)).astype(np.float32) * (rng.random((2, 1, 128, 192)) < 0.2)
    extents = [(64, 128), (128, 192)]
    lidar[0, :, 64:], lidar[0, :, :, 128:] = 0, 0  # zero beyond its extent, as a fixed canvas
    rgb = np.zeros((2, 3, 128, 192), np.float32)
    pixels = [np.arange(64 * 128) // 128 * 192 + np.arange(64 * 128) % 128, rng.integers(0, 128 * 192, 900)]
    batched = engine.run_batch(lidar, rgb, pixels, extents=extents)
    for i in range(2):
        labels, confidence = engine.run(lidar[i:i + 1], rgb[i:i + 1], pixels[i], extent=extents[i])
        assert np.array_equal(batched[i][0], labels) and np.allclose(batched[i][1], confidence, atol=1e-5)
    whole, _ = engine.run(lidar[:1], rgb[:1], pixels[0])  # no extent: the whole canvas
    assert (whole != batched[0][0]).mean() > 0.05


@pytest.mark.parametrize("prepare", ["cpu", "engine"])
def test_labels_on_the_fixed_canvas_agree_with_the_variable_one(realdata, small_nuscenes_models, prepare):
    # prepare: the fixed canvas's tensors painted on the CPU, or by the engine's graph (model.prepare).
    from epmf_ros.core.engine import Engine

    rig = load_rig(CONFIG / "nuscenes.yaml")
    frame = _real_frame(realdata, rig)
    variable = FusionPipeline(rig, Engine(small_nuscenes_models["variable"], threads=1))(frame)
    fixed_pipeline = FusionPipeline(rig, Engine(small_nuscenes_models["fixed"], threads=1, prepare=prepare))
    fixed = fixed_pipeline(frame)
    assert {v.camera: v.lidar.shape[2:] for v in fixed.views} == {
        name: rules.policy.fixed_canvas for name, rules in fixed_pipeline.rules.items()}
    assert [v.extent for v in fixed.views] == [(v.window.height, v.window.width) for v in variable.views]
    labelled = variable.confidence > 0
    assert np.array_equal(labelled, fixed.confidence > 0)
    assert len(np.unique(variable.labels[labelled])) >= 4  # the random net tells classes apart
    agreement = (variable.labels[labelled] == fixed.labels[labelled]).mean()
    print(f"fixed vs variable canvas: {agreement:.5f} of {labelled.sum()} points agree")
    assert agreement >= 0.999
