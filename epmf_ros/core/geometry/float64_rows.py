"""Whole-cloud float64 rows: x, y, z as float64 (the authors' precision), scratch memory reused for them,
and row products that round the same for one row as for many."""

from __future__ import annotations

import numpy as np


class Scratch:
    """k x 3 float64 arrays reused from frame to frame for the whole-cloud steps (x, y, z as float64 and their
    projection): a fresh 120,000 x 3 one is 2.9 MB of page faults each time, 0.4-0.7 ms of a 4 ms KITTI
    frame. Whatever a step returns is a copy (gathers of the points it keeps), never one of these."""

    def __init__(self) -> None:
        self._arrays: dict[str, np.ndarray] = {}

    def array(self, name: str, rows: int) -> np.ndarray:
        """A rows x 3 float64 array of any content, the same memory as last time where it fits."""
        array = self._arrays.get(name)
        if array is None or len(array) < rows:
            array = self._arrays[name] = np.empty((rows, 3))
        return array[:rows]


def xyz_float64(points: np.ndarray, index: np.ndarray | None = None, out: np.ndarray | None = None
                ) -> np.ndarray:
    """x, y, z of the points (rows `index`, else all) as a contiguous k x 3 float64 array (`out`, else a
    fresh one), the exact values of the float32 ones. Column by column: numpy copies an N x 3 block with a
    loop per 3-value row, 4x slower."""
    rows = points if index is None else points.take(index, axis=0)
    out = np.empty((len(rows), 3)) if out is None else out
    for c in range(3):
        out[:, c] = rows[:, c]
    return out


def row_products(rows: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """rows @ matrix (k x 3 float64 by 3 x m or 3), each row's result bit for bit what it is in a product of
    many rows: numpy hands a one-row product to BLAS's dot or gemv, which round differently from the gemm
    (gemv with a matrix) of a whole cloud, so one row goes in twice."""
    if len(rows) != 1:
        return rows @ matrix
    return (np.concatenate([rows, rows]) @ matrix)[:1]
