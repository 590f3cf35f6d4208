"""sensor_msgs/Image and CompressedImage <-> H x W x 3 uint8 RGB, duck-typed like pointcloud.py."""

from __future__ import annotations

import array
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError

# encoding -> (channels, dtype, the R, G, B channels as a slice of the pixel's channels)
ENCODINGS: dict[str, tuple[int, np.dtype, slice]] = {
    "rgb8": (3, np.dtype(np.uint8), slice(0, 3)),
    "bgr8": (3, np.dtype(np.uint8), slice(2, None, -1)),
    "rgba8": (4, np.dtype(np.uint8), slice(0, 3)),
    "bgra8": (4, np.dtype(np.uint8), slice(2, None, -1)),
    "mono8": (1, np.dtype(np.uint8), slice(0, 1)),
    "8UC1": (1, np.dtype(np.uint8), slice(0, 1)),
    "8UC3": (3, np.dtype(np.uint8), slice(2, None, -1)),  # OpenCV's default order
    "mono16": (1, np.dtype(np.uint16), slice(0, 1)),
    "16UC1": (1, np.dtype(np.uint16), slice(0, 1)),
}


def from_image(msg: Any) -> np.ndarray:
    """An Image message to H x W x 3 uint8 RGB: a read-only view of the message's data where the encoding
    allows (rgb8, bgr8, rgba8, bgra8, mono8 without row padding), else a copy; mono16 keeps its high byte."""
    encoding = str(msg.encoding)
    if encoding not in ENCODINGS:
        raise InputError(f"Image encoding {encoding!r} is not supported (supported: {', '.join(ENCODINGS)})")
    channels, dtype, order = ENCODINGS[encoding]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise InputError(f"Image is {width} x {height}")
    row_bytes = width * channels * dtype.itemsize
    if step < row_bytes:
        raise InputError(f"Image step {step} is less than width {width} x {channels * dtype.itemsize} bytes")
    raw = np.frombuffer(msg.data, dtype=np.uint8)
    if len(raw) != step * height:
        raise InputError(f"Image data is {len(raw)} bytes, expected step {step} x height {height}")
    rows = raw.reshape(height, step)[:, :row_bytes]
    if step != row_bytes or dtype.itemsize > 1:
        rows = np.ascontiguousarray(rows)
    pixels = rows.view(dtype.newbyteorder(">" if msg.is_bigendian else "<")).reshape(height, width, channels)
    if dtype.itemsize == 2:
        pixels = (pixels >> 8).astype(np.uint8)
    rgb = pixels[:, :, order]
    return np.broadcast_to(rgb, (height, width, 3)) if channels == 1 else rgb


# Decoded bytes per compressed byte that a real jpeg or png reaches (deflate tops out near 1032:1); a header
# claiming more is a decompression bomb, refused before the decoder allocates for it.
MAX_EXPANSION = 1100
MAX_COMPRESSED_PIXELS = 1 << 26  # 64 MP, whatever the ratio


def compressed_data(msg: Any) -> tuple[np.ndarray, str]:
    """A CompressedImage's bytes (uint8, a view of the message's) and its name for errors, once its header
    is known to be jpeg or png and the size it claims is no decompression bomb: every decoder (CPU or GPU)
    takes its bytes from here, so none allocates for a bomb. InputError otherwise."""
    data = np.frombuffer(msg.data, dtype=np.uint8)
    what = f"CompressedImage ({msg.format or 'no format'})"
    if len(data) == 0:
        raise InputError(f"{what} has no data")
    size = compressed_size(data[:1 << 16].tobytes())
    if size is None:
        raise InputError(f"{what} could not be decoded as jpeg or png (no jpeg or png header)")
    width, height = size
    if width * height * 3 > MAX_EXPANSION * len(data) or width * height > MAX_COMPRESSED_PIXELS:
        raise InputError(f"{what} claims {width} x {height} pixels in {len(data)} bytes: refused")
    return data, what


def from_compressed_image(msg: Any) -> np.ndarray:
    """A CompressedImage (jpeg or png) to H x W x 3 uint8 RGB."""
    import cv2

    data, what = compressed_data(msg)
    # Straight to RGB where OpenCV can (4.10 and later): the same decode, bytes for bytes, without the copy
    # that reverses BGR (about a fifth of a 1600 x 900 jpeg's decode); a distro's older OpenCV reverses.
    rgb = getattr(cv2, "IMREAD_COLOR_RGB", None)
    try:
        decoded = cv2.imdecode(data, cv2.IMREAD_COLOR if rgb is None else rgb)
    except cv2.error:
        decoded = None
    if decoded is None:
        raise InputError(f"{what} could not be decoded as jpeg or png")
    return decoded if rgb is not None else np.ascontiguousarray(decoded[:, :, ::-1])


def compressed_size(head: bytes) -> tuple[int, int] | None:
    """(width, height) from a png's IHDR or a jpeg's frame header, without decoding; None for neither."""
    if head.startswith(b"\x89PNG\r\n\x1a\n") and len(head) >= 24 and head[12:16] == b"IHDR":
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    if not head.startswith(b"\xff\xd8"):
        return None
    at = 2
    while at + 9 <= len(head):  # walk the marker segments to the first start-of-frame
        if head[at] != 0xFF:
            return None
        marker = head[at + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7 or marker == 0xFF:
            at += 1 if marker == 0xFF else 2
            continue
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            return int.from_bytes(head[at + 7:at + 9], "big"), int.from_bytes(head[at + 5:at + 7], "big")
        at += 2 + int.from_bytes(head[at + 2:at + 4], "big")
    return None


def make_image(rgb: np.ndarray, header: Any, encoding: str = "rgb8", typestore: Any = None) -> Any:
    """An Image message (rclpy's, or the rosbags typestore's) from H x W x 3 uint8 RGB."""
    if encoding not in ("rgb8", "bgr8"):
        raise InputError(f"make_image writes rgb8 or bgr8, not {encoding!r}")
    rgb = np.ascontiguousarray(rgb if encoding == "rgb8" else rgb[:, :, ::-1], dtype=np.uint8)
    Image, data = _cls_and_data(typestore, "Image", rgb.tobytes())
    height, width = rgb.shape[:2]
    return Image(header=header, height=height, width=width, encoding=encoding, is_bigendian=0,
                 step=width * 3, data=data)


def make_compressed_image(rgb: np.ndarray, header: Any, fmt: str = "jpeg", typestore: Any = None) -> Any:
    import cv2

    ok, encoded = cv2.imencode(".jpg" if fmt == "jpeg" else ".png", np.ascontiguousarray(rgb[:, :, ::-1]))
    if not ok:
        raise InputError(f"could not encode the image as {fmt}")
    CompressedImage, data = _cls_and_data(typestore, "CompressedImage", encoded.tobytes())
    return CompressedImage(header=header, format=fmt, data=data)


def _cls_and_data(typestore: Any, name: str, data: bytes) -> tuple[Any, Any]:
    if typestore is None:
        import sensor_msgs.msg

        return getattr(sensor_msgs.msg, name), array.array("B", data)
    return typestore.types[f"sensor_msgs/msg/{name}"], np.frombuffer(data, np.uint8)
