"""Metrics against hand-built confusion matrices and, on random data, against a plain reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from epmf_ros.base.errors import InputError
from epmf_ros.core.metrics import (
    DEFAULT_EDGES,
    MetricsAccumulator,
    bin_bounds,
    binned_confusion,
    confusion_matrix,
    iou_per_class,
    mean_iou,
    present_classes,
    validate_edges,
)


def reference_confusion(pred, gt, n):
    """The textbook definition, one pair at a time through bincount."""
    keep = gt != 0
    return np.bincount(n * gt[keep] + pred[keep], minlength=n * n).reshape(n, n)


def reference_iou(conf):
    out = {}
    for c in range(1, conf.shape[0]):
        tp = conf[c, c]
        fn = conf[c, :].sum() - tp
        fp = conf[:, c].sum() - tp
        if conf[c, :].sum() > 0:
            out[c] = tp / (tp + fp + fn)
    return out


def test_hand_built_confusion_and_iou():
    # classes: 0 ignored, 1, 2, 3
    gt = np.array([1, 1, 1, 2, 2, 0, 0, 3, 1])
    pred = np.array([1, 1, 2, 2, 0, 3, 1, 3, 3])
    expected = np.array([
        [0, 0, 0, 0],  # gt 0 is ignored whatever was predicted
        [0, 2, 1, 1],
        [1, 0, 1, 0],  # a prediction of 0 on a labelled point is a miss
        [0, 0, 0, 1],
    ])
    conf = confusion_matrix(pred, gt, 4)
    np.testing.assert_array_equal(conf, expected)
    iou = iou_per_class(conf)
    # class 1: tp 2, fn 2, fp 0 -> 2/4; class 2: tp 1, fn 1, fp 1 -> 1/3; class 3: tp 1, fn 0, fp 1 -> 1/2
    np.testing.assert_allclose(iou[1:], [0.5, 1 / 3, 0.5])
    assert mean_iou(conf) == pytest.approx((0.5 + 1 / 3 + 0.5) / 3)


def test_miou_skips_classes_absent_from_ground_truth():
    # class 2 only predicted (a false positive), never in the ground truth: IoU 0 but not in the mean
    conf = np.array([[0, 0, 0], [0, 3, 1], [0, 0, 0]])
    assert list(present_classes(conf)) == [1]
    assert iou_per_class(conf)[2] == 0.0
    assert mean_iou(conf) == pytest.approx(0.75)
    assert math.isnan(mean_iou(np.zeros((3, 3))))


def test_bins_split_by_range_with_open_last_bin():
    gt = np.array([1, 1, 2, 2, 1])
    pred = np.array([1, 2, 2, 2, 1])
    range_m = np.array([0.0, 9.999, 10.0, 59.0, 500.0])
    conf = binned_confusion(pred, gt, range_m, DEFAULT_EDGES, 3)
    assert conf.shape == (7, 3, 3)
    np.testing.assert_array_equal(conf[0], [[0, 0, 0], [0, 1, 1], [0, 0, 0]])
    np.testing.assert_array_equal(conf[1], [[0, 0, 0], [0, 0, 0], [0, 0, 1]])
    np.testing.assert_array_equal(conf[5], [[0, 0, 0], [0, 0, 0], [0, 0, 1]])
    np.testing.assert_array_equal(conf[6], [[0, 0, 0], [0, 1, 0], [0, 0, 0]])
    assert conf[2:5].sum() == 0
    assert bin_bounds(DEFAULT_EDGES)[0] == (0.0, 10.0)
    assert bin_bounds(DEFAULT_EDGES)[-1] == (60.0, None)


def test_non_finite_ranges_are_ignored():
    conf = binned_confusion(np.array([1, 1]), np.array([1, 1]), np.array([np.nan, 5.0]), (0.0, 10.0), 2)
    assert conf.sum() == 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_data_agrees_with_reference(seed):
    rng = np.random.default_rng(seed)
    n_classes, edges = 20, (0.0, 5.0, 12.5, 40.0)
    acc = MetricsAccumulator(n_classes, edges)
    frames = []
    for _ in range(4):
        n = int(rng.integers(1, 5000))
        gt = rng.integers(0, n_classes, n)
        pred = np.where(rng.random(n) < 0.6, gt, rng.integers(0, n_classes, n))
        range_m = rng.uniform(0, 80, n)
        frames.append((pred, gt, range_m))
        acc.add(pred, gt, range_m)
    pred, gt, range_m = (np.concatenate(a) for a in zip(*frames, strict=True))
    overall = reference_confusion(pred, gt, n_classes)
    np.testing.assert_array_equal(acc.overall, overall)
    got = iou_per_class(acc.overall)
    for c, v in reference_iou(overall).items():
        assert abs(got[c] - v) < 1e-9
    ref = reference_iou(overall)
    assert abs(mean_iou(acc.overall) - sum(ref.values()) / len(ref)) < 1e-9
    upper = (*edges[1:], np.inf)
    for b, (lo, hi) in enumerate(zip(edges, upper, strict=True)):
        inside = (range_m >= lo) & (range_m < hi)
        ref_bin = reference_confusion(pred[inside], gt[inside], n_classes)
        np.testing.assert_array_equal(acc.confusion[b], ref_bin)
        ref_iou = reference_iou(ref_bin)
        assert abs(mean_iou(acc.confusion[b]) - sum(ref_iou.values()) / len(ref_iou)) < 1e-9
        labelled = (inside & (gt != 0)).sum()
        assert abs(acc.shares[b] - labelled / (gt != 0).sum()) < 1e-9
    assert acc.frames == 4


def test_merge_equals_one_accumulator_over_all_frames():
    rng = np.random.default_rng(7)
    whole, left, right = (MetricsAccumulator(5) for _ in range(3))
    for i in range(6):
        pred, gt = rng.integers(0, 5, (2, 300))
        range_m = rng.uniform(0, 90, 300)
        whole.add(pred, gt, range_m)
        (left if i % 2 else right).add(pred, gt, range_m)
    merged = left.merge(right)
    np.testing.assert_array_equal(merged.confusion, whole.confusion)
    assert merged.frames == 6
    assert left.frames == 3  # merge returns a new accumulator
    with pytest.raises(ValueError):
        left.merge(MetricsAccumulator(5, (0.0, 30.0)))


def test_bad_input_raises_input_error():
    with pytest.raises(InputError):
        validate_edges([5, 10])
    with pytest.raises(InputError):
        validate_edges([0, 10, 10])
    with pytest.raises(InputError):
        confusion_matrix(np.array([1, 25]), np.array([1, 1]), 20)
    with pytest.raises(InputError):
        binned_confusion(np.array([1]), np.array([1, 1]), np.array([1.0, 2.0]), DEFAULT_EDGES, 3)


def test_empty_accumulator_has_zero_shares():
    acc = MetricsAccumulator(20)
    assert acc.shares.tolist() == [0.0] * 7
    acc.add(np.zeros(0, int), np.zeros(0, int), np.zeros(0))
    assert acc.overall.sum() == 0
