"""The LiDAR stream: SalsaNext (Cortinhal et al.) with residual-based fusion blocks and ASPP (Sec. 3.2).

EPMF's version (Sec. 3.6) uses sparse-invariant convolutions in the three contextual blocks and lets the
third one stride by 2, so the encoder runs at half resolution and one extra PixelShuffle brings the
prediction back to the input size; its fusion blocks sit before each of the four down blocks, at 1/2, 1/4,
1/8 and 1/16. With `input_stride=2` the first two contextual blocks stride: the stream works at half
EPMF's scales (fusion at 1/4 to 1/32, beside a standard-stem camera stream) and the logits are repeated
2 x 2 (nearest up-sampling) back to the input size; `stem="conv"` then shrinks the first block, the only
one at half resolution, to its first sparse-invariant conv. PMF, the earlier version, keeps SalsaNext's
full-resolution plain contextual blocks and fuses after each down block. Without camera features
(`camera_channels=None`) the stream is the uni-modal baseline.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import nn

from epmf_ros.core.geometry import flat_pixel, unflat_pixel
from epmf_ros.core.model_info import ModelKind
from epmf_ros.nn.blocks import ASPP, SparseInvariantConv, conv_act_bn, extent_cells, validity_mask
from epmf_ros.nn.fusion_block import ResidualFusionBlock
from epmf_ros.nn.presets import LidarStem


class SparseContextBlock(nn.Module):
    """EPMF's contextual block: three sparse-invariant 3x3 convs (the last dilated), residual shortcut."""

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = SparseInvariantConv(in_channels, out_channels, 3, padding=1, stride=stride,
                                         input_masked=True)
        self.act1 = nn.LeakyReLU()
        self.conv2 = SparseInvariantConv(out_channels, out_channels, 3, padding=1, input_masked=True)
        self.act2 = nn.LeakyReLU()
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv3 = SparseInvariantConv(out_channels, out_channels, 3, padding=2, dilation=2)
        self.act3 = nn.LeakyReLU()
        self.bn2 = nn.BatchNorm2d(out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shortcut, mask = self.conv1(x, validity_mask(x))
        shortcut = self.act1(shortcut)
        res, mask = self.conv2(shortcut, mask)
        res = self.bn1(self.act2(res))
        res, mask = self.conv3(res, mask)
        res = self.bn2(self.act3(res))
        return (shortcut + res) * mask


class SparseStem(nn.Module):
    """One sparse-invariant conv and its activation: the first contextual block's first layer alone."""

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = SparseInvariantConv(in_channels, out_channels, 3, padding=1, stride=stride,
                                         input_masked=True)
        self.act1 = nn.LeakyReLU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act1(self.conv1(x, validity_mask(x))[0])


class ContextBlock(nn.Module):
    """SalsaNext's contextual block (used by PMF): 1x1 shortcut, 3x3 and dilated 3x3 convs."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 1)
        self.act1 = nn.LeakyReLU()
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, padding=1)
        self.act2 = nn.LeakyReLU()
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv3 = nn.Conv2d(out_channels, out_channels, 3, padding=2, dilation=2)
        self.act3 = nn.LeakyReLU()
        self.bn2 = nn.BatchNorm2d(out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shortcut = self.act1(self.conv1(x))
        res = self.bn1(self.act2(self.conv2(shortcut)))
        res = self.bn2(self.act3(self.conv3(res)))
        return shortcut + res


class DownOutput(NamedTuple):
    down: torch.Tensor  # the next block's input: after dropout and, when pooling, pooled by 2
    skip: torch.Tensor  # the block's output before dropout and pooling, the up block's skip


class ResBlock(nn.Module):
    """SalsaNext's residual down block: three stacked convs of growing receptive field, concatenated and
    fused by a 1x1, plus a 1x1 shortcut; optionally dropout and 3x3 average pooling by 2."""

    def __init__(self, in_channels: int, out_channels: int, dropout: float, pooling: bool = True,
                 drop_out: bool = True) -> None:
        super().__init__()
        self.pooling = pooling
        self.conv1 = nn.Conv2d(in_channels, out_channels, 1)
        self.act1 = nn.LeakyReLU()
        self.conv2 = nn.Conv2d(in_channels, out_channels, 3, padding=1)
        self.act2 = nn.LeakyReLU()
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv3 = nn.Conv2d(out_channels, out_channels, 3, padding=2, dilation=2)
        self.act3 = nn.LeakyReLU()
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.conv4 = nn.Conv2d(out_channels, out_channels, 2, padding=1, dilation=2)
        self.act4 = nn.LeakyReLU()
        self.bn3 = nn.BatchNorm2d(out_channels)
        self.conv5 = nn.Conv2d(out_channels * 3, out_channels, 1)
        self.act5 = nn.LeakyReLU()
        self.bn4 = nn.BatchNorm2d(out_channels)
        self.dropout = nn.Dropout2d(dropout) if drop_out else nn.Identity()
        self.pool = nn.AvgPool2d(3, stride=2, padding=1) if pooling else nn.Identity()

    def forward(self, x: torch.Tensor) -> DownOutput:
        shortcut = self.act1(self.conv1(x))
        res1 = self.bn1(self.act2(self.conv2(x)))
        res2 = self.bn2(self.act3(self.conv3(res1)))
        res3 = self.bn3(self.act4(self.conv4(res2)))
        res = self.bn4(self.act5(self.conv5(torch.cat((res1, res2, res3), dim=1))))
        res = shortcut + res
        return DownOutput(self.pool(self.dropout(res)), res)


class UpBlock(nn.Module):
    """SalsaNext's up block: PixelShuffle by 2, concat with the skip, three convs, 1x1 fuse."""

    def __init__(self, in_channels: int, out_channels: int, dropout: float, drop_out: bool = True) -> None:
        super().__init__()
        self.shuffle = nn.PixelShuffle(2)
        self.dropout1 = nn.Dropout2d(dropout) if drop_out else nn.Identity()
        self.dropout2 = nn.Dropout2d(dropout) if drop_out else nn.Identity()
        # The skip has 2 * out_channels (the down block's width at that scale).
        self.conv1 = nn.Conv2d(in_channels // 4 + 2 * out_channels, out_channels, 3, padding=1)
        self.act1 = nn.LeakyReLU()
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, padding=2, dilation=2)
        self.act2 = nn.LeakyReLU()
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.conv3 = nn.Conv2d(out_channels, out_channels, 2, padding=1, dilation=2)
        self.act3 = nn.LeakyReLU()
        self.bn3 = nn.BatchNorm2d(out_channels)
        self.conv4 = nn.Conv2d(out_channels * 3, out_channels, 1)
        self.act4 = nn.LeakyReLU()
        self.bn4 = nn.BatchNorm2d(out_channels)
        self.dropout3 = nn.Dropout2d(dropout) if drop_out else nn.Identity()

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        # Cropped to the skip: a map of odd size was pooled to the ceiling of half (only at 1/64, which
        # `input_stride=2` reaches on widths that are multiples of 32 but not of 64).
        up = self.dropout1(self.shuffle(x)[..., : skip.shape[2], : skip.shape[3]])
        up = self.dropout2(torch.cat((up, skip), dim=1))
        up1 = self.bn1(self.act1(self.conv1(up)))
        up2 = self.bn2(self.act2(self.conv2(up1)))
        up3 = self.bn3(self.act3(self.conv3(up2)))
        out = self.bn4(self.act4(self.conv4(torch.cat((up1, up2, up3), dim=1))))
        return self.dropout3(out)


class LidarOutput(NamedTuple):
    logits: torch.Tensor  # (B, S, H, W) at the input resolution
    bottleneck: torch.Tensor  # (B, 8 width, H / (32 input_stride), W / (32 input_stride)), after ASPP


def _no_fusion(x: torch.Tensor, camera: torch.Tensor | None) -> torch.Tensor:
    return x


class LidarStream(nn.Module):
    """The LiDAR stream; `forward` returns a LidarOutput.

    The camelCase module names (`downCntx`, `resBlock1`, `upBlock1`, `extraUpSample`) and `fusionblock_1`
    are SalsaNext's and the authors' checkpoint keys: keep them, so their released weights load by name
    (test_nn_models checks the 689 names of theirs).
    """

    def __init__(self, in_channels: int = 5, classes: int = 20, width: int = 32,
                 camera_channels: Sequence[int] | None = None, variant: str = ModelKind.EPMF,
                 dropout: float = 0.2, input_stride: int = 1, stem: str = LidarStem.CONTEXT) -> None:
        super().__init__()
        if variant not in (ModelKind.EPMF, ModelKind.PMF):
            raise ValueError(f"unknown LiDAR stream variant {variant!r}")
        epmf = variant == ModelKind.EPMF
        if not epmf and input_stride != 1:
            raise ValueError("PMF's LiDAR stream has no down-sampling to move: input_stride must be 1")
        if stem == LidarStem.CONV and (not epmf or input_stride != 2):
            raise ValueError("the one-conv LiDAR stem replaces EPMF's half-resolution block: "
                             "input_stride 2 only")
        self.variant = ModelKind(variant).value
        self.width = width
        self.input_stride = input_stride
        self.fused = camera_channels is not None
        self._encoder(in_channels, width, dropout, epmf, stem)
        self._decoder(classes, width, dropout)
        if camera_channels is not None:
            # EPMF fuses the inputs of the down blocks, PMF their outputs: different LiDAR widths.
            w = width
            lidar_channels = (w, 2 * w, 4 * w, 8 * w) if epmf else (2 * w, 4 * w, 8 * w, 8 * w)
            self.fusionblock_1, self.fusionblock_2, self.fusionblock_3, self.fusionblock_4 = (
                ResidualFusionBlock(lc, cc) for lc, cc in zip(lidar_channels, camera_channels, strict=True)
            )
        self.aspp = ASPP(8 * width, 8 * width)
        # ASPP's input is at 1/16 of the down blocks' input, which EPMF's contextual blocks put at 1/2
        # (1/4 at input_stride 2): the stride at which an extent becomes ASPP's cells.
        self.bottleneck_stride = 16 * (2 * input_stride if epmf else 1)
        if epmf:
            # Up by 2 (to the input resolution at input_stride 1): 4x channels, then PixelShuffle by 2.
            self.extraUpSample = nn.Sequential(*conv_act_bn(width, 4 * width), nn.PixelShuffle(2))
        self._settle_order(epmf)

    def _encoder(self, in_channels: int, w: int, dropout: float, epmf: bool, stem: str) -> None:
        if epmf:
            # EPMF's extra down-sampling is the third block's; at input_stride 2 the second block takes it,
            # so that only the first one works at half resolution.
            first = SparseStem if stem == LidarStem.CONV else SparseContextBlock
            self.downCntx = first(in_channels, w, stride=self.input_stride)
            self.downCntx2 = SparseContextBlock(w, w, stride=self.input_stride)
            self.downCntx3 = SparseContextBlock(w, w, stride=2 // self.input_stride)
        else:
            self.downCntx = ContextBlock(in_channels, w)
            self.downCntx2 = ContextBlock(w, w)
            self.downCntx3 = ContextBlock(w, w)
        self.resBlock1 = ResBlock(w, 2 * w, dropout, drop_out=False)
        self.resBlock2 = ResBlock(2 * w, 4 * w, dropout)
        self.resBlock3 = ResBlock(4 * w, 8 * w, dropout)
        self.resBlock4 = ResBlock(8 * w, 8 * w, dropout)
        self.resBlock5 = ResBlock(8 * w, 8 * w, dropout, pooling=False)

    def _decoder(self, classes: int, w: int, dropout: float) -> None:
        self.upBlock1 = UpBlock(8 * w, 4 * w, dropout)
        self.upBlock2 = UpBlock(4 * w, 4 * w, dropout)
        self.upBlock3 = UpBlock(4 * w, 2 * w, dropout)
        self.upBlock4 = UpBlock(2 * w, w, dropout, drop_out=False)
        self.logits = nn.Conv2d(w, classes, 1)

    def _settle_order(self, epmf: bool) -> None:
        """The variant's order of work, decided once: EPMF fuses a down block's input and ends on the
        PixelShuffle of `extraUpSample`, PMF fuses a down block's output and has neither. Plain tuples and
        functions, not registered modules: the checkpoint keys above stay the only names."""
        fuse = ((self.fusionblock_1, self.fusionblock_2, self.fusionblock_3, self.fusionblock_4) if self.fused
                else (_no_fusion,) * 4)
        before, after = (fuse, (_no_fusion,) * 4) if epmf else ((_no_fusion,) * 4, fuse)
        blocks = (self.resBlock1, self.resBlock2, self.resBlock3, self.resBlock4)
        self._down_stages = tuple(zip(before, blocks, after, strict=True))
        identity = nn.Identity()
        self._head = (self.extraUpSample[:-1], self.extraUpSample[-1]) if epmf else (identity, identity)
        self._shuffle = 2 if epmf else 1  # the sub-pixels of one cell of the decoder's last feature

    def forward(self, x: torch.Tensor, camera: Sequence[torch.Tensor] | None = None) -> LidarOutput:
        feature, bottleneck = self.features(x, camera)
        feature = self._head[1](feature)
        # Nearest up-sampling commutes with the 1x1 classifier: classifying at 1/stride and repeating the
        # logits is the same function as classifying the repeated features, at a quarter of the cost.
        return LidarOutput(upsample_nearest(self.logits(feature), self.input_stride), bottleneck)

    def point_features(self, x: torch.Tensor, pixel: torch.Tensor,
                       camera: Sequence[torch.Tensor] | None = None,
                       extent: torch.Tensor | None = None) -> torch.Tensor:
        """The classifier's input feature at the points' pixels.

        Args:
            x: the LiDAR image, (B, 5, H, W).
            pixel: (B, N) flat input pixels, row * W + col.
            camera: the camera stream's four features, for a fusing stream.
            extent: (B, 2) int64, the (height, width) of each view's own canvas at the top left of a
                fixed, larger one: ASPP's image pooling averages over it alone (None: the whole input;
                the zeroing of the layers' inputs beyond it is epmf_ros.nn.extent's).

        Returns:
            (B, N, width): `forward`'s logits at those pixels are `logits` of it. It is read from before
            EPMF's last PixelShuffle and without the 2 x 2 repeat, both mere re-indexing: nothing is
            computed for the pixels no point falls on, and no full-resolution map is written.
        """
        feature, _ = self.features(x, camera, extent)
        batch, channels, height, width = feature.shape
        shuffle = self._shuffle
        row, col = unflat_pixel(pixel, x.shape[3])
        row, col = row // self.input_stride, col // self.input_stride
        # PixelShuffle puts channel c * r^2 + i * r + j of cell (row // r, col // r) at sub-pixel (i, j).
        sub_pixel = (row % shuffle) * shuffle + col % shuffle
        cell = flat_pixel(row // shuffle, col // shuffle, width)
        planes = feature.reshape(batch, channels // shuffle**2, shuffle**2 * height * width)
        index = (sub_pixel * (height * width) + cell)[:, None, :].expand(-1, planes.shape[1], -1)
        return planes.gather(2, index).transpose(1, 2)

    def features(self, x: torch.Tensor, camera: Sequence[torch.Tensor] | None = None,
                 extent: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(the decoder's last feature: for EPMF before the PixelShuffle of `extraUpSample`, whose output,
        at 1/input_stride of the input resolution, the 1x1 classifier `logits` reads; the bottleneck
        feature). `extent` as point_features'."""
        if self.fused and camera is None:
            raise ValueError("this LiDAR stream fuses camera features; pass them")
        camera = camera if camera is not None else (None,) * 4

        x = self.downCntx3(self.downCntx2(self.downCntx(x)))
        skips = []
        for (fuse_before, block, fuse_after), camera_feature in zip(self._down_stages, camera, strict=True):
            x, skip = block(fuse_before(x, camera_feature))
            x = fuse_after(x, camera_feature)
            skips.append(skip)
        cells = None if extent is None else extent_cells(extent, self.bottleneck_stride)
        bottleneck = self.aspp(self.resBlock5(x).down, cells)

        x = self.upBlock1(bottleneck, skips[3])
        x = self.upBlock2(x, skips[2])
        x = self.upBlock3(x, skips[1])
        x = self.upBlock4(x, skips[0])
        return self._head[0](x), bottleneck


def upsample_nearest(x: torch.Tensor, r: int) -> torch.Tensor:
    """Each pixel of the last two axes repeated r x r times (Unsqueeze, Expand, Reshape in ONNX: no
    Resize)."""
    if r == 1:
        return x
    *lead, h, w = x.shape
    return x[..., :, None, :, None].expand(*lead, h, r, w, r).reshape(*lead, h * r, w * r)
