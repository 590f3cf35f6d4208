"""The label sets against the facts in shared/reference (SemanticKITTI's yaml, the authors' nuScenes map)."""

import numpy as np
import pytest
import yaml

from epmf_ros.core.labels import (
    CLASS_NAMES,
    LEARNING_MAP,
    NUSCENES_CLASS_COLORS,
    NUSCENES_CLASS_NAMES,
    NUSCENES_LEARNING_MAP,
    NUSCENES_RAW_LABELS,
)
from epmf_ros.evaluation.evaluate import label_lut
from epmf_ros.evaluation.sources import to_training

from .conftest import REPO

REFERENCE = REPO.parent / "shared" / "reference" / "semantic-kitti.yaml"

# AUTHORS-CHECKPOINTS.md section 2, written as training class -> raw lidarseg ids.
NUSCENES_BY_CLASS = {
    "barrier": [9], "bicycle": [14], "bus": [15, 16], "car": [17], "construction_vehicle": [18],
    "motorcycle": [21], "pedestrian": [2, 3, 4, 6], "traffic_cone": [12], "trailer": [22], "truck": [23],
    "driveable_surface": [24], "other_flat": [25], "sidewalk": [26], "terrain": [27], "manmade": [28],
    "vegetation": [30],
}


def test_nuscenes_map_sends_each_raw_category_to_the_authors_class():
    assert len(NUSCENES_RAW_LABELS) == 32 and len(NUSCENES_CLASS_NAMES) == 17
    expected = {raw: 0 for raw in range(32)}
    for name, raws in NUSCENES_BY_CLASS.items():
        expected |= {raw: NUSCENES_CLASS_NAMES.index(name) for raw in raws}
    assert NUSCENES_LEARNING_MAP == expected
    assert len(NUSCENES_CLASS_COLORS) == len(NUSCENES_CLASS_NAMES)


def test_named_label_maps_on_the_command_line():
    raw = np.array([0, 17, 30, 31, 16], np.uint8)
    np.testing.assert_array_equal(to_training(raw, label_lut("nuscenes")), [0, 4, 16, 0, 3])
    np.testing.assert_array_equal(to_training(np.array([10, 252]), label_lut("semantickitti")), [1, 1])


def test_semantic_kitti_map_equals_the_reference_yaml():
    if not REFERENCE.is_file():
        pytest.skip(f"{REFERENCE} not found")
    tree = yaml.safe_load(REFERENCE.read_text())
    assert LEARNING_MAP == {int(k): int(v) for k, v in tree["learning_map"].items()}
    assert CLASS_NAMES == tuple(tree["labels"][tree["learning_map_inv"][i]] for i in range(20))
