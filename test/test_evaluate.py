"""The evaluator: scoring samples through the real FusionPipeline, saving predictions, the CLI's checks,
and (once bags exist) `epmf eval` end to end on simulator bags."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from epmf_ros.errors import InputError
from epmf_ros.evaluate import (
    Sample,
    StageTimes,
    TimedEngine,
    label_lut,
    model_names,
    model_predictor,
    number_saved,
    point_range,
    recorded_predictor,
    safe_name,
    score_samples,
    to_training,
)
from epmf_ros.frame import Frame
from epmf_ros.fusion import FusionPipeline
from epmf_ros.metrics import iou_per_class, mean_iou
from epmf_ros.rig import load_rig

from .conftest import CONFIG

N_CLASSES = 20


class ConstantEngine:
    """Labels every pixel `label` with confidence 1: a deliberately wrong model whose errors a test can count."""

    def __init__(self, label: int):
        self.label = label
        self.info = SimpleNamespace(lidar_mean=[0.0] * 5, lidar_std=[1.0] * 5, image_mean=(0.5,) * 3,
                                    image_std=(0.25,) * 3, fixed_size=None, stride=32, feature_frame="lidar")

    def run(self, lidar, rgb):
        h, w = lidar.shape[2:]
        return np.full((h, w), self.label, np.uint16), np.ones((h, w), np.float32)


def kitti_frame(rng, n=3000) -> tuple[Frame, np.ndarray]:
    """Points ahead of the KITTI camera (x forward) at 2-90 m, and as many behind it, which no camera sees."""
    rig = load_rig(CONFIG / "kitti.yaml")
    ahead = np.column_stack([rng.uniform(2, 90, n), rng.uniform(-1, 1, n), rng.uniform(-1.5, 0.5, n)])
    behind = ahead * [-1, 1, 1]
    xyz = np.vstack([ahead, behind])
    points = np.column_stack([xyz, rng.uniform(0, 1, 2 * n)]).astype(np.float32)
    view = rig.camera("image_2").view(None)
    return Frame(points, {"image_2": view}), np.r_[np.ones(n, bool), np.zeros(n, bool)]


def test_recorded_ground_truth_scores_100_in_every_bin():
    rng = np.random.default_rng(0)
    samples = []
    for _ in range(3):
        frame, _ = kitti_frame(rng)
        gt = rng.integers(0, N_CLASSES, len(frame.points)).astype(np.uint16)
        samples.append(Sample(frame, gt, recorded=gt.copy()))
    partial = score_samples(samples, {"/labels": recorded_predictor}, N_CLASSES)
    acc = partial.accumulators["/labels"]
    assert partial.frames == acc.frames == 3
    for confusion in acc.confusion:
        assert mean_iou(confusion) == pytest.approx(1.0)
    assert acc.overall.sum() == sum(int((s.gt != 0).sum()) for s in samples)


def test_constant_model_through_the_pipeline_scores_what_we_count_by_hand():
    rng = np.random.default_rng(1)
    rig = load_rig(CONFIG / "kitti.yaml")
    times = StageTimes()
    pipeline = FusionPipeline(rig, TimedEngine(ConstantEngine(9), times))  # "road" everywhere in view
    frame, ahead = kitti_frame(rng)
    gt = rng.choice([9, 13], len(frame.points)).astype(np.uint16)  # road and building
    in_view = np.zeros(len(frame.points), bool)
    in_view[pipeline.prepare(frame)[0].index] = True
    assert in_view[~ahead].sum() == 0 and in_view.sum() > 100
    partial = score_samples([Sample(frame, gt)], {"const": model_predictor(pipeline, times)}, N_CLASSES,
                            edges=(0.0, 30.0), times=times)
    confusion = partial.accumulators["const"].overall
    road, building = gt == 9, gt == 13
    # road: hit where seen, missed (label 0) elsewhere; building: always wrong, as road where seen
    assert confusion[9, 9] == (road & in_view).sum()
    assert confusion[9, 0] == (road & ~in_view).sum()
    assert confusion[13, 9] == (building & in_view).sum()
    assert confusion[13, 0] == (building & ~in_view).sum()
    iou = iou_per_class(confusion)
    expected_road = (road & in_view).sum() / (road.sum() + (building & in_view).sum())
    assert iou[9] == pytest.approx(expected_road, abs=1e-12)
    assert mean_iou(confusion) == pytest.approx(expected_road / 2, abs=1e-12)
    near = point_range(frame.points) < 30
    assert partial.accumulators["const"].confusion[0].sum() == (near & (gt != 0)).sum()
    assert times.seconds["inference"] > 0 and times.seconds["preprocess"] > 0


def test_saved_predictions_are_index_aligned_and_numbered_in_order(tmp_path):
    from epmf_ros.evaluate import _saver

    rng = np.random.default_rng(2)
    frames = [kitti_frame(rng, 50)[0] for _ in range(4)]
    samples = [Sample(f, rng.integers(0, N_CLASSES, len(f.points)), rng.integers(0, N_CLASSES, len(f.points)))
               for f in frames]
    first = score_samples(samples[:2], {"t": recorded_predictor}, N_CLASSES, save=_saver(tmp_path, 0, False))
    second = score_samples(samples[2:], {"t": recorded_predictor}, N_CLASSES, save=_saver(tmp_path, 1, False))
    merged = first.merge(second)
    number_saved(merged)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{i:06d}.npz" for i in range(4)]
    for i, sample in enumerate(samples):
        data = np.load(tmp_path / f"{i:06d}.npz")
        np.testing.assert_array_equal(data["pred"], sample.recorded)
        np.testing.assert_array_equal(data["gt"], sample.gt)
        np.testing.assert_allclose(data["range_m"], np.linalg.norm(sample.frame.points[:, :3], axis=1), rtol=1e-6)
    assert merged.accumulators["t"].frames == 4


def test_max_frames_and_misaligned_labels():
    rng = np.random.default_rng(3)
    frame, _ = kitti_frame(rng, 20)
    gt = np.ones(len(frame.points), np.uint16)
    partial = score_samples([Sample(frame, gt, gt)] * 5, {"t": recorded_predictor}, N_CLASSES, max_frames=2)
    assert partial.frames == 2
    with pytest.raises(InputError, match="ground truth has 3 labels"):
        score_samples([Sample(frame, gt[:3], gt)], {"t": recorded_predictor}, N_CLASSES)
    with pytest.raises(InputError, match="5 predicted labels"):
        score_samples([Sample(frame, gt, gt[:5])], {"t": recorded_predictor}, N_CLASSES)
    with pytest.raises(InputError, match="no recorded prediction"):
        score_samples([Sample(frame, gt)], {"t": recorded_predictor}, N_CLASSES)


def test_label_maps(tmp_path):
    raw = np.array([0, 10, 40, 252, (7 << 16) | 10], np.uint32)  # instance ids in the upper 16 bits
    np.testing.assert_array_equal(to_training(raw, label_lut(None)), [0, 1, 9, 1, 1])
    np.testing.assert_array_equal(to_training(np.array([3, 19]), label_lut("identity")), [3, 19])
    semantic_kitti = tmp_path / "sk.yaml"
    semantic_kitti.write_text("labels: {0: unlabeled}\nlearning_map:\n  0: 0\n  10: 2\n  40: 1\n")
    np.testing.assert_array_equal(to_training(raw, label_lut(str(semantic_kitti))), [0, 2, 1, 0, 2])
    plain = tmp_path / "plain.yaml"
    plain.write_text("5: 3\n")
    np.testing.assert_array_equal(to_training(np.array([5, 6]), label_lut(str(plain))), [3, 0])
    bad = tmp_path / "bad.yaml"
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(InputError, match="bad.yaml"):
        label_lut(str(bad))
    with pytest.raises(InputError, match="no such file"):
        label_lut(str(tmp_path / "missing.yaml"))


def test_model_names():
    assert model_names(["a/epmf.onnx", "b/epmf.onnx", "lidar.onnx"], "/segmenter/labels") == [
        "epmf", "epmf-2", "lidar", "/segmenter/labels"]
    assert safe_name("/segmenter/labels") == "segmenter_labels"
