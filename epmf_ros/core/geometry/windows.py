"""A view's window under its policy's canvas rule (CropPolicy.canvas): integer arithmetic on the pixels its
points cover, and the largest window a camera can give (what a fixed canvas is sized to)."""

from __future__ import annotations

import numpy as np

from epmf_ros.core.geometry.crop_policy import CropPolicy
from epmf_ros.core.geometry.intrinsics import Intrinsics
from epmf_ros.core.geometry.pixels import CropWindow


def _cover(rows: np.ndarray, cols: np.ndarray, width: int, height: int) -> tuple[int, int, int, int]:
    """[r0, r1) x [c0, c1) covered by the points' pixels; the whole image when there is none."""
    if len(rows):
        return int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1
    return 0, height, 0, width


def _ceil_to(n: int, multiple: int) -> int:
    return -(-n // multiple) * multiple


def crop_window(rows: np.ndarray, cols: np.ndarray, width: int, height: int, policy: CropPolicy
                ) -> CropWindow:
    """The view's window under the policy's canvas rule (see CropPolicy); for `cac`, CAC's cropping: the
    rows and columns covered by projected points, padded to a multiple of the stride (or padded or cut to
    the fixed model size). With no point in view, the bottom of the image."""
    s = policy.stride
    if policy.canvas == "image":
        h, w = _ceil_to(height, s), _ceil_to(width, s)
        return CropWindow(row=-((h - height) // 2), col=-((w - width) // 2), height=h, width=w)
    r0, r1, c0, c1 = _cover(rows, cols, width, height)
    if policy.canvas == "points":
        # The authors' nuScenes canvas: rows padded at the bottom only, columns floor(p / 2) on the left.
        h, w = _ceil_to(r1 - r0, s), _ceil_to(c1 - c0, s)
        return CropWindow(row=r0, col=c0 - (w - (c1 - c0)) // 2, height=h, width=w)
    top_limit = -policy.extend_above
    if policy.size is not None:
        h, w = policy.size
    else:
        h, w = _ceil_to(r1 - r0, s), _ceil_to(c1 - c0, s)
    return CropWindow(
        row=_place(r0, r1, h, top_limit, height),
        col=_place(c0, c1, w, 0, width),
        height=h,
        width=w,
    )


def _place(lo: int, hi: int, size: int, limit_lo: int, limit_hi: int) -> int:
    """Start of a window of `size` centred on [lo, hi), shifted to stay inside [limit_lo, limit_hi) where it
    fits (a window larger than the limits overhangs at the high end)."""
    start = lo + ((hi - lo) - size) // 2
    start = min(start, limit_hi - size)
    return max(start, limit_lo)


def largest_canvas(intrinsics: Intrinsics, policy: CropPolicy) -> tuple[int, int]:
    """The largest window the policy's canvas and keep rules can give in this camera, padded to the stride:
    (height, width). For the `points` canvas under the `sector` rule, the sector's columns (|x / z| <= tan of
    the half-angle through P) and as many rows, the same angle vertically: points beyond that (closer than a
    metre or so, steeply above or below the camera) fall outside it."""
    s = policy.stride
    if policy.size is not None:
        return policy.size
    if policy.canvas == "image":
        return _ceil_to(intrinsics.height, s), _ceil_to(intrinsics.width, s)
    if policy.canvas == "points" and policy.keep == "sector":
        reach = np.tan(np.radians(policy.half_angle))
        P = intrinsics.P
        # +2: truncation can put the edge pixels of [c - f t, c + f t] one further out on either side.
        rows = int(np.ceil(2 * P[1, 1] * reach)) + 2
        cols = int(np.ceil(2 * P[0, 0] * reach)) + 2
        return _ceil_to(rows, s), _ceil_to(cols, s)
    return _ceil_to(intrinsics.height + policy.extend_above, s), _ceil_to(intrinsics.width, s)
