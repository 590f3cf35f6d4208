"""Per-camera tensors reused from frame to frame. A fresh 5 x 832 x 1984 float32 LiDAR canvas costs its
33 MB in page faults and zeroing on every frame (a six-camera frame allocated about 160 MB); a reused one
costs only undoing last frame's few thousand points. A canvas is reused only while nobody else holds it (a
caller that keeps last frame's ModelInputs, a training batch), so reuse never changes what a caller sees."""

from __future__ import annotations

import sys

import numpy as np

# References to a canvas that only this module holds: the dict entry, the local name, getrefcount's argument.
_OWN_REFERENCES = 3


class CameraCanvases:
    """One camera's LiDAR and RGB tensors (float32, C x h x w), handed out again when their shape repeats."""

    def __init__(self) -> None:
        self._arrays: dict[str, np.ndarray] = {}
        self._lidar_written: np.ndarray | None = None  # flat pixels the last LiDAR canvas holds values at

    def _take(self, key: str, shape: tuple[int, ...]) -> tuple[np.ndarray, bool]:
        array = self._arrays.get(key)
        if array is not None and array.shape == shape and sys.getrefcount(array) <= _OWN_REFERENCES:
            return array, True
        array = np.zeros(shape, dtype=np.float32)
        self._arrays[key] = array
        return array, False

    def lidar(self, channels: int, height: int, width: int, targets: np.ndarray) -> np.ndarray:
        """A zeroed channels x height x width canvas that the caller fills at the flat pixels `targets`
        only."""
        array, reused = self._take("lidar", (channels, height, width))
        if reused and self._lidar_written is not None:
            array.reshape(channels, -1)[:, self._lidar_written] = 0.0
        self._lidar_written = targets
        return array

    def rgb(self, height: int, width: int) -> np.ndarray:
        """A 3 x height x width canvas of any content: camera_tensor writes every pixel of it."""
        return self._take("rgb", (3, height, width))[0]
