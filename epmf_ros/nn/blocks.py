"""Building blocks shared by the two streams: conv-act-BN stacks, the sparse-invariant convolution of the
LiDAR contextual module and ASPP."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def conv_act_bn(
    in_channels: int, out_channels: int, kernel_size: int = 3, padding: int = 1, dilation: int = 1
) -> list[nn.Module]:
    """Conv -> LeakyReLU -> BN, the order SalsaNext and the authors' fusion/decoder layers use (the BN
    after the activation is deliberate: it keeps their checkpoints loadable)."""
    return [
        nn.Conv2d(in_channels, out_channels, kernel_size, padding=padding, dilation=dilation),
        nn.LeakyReLU(),
        nn.BatchNorm2d(out_channels),
    ]


class SparseInvariantConv(nn.Module):
    """Convolution over a sparse image that only sees valid pixels (Uhrig et al., EPMF Sec. 3.6).

    Invalid pixels are zeroed before the convolution, and the validity mask is dilated like the receptive
    field (max-pool with the convolution's geometry) and applied to the output, so an empty window stays
    empty instead of producing the bias. As in the authors' model the output is not divided by the count of
    valid pixels in the window (their normaliser is computed and then discarded); doing the same keeps the
    published checkpoints' function, and saves a full-size convolution of the mask per layer.
    """

    def __init__(
        self, in_channels: int, out_channels: int, kernel_size: int = 3, padding: int = 1,
        stride: int = 1, dilation: int = 1, input_masked: bool = False,
    ) -> None:
        super().__init__()
        # The input is already zero outside the mask (the LiDAR image itself, or a masked output through an
        # activation with f(0) = 0): masking it again changes nothing and costs a full-size multiply.
        self.input_masked = input_masked
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size, stride=stride, padding=padding,
                              dilation=dilation)
        # A second bias, applied where the mask is valid (the state-dict has both).
        self.bias = nn.Parameter(torch.zeros(out_channels))
        nn.init.kaiming_normal_(self.conv.weight, mode="fan_out", nonlinearity="leaky_relu")

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        conv = self.conv
        out = conv(x if self.input_masked else x * mask) + self.bias.view(1, -1, 1, 1)
        # The dilated mask: max-pool of the mask over the conv's taps. max_pool2d refuses the dilated 3x3's
        # padding of 2; there "any valid tap" is a one-channel conv of ones (ONNX Runtime runs the max-pool
        # in place, the conv in its blocked layout with two reorders: the max-pool where it can).
        if all(p <= k // 2 for p, k in zip(conv.padding, conv.kernel_size, strict=True)):
            mask = F.max_pool2d(mask, conv.kernel_size, conv.stride, conv.padding, conv.dilation)
        else:
            taps = mask.new_ones(1, 1, *conv.kernel_size)
            mask = (F.conv2d(mask, taps, stride=conv.stride, padding=conv.padding, dilation=conv.dilation) > 0
                    ).to(mask.dtype)
        return out * mask, mask


def validity_mask(x: torch.Tensor) -> torch.Tensor:
    """1 where a pixel holds a LiDAR point (any channel non-zero), else 0; shape (B, 1, H, W)."""
    return x.abs().sum(1, keepdim=True).ne(0).to(x.dtype)


def extent_cells(extent: torch.Tensor, stride: int) -> torch.Tensor:
    """(B, 2) int64 (height, width) in input pixels -> the cells a map at `stride` (a power of 2) gives
    them: ceil(extent / stride). Every down-sampling layer (3x3, stride 2, padding 1, convolution or
    pooling) takes n to ceil(n / 2), and ceil(ceil(n / 2) / 2) = ceil(n / 4)."""
    return torch.div(extent + (stride - 1), stride, rounding_mode="floor")


def extent_mask(cells: torch.Tensor, height: int, width: int, dtype: torch.dtype) -> torch.Tensor:
    """(B, 1, height, width): 1 in the top-left cells[b, 0] x cells[b, 1] of each map, else 0."""
    rows = torch.arange(height, device=cells.device)[None, :] < cells[:, :1]
    cols = torch.arange(width, device=cells.device)[None, :] < cells[:, 1:]
    return (rows[:, None, :, None] & cols[:, None, None, :]).to(dtype)


class ASPP(nn.Module):
    """Atrous spatial pyramid pooling: image pooling plus rates 1, 6, 12, 18, fused by a 1x1 conv.

    `forward(x, cells)`: the image pooling averages only the top-left cells (B, 2) of each map, the view's
    own canvas inside a fixed, larger one (InputContract.fixed_canvas), so that the zeros beyond it do not
    dilute the average; None averages the whole map (training, variable canvases).
    """

    def __init__(self, in_channels: int, depth: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, depth, 1)  # image-pooling branch
        self.atrous_block1 = nn.Conv2d(in_channels, depth, 1)
        self.atrous_block6 = nn.Conv2d(in_channels, depth, 3, padding=6, dilation=6)
        self.atrous_block12 = nn.Conv2d(in_channels, depth, 3, padding=12, dilation=12)
        self.atrous_block18 = nn.Conv2d(in_channels, depth, 3, padding=18, dilation=18)
        self.conv_1x1_output = nn.Conv2d(depth * 5, depth, 1)

    def forward(self, x: torch.Tensor, cells: torch.Tensor | None = None) -> torch.Tensor:
        pooled = self.conv(image_pooling(x, cells))
        # Bilinear up-sampling of a 1x1 map is a broadcast; expand says so and exports to one cheap op.
        pooled = pooled.expand(-1, -1, x.shape[2], x.shape[3])
        branches = [pooled, self.atrous_block1(x), self.atrous_block6(x), self.atrous_block12(x),
                    self.atrous_block18(x)]
        return self.conv_1x1_output(torch.cat(branches, dim=1))


def image_pooling(x: torch.Tensor, cells: torch.Tensor | None = None) -> torch.Tensor:
    """(B, C, 1, 1): the mean of each map, or of its top-left cells (B, 2) alone (extent_mask)."""
    if cells is None:
        return x.mean(dim=(2, 3), keepdim=True)
    mask = extent_mask(cells, x.shape[2], x.shape[3], x.dtype)
    count = (cells[:, 0] * cells[:, 1]).to(x.dtype).view(-1, 1, 1, 1)
    return (x * mask).sum(dim=(2, 3), keepdim=True) / count
