"""Pixel bookkeeping: the u/v convention, explicit windows and the row-major flat pixel.

Pixel coordinates follow OpenCV and CameraInfo: u is the column, v the row, the centre of the top-left
pixel at (0.5, 0.5) being inside pixel (row 0, col 0).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CropWindow:
    """An explicit window in image pixel coordinates; it may reach outside the image (blank there)."""

    row: int
    col: int
    height: int
    width: int

    def as_dict(self) -> dict[str, int]:
        return {"row": self.row, "col": self.col, "height": self.height, "width": self.width}


# Every H x W image here (the LiDAR image, the network's maps, ModelInputs.pixel) is indexed row-major: the
# flat pixel of (row, col) is row * width + col. Both directions work on numpy arrays and torch tensors.
def flat_pixel(rows, cols, width: int):
    """(row, col) -> flat pixel, row * width + col."""
    return rows * width + cols


def unflat_pixel(flat, width: int):
    """Flat pixel -> (row, col), for pixels >= 0."""
    return flat // width, flat % width
