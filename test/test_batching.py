"""Cameras batched: views of equal shape run as one engine call when the model file has a batch dimension,
with the labels of view-by-view runs; older files (no batch dimension) run view by view."""

from __future__ import annotations

import logging

import numpy as np
import pytest

pytest.importorskip("torch")

from epmf_ros.core.bench_frames import random_frame  # noqa: E402
from epmf_ros.core.engine import Engine  # noqa: E402
from epmf_ros.core.fusion import FusionPipeline  # noqa: E402
from epmf_ros.core.rig import load_rig  # noqa: E402
from epmf_ros.tools.cli import main as epmf  # noqa: E402

from .conftest import CONFIG, REPO  # noqa: E402


@pytest.fixture(scope="module")
def small_model(tmp_path_factory):
    out = tmp_path_factory.mktemp("batch") / "small.onnx"
    assert epmf(["export", "--init", "random", "--preset", "small", "--out", str(out)]) == 0
    return out


def test_a_batch_of_views_labels_as_the_views_one_by_one(small_model):
    engine = Engine(small_model, threads=1)
    assert engine.batched
    rng = np.random.default_rng(0)
    lidar = rng.normal(size=(3, 5, 64, 128)).astype(np.float32) * (rng.random((3, 1, 64, 128)) < 0.1)
    rgb = rng.normal(size=(3, 3, 64, 128)).astype(np.float32)
    pixels = [rng.integers(0, 64 * 128, n) for n in (500, 20, 1300)]  # views label different point counts
    batched = engine.run_batch(lidar, rgb, pixels)
    for i, pixel in enumerate(pixels):
        labels, confidence = engine.run(lidar[i:i + 1], rgb[i:i + 1], pixel)
        assert np.array_equal(batched[i][0], labels)
        assert np.allclose(batched[i][1], confidence, atol=1e-5)


def test_a_six_camera_frame_batched_labels_as_view_by_view(small_model, monkeypatch):
    rig = load_rig(CONFIG / "nuscenes.yaml")
    engine = Engine(small_model, threads=1)
    pipeline = FusionPipeline(rig, engine)
    calls = []
    run_batch = engine.run_batch
    monkeypatch.setattr(engine, "run_batch", lambda lidar, *rest: calls.append(len(lidar)) or run_batch(lidar, *rest))
    frame = random_frame(rig, seed=0)
    views = pipeline.prepare(frame)
    views = [*views, *views[::-1]]  # every shape at least twice: every engine call is a batch
    batched = pipeline.infer_views(views)
    assert sum(calls) == 12 and len(calls) == len({v.lidar.shape for v in views})  # one call per shape
    for view, answer in zip(views, batched, strict=True):
        labels, confidence = pipeline.infer(view)  # one engine call for this view alone
        assert np.array_equal(answer.index, view.index) and np.array_equal(answer.labels, labels)
        assert np.allclose(answer.confidence, confidence, atol=1e-5)


def test_a_file_without_a_batch_dimension_runs_view_by_view_with_one_info_line(caplog):
    with caplog.at_level(logging.INFO, logger="epmf_ros"):  # the engine logs through its caller's logger
        engine = Engine(REPO / "test" / "data" / "format2_epmf_synthetic.onnx", threads=1)  # format 2: no batch
    assert not engine.batched
    (line,) = [r.getMessage() for r in caplog.records if "batch" in r.getMessage()]
    assert "one by one" in line
    zeros = np.zeros((2, 5, 64, 128), dtype=np.float32)
    answers = engine.run_batch(zeros, np.zeros((2, 3, 64, 128), dtype=np.float32), [np.arange(5), np.arange(7)])
    assert [len(labels) for labels, _ in answers] == [5, 7]


def test_epmf_eval_runs_the_cameras_as_the_node_does_batched(small_model, monkeypatch):
    from epmf_ros.evaluation.evaluate import StageTimes, TimedEngine

    times = StageTimes()
    engine = TimedEngine(Engine(small_model, threads=1), times)
    pipeline = FusionPipeline(load_rig(CONFIG / "nuscenes.yaml"), engine)
    calls = []
    run_batch = engine.run_batch
    monkeypatch.setattr(engine, "run_batch", lambda lidar, *rest: calls.append(len(lidar)) or run_batch(lidar, *rest))
    segmentation = pipeline(random_frame(pipeline.rig, seed=1))
    assert sum(calls) == len(segmentation.views) == 6 and len(calls) < 6  # some views shared a call
    assert times.seconds["inference"] > 0
