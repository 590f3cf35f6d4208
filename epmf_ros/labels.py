"""The SemanticKITTI label set: raw ids, the 20 training classes, the learning map and the palette.

Facts from semantic-kitti.yaml (the SemanticKITTI API's class definition); training id 0 is "unlabeled"
and is ignored by losses and metrics.
"""

from __future__ import annotations

import numpy as np

RAW_LABELS: dict[int, str] = {
    0: "unlabeled", 1: "outlier", 10: "car", 11: "bicycle", 13: "bus", 15: "motorcycle",
    16: "on-rails", 18: "truck", 20: "other-vehicle", 30: "person", 31: "bicyclist",
    32: "motorcyclist", 40: "road", 44: "parking", 48: "sidewalk", 49: "other-ground",
    50: "building", 51: "fence", 52: "other-structure", 60: "lane-marking", 70: "vegetation",
    71: "trunk", 72: "terrain", 80: "pole", 81: "traffic-sign", 99: "other-object",
    252: "moving-car", 253: "moving-bicyclist", 254: "moving-person", 255: "moving-motorcyclist",
    256: "moving-on-rails", 257: "moving-bus", 258: "moving-truck", 259: "moving-other-vehicle",
}

LEARNING_MAP: dict[int, int] = {
    0: 0, 1: 0, 10: 1, 11: 2, 13: 5, 15: 3, 16: 5, 18: 4, 20: 5, 30: 6, 31: 7, 32: 8, 40: 9,
    44: 10, 48: 11, 49: 12, 50: 13, 51: 14, 52: 0, 60: 9, 70: 15, 71: 16, 72: 17, 80: 18, 81: 19,
    99: 0, 252: 1, 253: 7, 254: 6, 255: 8, 256: 5, 257: 5, 258: 4, 259: 5,
}

CLASS_NAMES: tuple[str, ...] = (
    "unlabeled", "car", "bicycle", "motorcycle", "truck", "other-vehicle", "person", "bicyclist",
    "motorcyclist", "road", "parking", "sidewalk", "other-ground", "building", "fence", "vegetation",
    "trunk", "terrain", "pole", "traffic-sign",
)

# RGB (semantic-kitti.yaml stores BGR) of each training class, through learning_map_inv.
CLASS_COLORS: tuple[tuple[int, int, int], ...] = (
    (0, 0, 0), (100, 150, 245), (100, 230, 245), (30, 60, 150), (80, 30, 180), (0, 0, 255),
    (255, 30, 30), (255, 40, 200), (150, 30, 90), (255, 0, 255), (255, 150, 255), (75, 0, 75),
    (175, 0, 75), (255, 200, 0), (255, 120, 50), (0, 175, 0), (135, 60, 0), (150, 240, 80),
    (255, 240, 150), (255, 0, 0),
)

RAW_ID = {name: raw for raw, name in RAW_LABELS.items()}


def learning_lut(mapping: dict[int, int] | None = None) -> np.ndarray:
    """A lookup table from raw label id (lower 16 bits) to training id; unknown ids map to 0."""
    mapping = LEARNING_MAP if mapping is None else mapping
    lut = np.zeros(1 << 16, dtype=np.uint16)
    for raw, train in mapping.items():
        lut[raw] = train
    return lut


def to_training_ids(raw: np.ndarray, mapping: dict[int, int] | None = None) -> np.ndarray:
    """Raw SemanticKITTI labels (uint32 with the instance id in the upper 16 bits) to training ids."""
    return learning_lut(mapping)[np.asarray(raw).astype(np.uint32) & 0xFFFF]
