"""JPEG decoded on the GPU through nvImageCodec (nvJPEG), for `input.gpu_decode` with a CUDA session.

Imported only when the key asks for it, and nvImageCodec (`nvidia-nvimgcodec-cu12`, requirements/gpu.txt)
only here, at selection. The same checks as the CPU route come first (msgs.image.compressed_data: the
header, the decompression-bomb bound); png, and a jpeg nvJPEG refuses, go to the CPU decoder. The pixels
are copied back to the host, where the pipeline's views are cut: the win is the decode's CPU time.

nvJPEG's IDCT is not libjpeg's: its pixels may differ from the CPU route's by a level or so, so its label
agreement with the exact route is to be measured on a GPU before it is relied on (README, "On a
GPU": not measured yet).
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.rig_params import CUDA_PROVIDER, TENSORRT_PROVIDER
from epmf_ros.ros.msgs.image import compressed_data, from_compressed_image

JPEG_START = b"\xff\xd8"


class GpuJpegDecoder:
    """A CompressedImage -> H x W x 3 uint8 RGB, jpeg on the GPU, anything else on the CPU. One decoder
    shared by the pool's threads, its calls one at a time (the device serialises them anyway)."""

    def __init__(self, codec: Any, device_id: int) -> None:
        self.decoder = codec.Decoder(device_id=device_id)
        self.lock = threading.Lock()

    def __call__(self, msg: Any) -> np.ndarray:
        data, what = compressed_data(msg)
        if data[:2].tobytes() != JPEG_START:
            return from_compressed_image(msg)
        with self.lock:
            image = self.decoder.decode(data)
            pixels = None if image is None else np.asarray(image.cpu())
        if pixels is None or pixels.ndim != 3 or pixels.shape[2] != 3:
            return from_compressed_image(msg)  # nvJPEG refuses it (a progressive or CMYK jpeg): the CPU's
        if pixels.dtype != np.uint8:
            raise InputError(f"{what}: nvImageCodec gave {pixels.dtype} pixels, expected uint8")
        return np.ascontiguousarray(pixels)


def import_codec() -> Any:
    """nvImageCodec's Python module (a seam for tests: the import is the availability check)."""
    from nvidia import nvimgcodec

    return nvimgcodec


def gpu_decoder(rig: Any, providers: tuple[str, ...] | list[str]) -> tuple[GpuJpegDecoder | None, str]:
    """(decoder, "") where the session runs a CUDA provider and nvImageCodec loads and opens the device;
    else (None, why), in words for the one-line warning."""
    if CUDA_PROVIDER not in providers and TENSORRT_PROVIDER not in providers:
        return None, f"the model runs on {', '.join(providers) or 'no provider'}, not CUDA"
    try:
        codec = import_codec()
    except ImportError as error:
        return None, f"nvImageCodec is not installed ({error}; pip install -r requirements/gpu.txt)"
    device_id = rig.provider_options.get(CUDA_PROVIDER, {}).get("device_id", 0)
    try:
        return GpuJpegDecoder(codec, device_id), ""
    except Exception as error:  # no device, no driver: nvImageCodec's own exception types
        first = str(error).splitlines()[0] if str(error) else type(error).__name__
        return None, f"nvImageCodec could not open GPU {device_id} ({first})"
