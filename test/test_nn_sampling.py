"""Class-aware frame sampling: repeat factors by hand, draws in proportion, the same draws for a seed."""

import numpy as np
import pytest
import torch

from epmf_ros.nn.sampling import Sampling, repeat_factors, weighted_epoch


def test_repeat_factors_hand_computed():
    # 10 items, classes 0 (unlabelled), 1 (in every item), 2 (in 1 item), 3 (in 4 items, once under min_points).
    counts = np.zeros((10, 4), dtype=np.int64)
    counts[:, 0] = 1000
    counts[:, 1] = 500
    counts[0, 2] = 30
    counts[1:5, 3] = [40, 40, 40, 5]  # item 4 holds 5 points of class 3: under min_points 10, not counted
    weights = repeat_factors(counts, Sampling(kind="class_aware", threshold=0.5, power=0.5, min_points=10))
    # f_1 = 1 -> r_1 = 1; f_2 = 0.1 -> r_2 = sqrt(0.5 / 0.1) = 2.236; f_3 = 0.3 -> r_3 = sqrt(0.5 / 0.3) = 1.291.
    expected = np.ones(10)
    expected[0] = (0.5 / 0.1) ** 0.5
    expected[1:4] = (0.5 / 0.3) ** 0.5
    assert weights == pytest.approx(expected)
    # Class 0 never counts, nor a class absent everywhere; threshold 0.1 repeats only class 2.
    assert repeat_factors(counts, Sampling(kind="class_aware", threshold=0.1)) == pytest.approx(
        [1.0] * 10)  # f_2 = 0.1 is not under 0.1: r = 1
    assert repeat_factors(counts, Sampling(kind="class_aware", threshold=0.2))[0] == pytest.approx(2 ** 0.5)


def test_weighted_epochs_draw_in_proportion_and_repeat_for_a_seed():
    weights = np.array([1.0, 1.0, 4.0, 2.0])
    draws = weighted_epoch(weights, 40_000, torch.Generator().manual_seed(5))
    share = np.bincount(np.array(draws) % 4, minlength=4) / 40_000
    assert share == pytest.approx(weights / weights.sum(), abs=0.01)
    again = weighted_epoch(weights, 100, torch.Generator().manual_seed(5))
    assert again == weighted_epoch(weights, 100, torch.Generator().manual_seed(5))
    assert again != weighted_epoch(weights, 100, torch.Generator().manual_seed(6))


def test_repeated_draws_of_an_item_get_their_own_index():
    # Item 1 only (weight 0 elsewhere): its draws are 1, 1 + 3, 1 + 6, ... (the same item, other augmentation).
    assert weighted_epoch(np.array([0.0, 1.0, 0.0]), 4, torch.Generator().manual_seed(0)) == [1, 4, 7, 10]


def test_bad_sampling_settings_are_refused():
    with pytest.raises(ValueError, match="sampling.kind"):
        Sampling(kind="rare_first")
    with pytest.raises(ValueError):
        Sampling(kind="class_aware", threshold=0.0)
