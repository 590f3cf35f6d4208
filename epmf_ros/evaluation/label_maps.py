"""Raw label ids to training ids: the one reader of `--label-map` (a named map, `identity` or a YAML file)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from epmf_ros.base.errors import InputError
from epmf_ros.core.labels import LEARNING_MAPS, learning_lut


def label_lut(spec: str | None) -> np.ndarray:
    """Raw label id (lower 16 bits) -> training id: SemanticKITTI's learning map by default, a named map
    (`semantickitti`, `nuscenes`), `identity`, or a YAML file with a `learning_map` (semantic-kitti.yaml) or
    a plain {raw: training} mapping."""
    if spec is None:
        return learning_lut()
    if spec in LEARNING_MAPS:
        return learning_lut(LEARNING_MAPS[spec])
    if spec == "identity":
        return np.arange(1 << 16, dtype=np.uint16)
    path = Path(spec)
    if not path.is_file():
        raise InputError(f"label map {spec}: no such file")
    try:
        tree = yaml.safe_load(path.read_text())
        mapping = tree.get("learning_map", tree) if isinstance(tree, dict) else None
        mapping = {int(raw): int(train) for raw, train in mapping.items()}
    except (yaml.YAMLError, AttributeError, TypeError, ValueError) as error:
        raise InputError(f"label map {spec}: expected a mapping of raw ids to training ids ({error})") from None
    if any(not 0 <= raw < 1 << 16 or train < 0 for raw, train in mapping.items()):
        raise InputError(f"label map {spec}: raw ids must be in [0, 65536) and training ids non-negative")
    return learning_lut(mapping)
