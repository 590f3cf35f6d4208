"""The label sets the package knows: raw ids, training classes, learning maps and palettes.

SemanticKITTI: facts from semantic-kitti.yaml (the SemanticKITTI API's class definition). nuScenes-lidarseg:
the devkit's 32 raw categories, mapped by name to the 16 classes of the lidarseg benchmark as the EPMF
authors' loader does (shared/reference/AUTHORS-CHECKPOINTS.md, section 2), with the devkit's colours.
In both, training id 0 is "unlabeled" / "ignore" and is ignored by losses and metrics.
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

# semantic-kitti.yaml's learning_map_inv: the raw id a training id is written back as (`epmf segment
# --format label`), so the SemanticKITTI API and its tools read predictions as they read ground truth.
LEARNING_MAP_INV: dict[int, int] = {
    0: 0, 1: 10, 2: 11, 3: 15, 4: 18, 5: 20, 6: 30, 7: 31, 8: 32, 9: 40, 10: 44, 11: 48, 12: 49, 13: 50,
    14: 51, 15: 70, 16: 71, 17: 72, 18: 80, 19: 81,
}


def inverse_learning_lut(classes: tuple[str, ...]) -> np.ndarray | None:
    """Training id of a model with these class names -> SemanticKITTI raw id (uint32), matched by name
    through LEARNING_MAP_INV; None when a class is not one of SemanticKITTI's 20."""
    by_name = {name: LEARNING_MAP_INV[train] for train, name in enumerate(CLASS_NAMES)}
    if not all(name in by_name for name in classes):
        return None
    return np.array([by_name[name] for name in classes], dtype=np.uint32)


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


NUSCENES_RAW_LABELS: dict[int, str] = {
    0: "noise", 1: "animal", 2: "human.pedestrian.adult", 3: "human.pedestrian.child",
    4: "human.pedestrian.construction_worker", 5: "human.pedestrian.personal_mobility",
    6: "human.pedestrian.police_officer", 7: "human.pedestrian.stroller", 8: "human.pedestrian.wheelchair",
    9: "movable_object.barrier", 10: "movable_object.debris", 11: "movable_object.pushable_pullable",
    12: "movable_object.trafficcone", 13: "static_object.bicycle_rack", 14: "vehicle.bicycle",
    15: "vehicle.bus.bendy", 16: "vehicle.bus.rigid", 17: "vehicle.car", 18: "vehicle.construction",
    19: "vehicle.emergency.ambulance", 20: "vehicle.emergency.police", 21: "vehicle.motorcycle",
    22: "vehicle.trailer", 23: "vehicle.truck", 24: "flat.driveable_surface", 25: "flat.other",
    26: "flat.sidewalk", 27: "flat.terrain", 28: "static.manmade", 29: "static.other",
    30: "static.vegetation", 31: "vehicle.ego",
}

NUSCENES_CLASS_NAMES: tuple[str, ...] = (
    "ignore", "barrier", "bicycle", "bus", "car", "construction_vehicle", "motorcycle", "pedestrian",
    "traffic_cone", "trailer", "truck", "driveable_surface", "other_flat", "sidewalk", "terrain",
    "manmade", "vegetation",
)

# Raw ids not listed (noise, animal, personal mobility, stroller, wheelchair, debris, pushable, bicycle rack,
# emergency vehicles, static.other, ego) are ignored.
NUSCENES_LEARNING_MAP: dict[int, int] = {
    raw: 0 for raw in NUSCENES_RAW_LABELS
} | {
    9: 1, 14: 2, 15: 3, 16: 3, 17: 4, 18: 5, 21: 6, 2: 7, 3: 7, 4: 7, 6: 7, 12: 8, 22: 9, 23: 10,
    24: 11, 25: 12, 26: 13, 27: 14, 28: 15, 30: 16,
}

# RGB of each training class: the devkit's colour of its (main) fine category.
NUSCENES_CLASS_COLORS: tuple[tuple[int, int, int], ...] = (
    (0, 0, 0), (112, 128, 144), (220, 20, 60), (255, 127, 80), (255, 158, 0), (233, 150, 70),
    (255, 61, 99), (0, 0, 230), (47, 79, 79), (255, 140, 0), (255, 99, 71), (0, 207, 191),
    (175, 0, 75), (75, 0, 75), (112, 180, 60), (222, 184, 135), (0, 175, 0),
)

# The raw-to-training maps a command line may name (`--label-map semantickitti|nuscenes`).
LEARNING_MAPS: dict[str, dict[int, int]] = {
    "semantickitti": LEARNING_MAP,
    "nuscenes": NUSCENES_LEARNING_MAP,
}
