"""Cross-modal alignment and cropping (CAC, Sec. 3.1): the points a view keeps, their pixels under the
policy's rounding, in window coordinates, and the window (placed into a fixed canvas where the policy has
one)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from epmf_ros.core.geometry.crop_policy import CropPolicy
from epmf_ros.core.geometry.keep_rules import fov_mask
from epmf_ros.core.geometry.pixels import CropWindow
from epmf_ros.core.geometry.projection import Projection, ViewPoints
from epmf_ros.core.geometry.windows import _cover, crop_window


@dataclass(frozen=True)
class ViewGeometry:
    """The points one camera keeps after CAC, their pixels in window coordinates, and the window."""

    index: np.ndarray  # indices into the cloud, ascending
    rows: np.ndarray
    cols: np.ndarray
    window: CropWindow
    content: CropWindow | None = None  # the part of the window showing the image; None: all of it
    outside: int = 0  # kept points beyond the policy's fixed canvas (dropped: a calibration that changed?)
    # (height, width) of the view's own canvas at the top left of a fixed one; None: the whole window.
    extent: tuple[int, int] | None = None


def place_in_canvas(geometry: ViewGeometry, size: tuple[int, int]) -> tuple[ViewGeometry, int]:
    """The view's window grown (or cut) to `size` at its origin, image content only where the window was;
    the points beyond `size` dropped. Returns the placed view, whose `extent` is the window's part inside
    `size`, and how many points were dropped."""
    window = geometry.window
    placed = CropWindow(row=window.row, col=window.col, height=size[0], width=size[1])
    shown = geometry.content or window
    r0, c0 = max(shown.row, placed.row), max(shown.col, placed.col)
    r1 = min(shown.row + shown.height, placed.row + placed.height)
    c1 = min(shown.col + shown.width, placed.col + placed.width)
    content = CropWindow(row=r0, col=c0, height=max(r1 - r0, 0), width=max(c1 - c0, 0))
    inside = (geometry.rows < size[0]) & (geometry.cols < size[1])
    dropped = int(len(inside) - inside.sum())
    index, rows, cols = geometry.index, geometry.rows, geometry.cols
    if dropped:
        index, rows, cols = index[inside], rows[inside], cols[inside]
    extent = (min(window.height, size[0]), min(window.width, size[1]))
    placed_view = ViewGeometry(index=index, rows=rows, cols=cols, window=placed, content=content,
                               extent=extent)
    return placed_view, dropped


def cac(projection: Projection, width: int, height: int, policy: CropPolicy, keep: np.ndarray | None = None
        ) -> ViewGeometry:
    """Cross-modal alignment and cropping (Sec. 3.1): keep the points in the camera's view (`keep`, else
    those in the image) and the window they cover. A fixed-size window smaller than that cover drops the
    points it cuts off."""
    index = np.flatnonzero(fov_mask(projection, width, height, policy.extend_above) if keep is None else keep)
    return crop(ViewPoints(index, projection.u[index], projection.v[index]), width, height, policy)


def crop(kept: ViewPoints, width: int, height: int, policy: CropPolicy) -> ViewGeometry:
    """CAC's cropping of the points a view keeps: their pixels under the policy's rounding, the window they
    cover (the policy's canvas) and their rows and columns in it; the points outside a fixed-size window
    dropped."""
    index = kept.index
    round_down = np.trunc if policy.rounding == "trunc" else np.floor
    v = round_down(kept.v).astype(np.int64)
    u = round_down(kept.u).astype(np.int64)
    window = crop_window(v, u, width, height, policy)
    content = None
    if policy.canvas == "points":
        r0, r1, c0, c1 = _cover(v, u, width, height)
        content = CropWindow(row=r0, col=c0, height=r1 - r0, width=c1 - c0)
    rows, cols = v - window.row, u - window.col
    inside = (rows >= 0) & (rows < window.height) & (cols >= 0) & (cols < window.width)
    if not inside.all():
        index, rows, cols = index[inside], rows[inside], cols[inside]
    geometry = ViewGeometry(index=index, rows=rows, cols=cols, window=window, content=content)
    if policy.fixed_canvas is None:
        return geometry
    placed, dropped = place_in_canvas(geometry, policy.fixed_canvas)
    return replace(placed, outside=dropped)
