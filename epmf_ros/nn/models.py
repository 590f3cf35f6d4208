"""The networks: EPMF, PMF (its earlier version) and the LiDAR-only baseline, and the inference graph.

Input contract: LiDAR (B, 5, H, W) normalised (d, x, y, z, r), RGB (B, 3, H, W) normalised, H and W
multiples of 32. Training forwards return both streams' logits; softmax gives the probabilities O~ and O of
Eq. (2).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from epmf_ros.core.model_info import MODEL_KINDS, ModelKind
from epmf_ros.nn.camera_decoder import CameraDecoder
from epmf_ros.nn.camera_stream import ResNetEncoder
from epmf_ros.nn.extent import PROBE_SIZE, ExtentMasking
from epmf_ros.nn.lidar_stream import LidarStream
from epmf_ros.nn.presets import LidarStem, NetConfig

STRIDE = 32  # H and W must be multiples of this


class TwoStreamOutput(NamedTuple):
    lidar: torch.Tensor  # (B, S, H, W) logits of the LiDAR stream
    camera: torch.Tensor | None  # (B, S, H, W) logits of the camera stream; None without a camera


class TwoStreamNet(nn.Module):
    """TSNet (Sec. 3.2): camera stream M, LiDAR stream M~ with fusion blocks, camera decoder."""

    def __init__(self, config: NetConfig, variant: str = ModelKind.EPMF) -> None:
        super().__init__()
        self.config = config
        self.kind = ModelKind(variant).value  # a plain string: checkpoints and metadata carry it
        epmf = variant == ModelKind.EPMF
        # PMF's LiDAR stream has no down-sampling before its fusion blocks to move, nor sparse blocks: it
        # keeps stride 1 and its plain contextual blocks.
        input_stride = config.input_stride if epmf else 1
        lidar_stem = config.lidar_stem if epmf else LidarStem.CONTEXT
        self.camera_stream_encoder = ResNetEncoder(config.camera_depth, config.camera_width,
                                                   dropout=config.dropout, stem_stride=input_stride,
                                                   stem_kernel=config.camera_stem_kernel)
        channels = self.camera_stream_encoder.feature_channels
        self.camera_stream_decoder = CameraDecoder(
            channels, config.classes, config.decoder_width,
            lidar_channels=8 * config.lidar_width if epmf else None, input_stride=input_stride)
        self.lidar_stream = LidarStream(config.lidar_channels, config.classes, config.lidar_width,
                                        camera_channels=channels, variant=variant, dropout=config.dropout,
                                        input_stride=input_stride, stem=lidar_stem)

    def forward(self, lidar: torch.Tensor, rgb: torch.Tensor) -> TwoStreamOutput:
        features = self.camera_stream_encoder(rgb)
        lidar_logits, bottleneck = self.lidar_stream(lidar, features)
        camera_logits = self.camera_stream_decoder(
            features, bottleneck if self.camera_stream_decoder.fuses_lidar else None)
        return TwoStreamOutput(lidar_logits, camera_logits)


class LidarOnlyNet(nn.Module):
    """The uni-modal baseline: EPMF's LiDAR stream without fusion blocks."""

    def __init__(self, config: NetConfig) -> None:
        super().__init__()
        self.config = config
        self.kind = ModelKind.LIDAR_ONLY.value
        self.lidar_stream = LidarStream(config.lidar_channels, config.classes, config.lidar_width,
                                        camera_channels=None, variant=ModelKind.EPMF, dropout=config.dropout,
                                        input_stride=config.input_stride, stem=config.lidar_stem)

    def forward(self, lidar: torch.Tensor, rgb: torch.Tensor | None = None) -> TwoStreamOutput:
        return TwoStreamOutput(self.lidar_stream(lidar).logits, None)


def build_model(kind: str, config: NetConfig) -> TwoStreamNet | LidarOnlyNet:
    if kind not in MODEL_KINDS:
        raise ValueError(f"unknown model kind {kind!r} (choose from {', '.join(MODEL_KINDS)})")
    if kind == ModelKind.LIDAR_ONLY:
        return LidarOnlyNet(config)
    return TwoStreamNet(config, variant=kind)


class InferenceNet(nn.Module):
    """The deployed graph (Sec. 3.6): camera encoder and LiDAR stream only; the camera decoder is dropped.

    `forward(lidar, rgb, pixel)` labels the flat input pixels `pixel` (B, N) (row * W + col: where the
    points fell) with the argmax of the LiDAR stream (Eq. (18)) and its confidence, the LiDAR stream's
    maximum softmax probability (in (1/S, 1]); `dense` labels every pixel.

    `fixed_canvas=True`: `forward` also takes `extent` (B, 2) int64, the (height, width) of each view's own
    canvas at the top left of a fixed, larger one (InputContract.fixed_canvas), and labels as the network
    does on that canvas alone (epmf_ros.nn.extent), given that lidar and rgb are zero beyond it (as a
    fixed canvas makes them); None: the whole input.
    """

    def __init__(self, model: TwoStreamNet | LidarOnlyNet, fixed_canvas: bool = False) -> None:
        super().__init__()
        self.kind = model.kind
        self.config = model.config
        # Only references: the decoder's parameters must not count as (or export into) the inference graph.
        self.camera_stream_encoder = getattr(model, "camera_stream_encoder", None)
        self.lidar_stream = model.lidar_stream
        self.masking = None
        if fixed_canvas:
            size = (1, 1, PROBE_SIZE, PROBE_SIZE)
            rgb = None if self.camera_stream_encoder is None else torch.zeros(size).expand(-1, 3, -1, -1)
            probe = (torch.zeros(size).expand(-1, model.config.lidar_channels, -1, -1), rgb,
                     torch.zeros(1, 1, dtype=torch.int64))
            self.masking = ExtentMasking(self, probe)

    def forward(self, lidar: torch.Tensor, rgb: torch.Tensor | None, pixel: torch.Tensor,
                extent: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Labels and confidences (B, N) of the flat pixels `pixel` (B, N) of the LiDAR image."""
        if extent is None:
            return self._labels(lidar, rgb, pixel)
        if self.masking is None:
            raise ValueError("an extent needs an InferenceNet made with fixed_canvas=True")
        with self.masking.active(extent, zero_beyond=(lidar, rgb)):
            return self._labels(lidar, rgb, pixel, extent)

    def _labels(self, lidar: torch.Tensor, rgb: torch.Tensor | None, pixel: torch.Tensor,
                extent: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        camera = None if self.camera_stream_encoder is None else self.camera_stream_encoder(rgb)
        feature = self.lidar_stream.point_features(lidar, pixel, camera, extent)
        # Only the points' pixels are classified: a full map would be mostly empty pixels, and its
        # per-pixel reductions over classes cost ONNX Runtime more than the whole camera encoder.
        classifier = self.lidar_stream.logits
        logits = feature @ classifier.weight.flatten(1).t() + classifier.bias
        top, label = logits.max(dim=-1, keepdim=True)
        # max softmax = 1 / sum(exp(logits - max)): the same number without a Softmax node.
        confidence = torch.exp(logits - top).sum(dim=-1).reciprocal()
        return label[..., 0].to(torch.int32), confidence

    def dense(self, lidar: torch.Tensor, rgb: torch.Tensor | None = None, extent: torch.Tensor | None = None
              ) -> tuple[torch.Tensor, torch.Tensor]:
        """Label and confidence of every pixel, (B, H, W) each."""
        batch, _, height, width = lidar.shape
        pixel = torch.arange(height * width, device=lidar.device).expand(batch, -1)
        label, confidence = self(lidar, rgb, pixel, extent)
        return label.reshape(batch, height, width), confidence.reshape(batch, height, width)


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
