"""The camera stream's decoder: used in training only, for the camera prediction the perception-aware
losses compare with the LiDAR stream's (Sec. 3.3); inference drops it (Sec. 3.6)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from epmf_ros.nn.blocks import ASPP, conv_act_bn


def _up_stage(in_channels: int, out_channels: int, kernel_size: int = 3) -> nn.Sequential:
    """Conv-act-BN then bilinear up-sampling by 2."""
    return nn.Sequential(*conv_act_bn(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
                         nn.Upsample(scale_factor=2, mode="bilinear"))


class CameraDecoder(nn.Module):
    """Four up stages with skips to the encoder's features, then a 3x3 classifier at input resolution (at
    half of it, then bilinear up-sampling, after a stride-2 stem).

    EPMF ("fusing high-level LiDAR features", Sec. 3.6) first runs ASPP on the last camera feature and
    concatenates the LiDAR stream's bottleneck feature, up-sampled by PixelShuffle from 1/32 to 1/16;
    PMF's decoder (`lidar_channels=None`) starts from the last camera feature alone.
    """

    def __init__(self, feature_channels: Sequence[int], classes: int, width: int,
                 lidar_channels: int | None = None, input_stride: int = 1) -> None:
        super().__init__()
        self.input_stride = input_stride  # the encoder's first feature is at 1/(2 input_stride)
        c1, c2, c3, c4 = feature_channels
        self.fuses_lidar = lidar_channels is not None
        first_in = c4
        if lidar_channels is not None:
            self.aspp = ASPP(c4, c4)
            self.extraUpSample = nn.Sequential(*conv_act_bn(lidar_channels, lidar_channels),
                                               nn.PixelShuffle(2))
            first_in = c4 + lidar_channels // 4
        self.up_4a = _up_stage(first_in, width)
        self.up_3a = _up_stage(c3 + width, width)
        self.up_2a = _up_stage(c2 + width, width)
        self.up_1a = _up_stage(c1 + width, width, kernel_size=1)
        self.conv = nn.Conv2d(width, classes, 3, padding=1)

    def forward(self, features: Sequence[torch.Tensor], lidar_bottleneck: torch.Tensor | None = None
                ) -> torch.Tensor:
        f1, f2, f3, f4 = features
        if self.fuses_lidar:
            if lidar_bottleneck is None:
                raise ValueError("this decoder fuses the LiDAR bottleneck feature; pass it")
            # Cropped: the LiDAR stream's 1/64 map is the ceiling of half an odd 1/32 size.
            up = self.extraUpSample(lidar_bottleneck)[..., : f4.shape[2], : f4.shape[3]]
            x = torch.cat((up, self.aspp(f4)), dim=1)
        else:
            x = f4
        x = self.up_4a(x)
        x = self.up_3a(torch.cat((x, f3), dim=1))
        x = self.up_2a(torch.cat((x, f2), dim=1))
        x = self.up_1a(torch.cat((x, f1), dim=1))
        x = self.conv(x)
        if self.input_stride != 1:
            x = F.interpolate(x, scale_factor=self.input_stride, mode="bilinear")
        return x
