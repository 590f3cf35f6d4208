"""The residual-based fusion (RF) block that adds camera features to the LiDAR stream (Sec. 3.2)."""

from __future__ import annotations

import torch
from torch import nn

from epmf_ros.nn.blocks import conv_act_bn


class ResidualFusionBlock(nn.Module):
    """F_out = F_lidar + sigmoid(g(F_fuse)) * F_fuse, with F_fuse = f([F_lidar; F_camera]).

    The camera features only ever add a gated complement to the LiDAR features, so an unreliable image
    (night, glare, a masked-out region) cannot wipe out what the LiDAR saw.
    """

    def __init__(self, lidar_channels: int, camera_channels: int) -> None:
        super().__init__()
        self.fuse_conv = nn.Sequential(*conv_act_bn(lidar_channels + camera_channels, lidar_channels))
        self.attention = nn.Sequential(
            nn.Conv2d(lidar_channels, lidar_channels, 3, padding=1),
            nn.BatchNorm2d(lidar_channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(lidar_channels, lidar_channels, 3, padding=1),
            nn.BatchNorm2d(lidar_channels),
            nn.Sigmoid(),
        )

    def forward(self, lidar: torch.Tensor, camera: torch.Tensor) -> torch.Tensor:
        fused = self.fuse_conv(torch.cat((lidar, camera), dim=1))  # Eq. (3)
        return lidar + self.attention(fused) * fused  # Eq. (4)
