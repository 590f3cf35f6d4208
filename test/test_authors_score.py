"""`epmf eval --score authors`: the EPMF authors' metric beside ours, by hand on a small confusion."""

from __future__ import annotations

import json

import numpy as np
import pytest

from epmf_ros.core.metrics import MetricsAccumulator, authors_iou, confusion_matrix, scored_iou
from epmf_ros.evaluation.report import write_report

# Classes 0 (ignore) .. 3. Points: (gt, pred) = (1, 1), (1, 0), (2, 2), (2, 1), (0, 3).
GT = np.array([1, 1, 2, 2, 0])
PRED = np.array([1, 0, 2, 1, 3])


def test_authors_metric_drops_predictions_of_0_and_counts_absent_classes_0():
    confusion = confusion_matrix(PRED, GT, 4)
    iou, classes = scored_iou(confusion, "authors")
    # (1, 0) dropped: class 1 has tp 1, fp 1 (the (2, 1) point); class 2 tp 1, fn 1; class 3 absent.
    assert iou[1:].tolist() == [0.5, 0.5, 0.0] and classes.tolist() == [1, 2, 3]
    assert iou[classes].mean() == pytest.approx(1 / 3)
    ours, present = scored_iou(confusion, "ours")
    # Ours: (1, 0) is a miss of class 1 (1 / 3); only classes 1 and 2 are in the ground truth.
    assert ours[1] == pytest.approx(1 / 3) and ours[2] == 0.5 and present.tolist() == [1, 2]
    assert np.array_equal(authors_iou(confusion), iou)


def test_report_says_which_score_it_used(tmp_path):
    acc = MetricsAccumulator(4)
    acc.add(PRED, GT, np.array([5.0, 5.0, 15.0, 15.0, 5.0]))
    names = ("ignore", "a", "b", "c")
    for score, miou in (("ours", 100 * 5 / 12), ("authors", 100 / 3)):
        report = write_report(tmp_path / score, {"m": acc}, names, ["x"], score)
        saved = json.loads((tmp_path / score / "report.json").read_text())
        assert saved["score"] == score and saved["classes"] == list(names)
        assert saved["models"]["m"]["overall"]["miou"] == pytest.approx(miou)
        assert f"Score: **{score}**" in (tmp_path / score / "report.md").read_text()
        assert report == saved
    assert set(saved["models"]["m"]["overall"]["iou"]) == {"a", "b", "c"}  # authors: every class, absent ones 0


def test_eval_scores_in_the_models_class_set_and_refuses_models_that_disagree():
    from types import SimpleNamespace

    from epmf_ros.base.errors import InputError
    from epmf_ros.core.labels import CLASS_NAMES, NUSCENES_CLASS_NAMES
    from epmf_ros.core.rig import load_rig
    from epmf_ros.evaluation.evaluate import common_classes

    from .conftest import CONFIG

    rig = load_rig(CONFIG / "nuscenes.yaml")  # names no classes: the model's are used
    assert not rig.classes_given and rig.classes == CLASS_NAMES
    nuscenes = SimpleNamespace(classes=NUSCENES_CLASS_NAMES)
    assert common_classes({"a.onnx": nuscenes, "b.onnx": nuscenes}, rig) == NUSCENES_CLASS_NAMES
    assert common_classes({}, rig) == CLASS_NAMES  # recorded labels only: the rig's
    with pytest.raises(InputError, match="different class sets"):
        common_classes({"a.onnx": nuscenes, "b.onnx": SimpleNamespace(classes=CLASS_NAMES)}, rig)
