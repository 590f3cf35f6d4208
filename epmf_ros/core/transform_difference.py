"""How far apart two rigid transforms are, in the units a calibration is judged by: metres and degrees.

One comparison for every pair of sources of one extrinsic (a rig file against a dataset's calibration,
against the vehicle's TF tree), so each says "differs" by the same measure.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

METRES = 0.01  # a calibration tool's own repeatability is about this; more is another calibration
DEGREES = 0.1


class TransformDifference(NamedTuple):
    metres: float  # distance between the two translations
    degrees: float  # angle of the rotation that takes one rotation onto the other

    def exceeds(self, metres: float = METRES, degrees: float = DEGREES) -> bool:
        return self.metres > metres or self.degrees > degrees

    def __str__(self) -> str:
        return f"{self.metres:.3f} m, {self.degrees:.2f} deg"


def transform_difference(a: np.ndarray, b: np.ndarray) -> TransformDifference:
    """a, b: 4 x 4 rigid transforms between the same two frames."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    metres = float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
    cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
    return TransformDifference(metres, float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))))
