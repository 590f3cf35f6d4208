"""Confusion matrices, IoU and mIoU, overall and per distance bin (the paper's Sec. 4.4).

Rows of a confusion matrix are ground truth, columns are predictions, both training ids. Ground truth 0
("unlabeled") is ignored; a prediction of 0 on a labelled point is a miss of that point's class. mIoU
averages the classes 1..C-1 present in the ground truth counted (a bin's mIoU: that bin's ground truth),
so a class a scene never shows neither helps nor hurts. Values here are fractions in [0, 1]; the report
prints percent, like the paper.

The EPMF authors' metric (`score="authors"`, their pc_processor/metrics/iou_eval.py) differs twice:
predictions of 0 are dropped as well as ground truth 0, and mIoU is the mean over every class 1..C-1, a
class absent from both ground truth and predictions counting 0. On a full validation set the two agree
unless the model predicts 0; on a few frames the authors' is lower.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from epmf_ros.base.errors import InputError

# Lower edges of the paper's distance bins (m): 0-10, 10-20, ..., 50-60 and the open bin 60+.
DEFAULT_EDGES: tuple[float, ...] = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0)


def validate_edges(edges: tuple[float, ...] | list[float]) -> tuple[float, ...]:
    """Lower bin edges: start at 0 (every range falls in a bin) and strictly increase; the last bin is
    open."""
    edges = tuple(float(e) for e in edges)
    if not edges or edges[0] != 0.0:
        raise InputError(f"distance bin edges must start at 0, got {list(edges)}")
    if any(b <= a for a, b in zip(edges, edges[1:], strict=False)):
        raise InputError(f"distance bin edges must strictly increase, got {list(edges)}")
    return edges


def bin_bounds(edges: tuple[float, ...]) -> list[tuple[float, float | None]]:
    """(lo, hi) of each bin; hi None for the last, open bin."""
    return [(lo, hi) for lo, hi in zip(edges, (*edges[1:], None), strict=True)]


def _check_labels(labels: np.ndarray, n_classes: int, what: str) -> np.ndarray:
    labels = np.asarray(labels).reshape(-1)
    if labels.size and (labels.min() < 0 or labels.max() >= n_classes):
        raise InputError(f"{what} labels must be training ids in [0, {n_classes}), "
                         f"got {labels.min()}..{labels.max()}")
    return labels.astype(np.int64, copy=False)


def confusion_matrix(pred: np.ndarray, gt: np.ndarray, n_classes: int) -> np.ndarray:
    """C x C int64 counts, rows ground truth, columns prediction; ground truth 0 ignored."""
    return binned_confusion(pred, gt, np.zeros(np.asarray(gt).size), (0.0,), n_classes)[0]


def binned_confusion(
    pred: np.ndarray, gt: np.ndarray, range_m: np.ndarray, edges: tuple[float, ...], n_classes: int
) -> np.ndarray:
    """B x C x C confusion matrices, one per distance bin, from one bincount over (bin, gt, pred).
    Points with ground truth 0 or a non-finite range are ignored."""
    pred = _check_labels(pred, n_classes, "predicted")
    gt = _check_labels(gt, n_classes, "ground-truth")
    range_m = np.asarray(range_m, dtype=np.float64).reshape(-1)
    if not pred.size == gt.size == range_m.size:
        raise InputError("pred, gt and range_m must be index-aligned, "
                         f"got {pred.size}, {gt.size}, {range_m.size}")
    n_bins = len(edges)
    keep = (gt != 0) & np.isfinite(range_m)
    bins = np.searchsorted(np.asarray(edges), range_m[keep], side="right") - 1
    flat = (bins * n_classes + gt[keep]) * n_classes + pred[keep]
    counts = np.bincount(flat, minlength=n_bins * n_classes * n_classes)
    return counts.reshape(n_bins, n_classes, n_classes)


def iou_per_class(confusion: np.ndarray) -> np.ndarray:
    """IoU = TP / (TP + FP + FN) per class; NaN where a class is neither in the ground truth nor predicted."""
    confusion = np.asarray(confusion, dtype=np.float64)
    tp = np.diag(confusion)
    union = confusion.sum(axis=0) + confusion.sum(axis=1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, tp / np.where(union > 0, union, 1.0), np.nan)


def present_classes(confusion: np.ndarray) -> np.ndarray:
    """Training ids 1..C-1 that occur in the ground truth of this confusion matrix."""
    present = np.asarray(confusion).sum(axis=1) > 0
    present[0] = False
    return np.flatnonzero(present)


def mean_iou(confusion: np.ndarray) -> float:
    """mIoU over the classes present in the ground truth; NaN when no labelled point was counted."""
    classes = present_classes(confusion)
    if classes.size == 0:
        return float("nan")
    return float(iou_per_class(confusion)[classes].mean())


SCORES = ("ours", "authors")
SCORE_DEFINITIONS = {
    "ours": "ground truth 0 ignored, a prediction of 0 a miss; "
            "mIoU over the classes present in the ground truth",
    "authors": "the EPMF authors' metric: ground truth 0 and predictions of 0 both dropped; mIoU over every "
               "class 1..C-1, an absent class counting 0",
}


def authors_iou(confusion: np.ndarray) -> np.ndarray:
    """IoU per class with predictions of 0 dropped, and 0 (not NaN) where a class has no union."""
    confusion = np.array(confusion, dtype=np.float64)
    confusion[0, :] = 0
    confusion[:, 0] = 0
    tp = np.diag(confusion)
    union = confusion.sum(axis=0) + confusion.sum(axis=1) - tp
    return np.divide(tp, union, out=np.zeros_like(tp), where=union > 0)


def scored_iou(confusion: np.ndarray, score: str = "ours") -> tuple[np.ndarray, np.ndarray]:
    """(IoU per class, the classes mIoU averages) under a score of SCORES."""
    if score == "authors":
        return authors_iou(confusion), np.arange(1, np.asarray(confusion).shape[0])
    if score != "ours":
        raise InputError(f"unknown score {score!r} (choose from {', '.join(SCORES)})")
    return iou_per_class(confusion), present_classes(confusion)


@dataclass
class MetricsAccumulator:
    """Per-bin confusion matrices summed over frames; accumulators of different workers merge by addition."""

    n_classes: int
    edges: tuple[float, ...] = DEFAULT_EDGES
    confusion: np.ndarray = field(default=None)  # B x C x C int64
    frames: int = 0

    def __post_init__(self) -> None:
        self.edges = validate_edges(self.edges)
        if self.confusion is None:
            self.confusion = np.zeros((len(self.edges), self.n_classes, self.n_classes), dtype=np.int64)

    def add(self, pred: np.ndarray, gt: np.ndarray, range_m: np.ndarray) -> None:
        """Count one frame: predicted and ground-truth training ids and the range (m) of each point."""
        self.confusion += binned_confusion(pred, gt, range_m, self.edges, self.n_classes)
        self.frames += 1

    def merge(self, other: MetricsAccumulator) -> MetricsAccumulator:
        """The sum of two accumulators (e.g. of two workers); neither is changed."""
        if other.n_classes != self.n_classes or other.edges != self.edges:
            raise ValueError("cannot merge accumulators with different classes or distance bins")
        return MetricsAccumulator(self.n_classes, self.edges, self.confusion + other.confusion,
                                  self.frames + other.frames)

    @property
    def overall(self) -> np.ndarray:
        """C x C over all bins (the bins cover every range, so this is the whole run)."""
        return self.confusion.sum(axis=0)

    @property
    def bin_points(self) -> np.ndarray:
        """Labelled points counted in each bin."""
        return self.confusion.sum(axis=(1, 2))

    @property
    def shares(self) -> np.ndarray:
        """Each bin's fraction of the labelled points (zeros when none were counted)."""
        points = self.bin_points
        total = points.sum()
        return points / total if total else np.zeros(len(points))
