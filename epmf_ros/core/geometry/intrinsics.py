"""What a CameraInfo says (image size, K, D, the distortion model, R and P), and the checks that it can be
used."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from epmf_ros.base.errors import InputError

DISTORTION_MODELS = ("plumb_bob", "rational_polynomial", "equidistant", "none", "")
# The D lengths OpenCV's projectPoints takes (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]]); the fisheye
# model takes k1-k4. An empty D means no distortion, for any model.
D_LENGTHS = {"equidistant": (4,)}
OPENCV_D_LENGTHS = (4, 5, 8, 12, 14)


@dataclass(frozen=True)
class Intrinsics:
    """What a CameraInfo says: image size, K, D, distortion model, rectification R and projection P."""

    width: int
    height: int
    K: np.ndarray  # 3 x 3
    P: np.ndarray  # 3 x 4
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    D: np.ndarray = field(default_factory=lambda: np.zeros(0))
    distortion_model: str = "plumb_bob"

    @classmethod
    def from_k(cls, K: np.ndarray, width: int, height: int) -> Intrinsics:
        """A rectified pinhole camera: P = [K | 0], R = I, no distortion."""
        K = np.asarray(K, dtype=np.float64).reshape(3, 3)
        return cls(width=width, height=height, K=K, P=np.hstack([K, np.zeros((3, 1))]))

    def validate(self, where: str) -> None:
        """Raise InputError, naming `where`, unless the image size is positive and K, R, P have their
        shapes."""
        if self.width <= 0 or self.height <= 0:
            raise InputError(f"{where}: image size {self.width} x {self.height} is not positive")
        if self.P.shape != (3, 4) or self.K.shape != (3, 3) or self.R.shape != (3, 3):
            raise InputError(f"{where}: K must be 3x3, R 3x3 and P 3x4")
        if not (np.all(np.isfinite(self.P)) and np.all(np.isfinite(self.K)) and np.all(np.isfinite(self.R))):
            raise InputError(f"{where}: calibration holds NaN or inf")
        if self.P[0, 0] == 0 or self.P[1, 1] == 0 or self.P[2, 2] == 0:
            raise InputError(f"{where}: projection matrix P has a zero focal length (all-zero CameraInfo?)")
        if self.distortion_model not in DISTORTION_MODELS:
            raise InputError(f"{where}: unknown distortion model {self.distortion_model!r}")
        self._validate_distortion(where)

    def _validate_distortion(self, where: str) -> None:
        """D must be what OpenCV can use for the model: a wrong length would fail (or be misread) at the
        first projection, and a NaN would put every point nowhere."""
        if not np.all(np.isfinite(self.D)):
            raise InputError(f"{where}: D holds NaN or inf")
        lengths = D_LENGTHS.get(self.distortion_model, OPENCV_D_LENGTHS)
        if self.D.size and self.D.size not in lengths:
            model = self.distortion_model or "an empty distortion model"
            allowed = " or ".join(", ".join(map(str, lengths)).rsplit(", ", 1))
            raise InputError(f"{where}: D has {self.D.size} values; {model} takes {allowed}")
