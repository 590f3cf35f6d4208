"""Class-aware frame sampling: training frames that hold rare classes are drawn more often.

Repeat-factor sampling (Gupta et al., LVIS): f_c is the fraction of training items whose view holds class c
(at least `min_points` labelled points of it), r_c = max(1, (threshold / f_c) ** power), and an item's
weight is the largest r_c of the classes it holds (1 for an item with only common classes). Each epoch
draws as many items as the uniform epoch has, with replacement, in proportion to the weights, from a
generator seeded by (seed, epoch): a resumed run draws the same epochs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

SAMPLING_KINDS = ("uniform", "class_aware")


@dataclass(frozen=True)
class Sampling:
    kind: str = "uniform"  # uniform: every item once per pass; class_aware: repeat factors as above
    threshold: float = 0.1  # classes in fewer than this fraction of the items are repeated
    power: float = 0.5  # 0.5: LVIS's square root
    min_points: int = 10  # labelled points of a class an item's view must hold to count as holding it

    def __post_init__(self) -> None:
        if self.kind not in SAMPLING_KINDS:
            raise ValueError(f"sampling.kind {self.kind!r} is not one of {', '.join(SAMPLING_KINDS)}")
        if not 0 < self.threshold <= 1 or self.power < 0 or self.min_points < 1:
            raise ValueError("sampling: expected 0 < threshold <= 1, power >= 0, min_points >= 1")


def repeat_factors(counts: np.ndarray, sampling: Sampling) -> np.ndarray:
    """One weight per item from its (items, classes) labelled-point counts in view; class 0 (unlabelled)
    never counts."""
    present = np.asarray(counts)[:, 1:] >= sampling.min_points
    share = present.mean(axis=0)  # f_c
    with np.errstate(divide="ignore"):
        per_class = np.where(share > 0, np.maximum(1.0, (sampling.threshold / share) ** sampling.power), 1.0)
    return np.where(present, per_class[None, :], 1.0).max(axis=1, initial=1.0)


def weighted_epoch(weights: np.ndarray, length: int, generator: torch.Generator) -> list[int]:
    """The item indices of one epoch: `length` draws in proportion to `weights`, with replacement. The k-th
    draw of item i in the epoch is index i + k * len(weights): the same item (FolderDataset's indices wrap)
    with its own augmentation and crop, which hang on the index."""
    draws = torch.multinomial(torch.as_tensor(weights, dtype=torch.float64), length, replacement=True,
                              generator=generator).numpy()
    seen = np.zeros(len(weights), dtype=np.int64)
    indices = np.empty_like(draws)
    for position, item in enumerate(draws):  # one step per draw of the epoch, not per point
        indices[position] = item + seen[item] * len(weights)
        seen[item] += 1
    return indices.tolist()
