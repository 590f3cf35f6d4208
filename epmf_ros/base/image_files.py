"""Image files in and out: H x W x 3 uint8 RGB, whatever OpenCV's BGR order, with one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.input_files import existing_file


def read_image(path: str | Path) -> np.ndarray:
    """A PNG or JPEG file as H x W x 3 uint8 RGB; an InputError when it is missing or not an image."""
    import cv2

    path = existing_file(path, "image file")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"{path}: not an image OpenCV can read")
    return np.ascontiguousarray(bgr[:, :, ::-1])


def write_image(path: str | Path, rgb: np.ndarray, params: list[int] | None = None) -> Path:
    """Write H x W x 3 uint8 RGB as PNG or JPEG (by suffix); an InputError when nothing was written."""
    import cv2

    path = Path(path)
    try:
        ok = cv2.imwrite(str(path), np.ascontiguousarray(rgb[:, :, ::-1]), params or [])
    except cv2.error as error:
        raise InputError(f"{path}: could not be written ({str(error).strip().splitlines()[-1]})") from None
    if not ok or not path.is_file():
        raise InputError(f"{path}: could not be written (an unwritable place, or not a .png or .jpg name?)")
    return path


def pil_build() -> str:
    """Which PIL this process runs, for start-up lines and benchmarks: "Pillow 13.0.0", or "Pillow-SIMD
    12.1.1.post0" where `make simd` put it in Pillow's place (the same `PIL` module; its resize is the one
    the CPU route paints with)."""
    from importlib import metadata

    import PIL

    try:
        metadata.distribution("pillow-simd")
    except metadata.PackageNotFoundError:
        return f"Pillow {PIL.__version__}"
    return f"Pillow-SIMD {PIL.__version__}"
