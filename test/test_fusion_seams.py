"""Issue 31, found on the way in core/fusion: one complete Engine Protocol read without getattr defaults, the
cloud's usability scanned once per frame and reported with the labels, and the camera's rules passed as one
ViewRules whose string settings cannot be swapped by position."""

from __future__ import annotations

import inspect
import sys
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from epmf_ros.core import fusion
from epmf_ros.core.bench_frames import random_frame
from epmf_ros.core.engine import Engine as OnnxEngine
from epmf_ros.core.frame import Frame
from epmf_ros.core.fusion import Engine, FusionPipeline, Normalization, ViewRules, prepare_view, usable_points
from epmf_ros.core.geometry import CropPolicy
from epmf_ros.core.profiles import PROFILES, profile_info
from epmf_ros.core.rig import load_rig
from epmf_ros.evaluation.evaluate import StageTimes, TimedEngine

from .conftest import CONFIG, REPO

SHIPPED_MODEL = REPO / "models" / "epmf_synthetic.onnx"


class RunOnlyEngine:
    """The least an engine can be: the model's metadata and one view's run; labels every pixel 3."""

    def __init__(self, info):
        self.info = info

    def run(self, lidar, rgb, pixel):
        assert rgb is not None  # the pipeline gives the camera tensor to an engine that does not say
        return np.full(len(pixel), 3, np.uint16), np.ones(len(pixel), np.float32)


def _kitti_frame(unusable: bool) -> tuple:
    rig = load_rig(CONFIG / "kitti.yaml")
    frame = random_frame(rig, seed=1)
    if unusable:
        points = frame.points.copy()
        points[::500, 0] = np.nan
        points[7::900, 2] = 1e9
        frame = Frame(points, frame.views)
    return rig, frame


def test_the_engine_protocol_declares_everything_the_pipeline_reads():
    onnx = OnnxEngine(SHIPPED_MODEL, threads=1, warmup=False)
    assert isinstance(onnx, Engine)
    run_only = RunOnlyEngine(onnx.info)
    assert not isinstance(run_only, Engine)  # prepares, needs_rgb, batched, run_batch, run_canvas missing
    for engine in (onnx, run_only):
        timed = TimedEngine(engine, StageTimes())
        assert isinstance(timed, Engine) and isinstance(FusionPipeline(load_rig(CONFIG / "synthetic.yaml"),
                                                                       timed).engine, Engine)
    completed = TimedEngine(run_only, StageTimes())
    assert (completed.prepares, completed.needs_rgb, completed.batched) == (False, True, False)
    assert (TimedEngine(onnx, StageTimes()).batched, TimedEngine(onnx, StageTimes()).prepares) == (
        onnx.batched, onnx.prepares)


def test_neither_the_pipeline_nor_the_timed_engine_guesses_an_engine_attribute():
    sources = [inspect.getsource(TimedEngine)]
    sources += [inspect.getsource(module) for name, module in sys.modules.items()
                if name == "epmf_ros.core.fusion" or name.startswith("epmf_ros.core.fusion.")]
    assert not [s for s in sources if "getattr(" in s]


def test_a_run_only_engine_labels_every_view_through_the_pipeline():
    rig, frame = _kitti_frame(unusable=False)
    pipeline = FusionPipeline(rig, RunOnlyEngine(profile_info(PROFILES["semantickitti-pmf"])))
    segmentation = pipeline(frame)
    assert segmentation.seen.any()
    seen = segmentation.seen
    assert (segmentation.labels[seen] == 3).all() and (segmentation.labels[~seen] == 0).all()


def _count_usability_scans(monkeypatch) -> list[int]:
    """Count the calls of usable_points wherever the package defines it."""
    module = sys.modules[usable_points.__module__]
    calls: list[int] = []
    scan = module.usable_points
    monkeypatch.setattr(module, "usable_points", lambda points: calls.append(len(points)) or scan(points))
    return calls


@pytest.mark.parametrize("unusable", [False, True])
def test_a_frame_is_scanned_for_unusable_points_once_and_told_with_its_labels(monkeypatch, unusable):
    rig, frame = _kitti_frame(unusable)
    pipeline = FusionPipeline(rig, RunOnlyEngine(profile_info(PROFILES["semantickitti-pmf"])))
    calls = _count_usability_scans(monkeypatch)
    segmentation = pipeline(frame)
    assert calls == [len(frame.points)]
    expected = usable_points(frame.points)
    if expected is None:
        assert segmentation.usable is None
    else:
        assert np.array_equal(segmentation.usable, expected)
        assert not segmentation.seen[~expected].any() and (segmentation.labels[~expected] == 0).all()


def test_coverage_of_a_six_camera_frame_scans_the_cloud_once(monkeypatch):
    rig = load_rig(CONFIG / "nuscenes.yaml")
    frame = random_frame(rig, seed=2)
    points = frame.points.copy()
    points[::300, 1] = np.inf
    calls = _count_usability_scans(monkeypatch)
    covered = fusion.camera_coverage(Frame(points, frame.views), rig, profile_info(PROFILES["nuscenes-epmf"]))
    assert calls == [len(points)] and not covered[::300].any()
    pipeline = FusionPipeline(rig, SimpleNamespace(info=profile_info(PROFILES["nuscenes-epmf"])))
    calls.clear()
    assert len(pipeline.prepare(Frame(points, frame.views))) == 6 and calls == [len(points)]


def test_the_rules_of_a_view_are_one_value_and_its_strings_go_by_keyword():
    policy = CropPolicy()
    with pytest.raises(TypeError):
        ViewRules(policy, (1.0, 1.0), True, "camera", "nearest")  # depth origin and winner: by keyword
    rules = ViewRules(policy, camera_frame_features=True, depth_origin="camera")
    rig, frame = _kitti_frame(unusable=False)
    view = frame.views["image_2"]
    norm = Normalization(rig.lidar_mean, rig.lidar_std)
    with pytest.raises(TypeError):
        prepare_view(frame.points, view, rules, norm, 0.1)  # min_depth and the buffers by keyword only
    inputs = prepare_view(frame.points, view, rules, norm, min_depth=rig.min_depth)
    lidar_depth = replace(rules, depth_origin="lidar")
    same = prepare_view(frame.points, view, lidar_depth, norm, min_depth=rig.min_depth)
    assert np.array_equal(inputs.index, same.index)
    # the depth channel differs: the camera is not at the LiDAR's origin
    assert not np.array_equal(inputs.canvas.lidar_values[:, 0], same.canvas.lidar_values[:, 0])
