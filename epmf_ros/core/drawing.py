"""Points drawn on an image: the core of `epmf overlay` and of the node's label overlay (no ROS, no
OpenCV)."""

from __future__ import annotations

import numpy as np


def draw_points(
    image: np.ndarray, rows: np.ndarray, cols: np.ndarray, colors: np.ndarray, radius: int = 1
) -> np.ndarray:
    """A copy of the image with a (2 radius + 1)-pixel square per point, far points drawn first."""
    out = image.copy()
    H, W = out.shape[:2]
    for dr in range(-radius, radius + 1):
        for dc in range(-radius, radius + 1):
            r, c = rows + dr, cols + dc
            ok = (r >= 0) & (r < H) & (c >= 0) & (c < W)
            out[r[ok], c[ok]] = colors[ok]
    return out
