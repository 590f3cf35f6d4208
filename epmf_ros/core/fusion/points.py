"""The cloud as every camera's view reads it: its shape checked, and the points that are no measurement
found once per frame (they stay index-aligned, labelled 0, in no view)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.geometry import Scratch, xyz_float64

# A coordinate beyond this is no LiDAR return but a corrupt value (1e37 m squared overflows float32).
MAX_COORDINATE_M = 1e5


def validate_points(points: np.ndarray) -> np.ndarray:
    """The cloud as N x 4 float32 (x, y, z, intensity; the columns beyond the fourth dropped), contiguous:
    the array itself where it already is, else a copy. InputError unless it is N x 4 or wider. Only the
    shape is checked: rows that are no measurement come back as they came (usable_points finds them,
    checked_cloud zeroes them out of every view)."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] < 4:
        raise InputError(f"points must be N x 4 (x, y, z, intensity), got shape {points.shape}")
    return np.ascontiguousarray(points[:, :4], dtype=np.float32)


def usable_points(points: np.ndarray) -> np.ndarray | None:
    """Per point, whether it is a measurement: finite, coordinates within MAX_COORDINATE_M. None when every
    point is (the usual case, decided in one pass). Other points stay index-aligned, labelled 0."""
    xyz = points[:, :3]
    # A whole-array minimum and maximum (a per-column reduction over axis 0 was 4x slower): NaN fails every
    # comparison and infinities exceed the limits, so the slow path then finds the rows. First over all four
    # columns, contiguous (20x faster than over the x, y, z view): intensities within the limits too, the
    # usual case, settle it.
    limit = MAX_COORDINATE_M
    with np.errstate(invalid="ignore"):
        if len(points) == 0 or (points.min() >= -limit and points.max() <= limit):
            return None
        if xyz.min() >= -limit and xyz.max() <= limit and np.isfinite(points[:, 3]).all():
            return None
        return np.isfinite(points).all(axis=1) & (np.abs(points[:, :3]) <= limit).all(axis=1)


class Cloud(NamedTuple):
    """A frame's points checked once for all its cameras (checked_cloud)."""

    points: np.ndarray  # N x 4 float32; the rows that are no measurement zeroed (they stay index-aligned)
    usable: np.ndarray | None  # N bool, the rows that are measurements (usable_points); None: every row
    xyz64: np.ndarray  # N x 3 float64: x, y, z of `points` exactly, converted once for every camera


def checked_cloud(points: np.ndarray, scratch: Scratch | None = None) -> Cloud:
    """The validated points (validate_points) scanned for usability once, a copy with the unusable rows
    zeroed where there are any (no view keeps them), and their x, y, z as float64 (into `scratch`'s
    memory if given)."""
    usable = usable_points(points)
    if usable is not None:
        points = np.where(usable[:, None], points, np.float32(0.0))
    out = None if scratch is None else scratch.array("xyz", len(points))
    return Cloud(points, usable, xyz_float64(points, out=out))
