"""Image files in and out: H x W x 3 uint8 RGB, whatever OpenCV's BGR order, with one-line errors.

An image file may come from anywhere: its size is read from its header (PNG's IHDR, JPEG's SOF) before it is
decoded, and a file claiming more than `max_pixels` is refused, so a few hundred KB that decode to gigabytes
never get that far.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.input_files import existing_file

# The rig's default `input.max_image_pixels` (core/rig_params.py; base imports nothing of core, and
# test_untrusted_files holds the two equal). Callers with a rig at hand pass `rig.max_image_pixels`.
DEFAULT_MAX_PIXELS = 4096 * 4096


def image_size(path: str | Path, max_pixels: int = DEFAULT_MAX_PIXELS) -> tuple[int, int]:
    """(width, height) of an image file from its header alone; an InputError when the file is missing, is
    not an image or claims more than `max_pixels` pixels (`input.max_image_pixels`)."""
    from PIL import Image, UnidentifiedImageError

    path = existing_file(path, "image file")
    try:
        # PIL checks the claimed size against Image.MAX_IMAGE_PIXELS as it opens: above it a warning (ours
        # below is the check that counts), above twice it an error, which is respected as a second ceiling.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as image:  # reads the header only; nothing is decoded
                width, height = image.size
    except Image.DecompressionBombError:
        ceiling = 2 * (Image.MAX_IMAGE_PIXELS or 0)
        raise InputError(f"{path}: the file claims more than {ceiling} pixels (twice PIL's "
                         f"Image.MAX_IMAGE_PIXELS), more than input.max_image_pixels {max_pixels}; "
                         "refused before decoding") from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as error:
        reason = f"{type(error).__name__}: {str(error).strip()[:80]}"
        raise InputError(f"{path}: not an image ({reason})") from None
    if width * height > max_pixels:
        raise InputError(f"{path}: the file claims {width} x {height} pixels, more than "
                         f"input.max_image_pixels {max_pixels}; refused before decoding")
    return width, height


def read_image(path: str | Path, max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
    """A PNG or JPEG file as H x W x 3 uint8 RGB; an InputError when it is missing, not an image or larger
    than `max_pixels` (measured from its header before decoding: `image_size`)."""
    import cv2

    path = Path(path)
    image_size(path, max_pixels)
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
