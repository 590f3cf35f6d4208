"""A view's own canvas inside a fixed, larger one (InputContract.fixed_canvas): the network run as if the
input were cut to that extent.

A fixed canvas holds the view's variable canvas at its top left and zeros beyond it. Zero inputs do not give
zero features (biases, BatchNorm shifts), so every layer that looks at neighbours would read, beyond the
view's canvas, features of the padding where the variable canvas gives it its zero padding; over ~70
layers that reaches every pixel (a seeded small net agreed on 58 % of the points of a nuScenes frame). The
fix: zero each such layer's input beyond the extent at that layer's resolution, and average the image
pooling over the extent alone (blocks.ASPP). Both together give the variable canvas's labels exactly.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch import nn

from epmf_ros.nn.blocks import SparseInvariantConv, extent_cells, extent_mask

PROBE_SIZE = 128  # a probe input of this size shows every layer's stride exactly (the deepest is 1/64)


def neighbour_layers(net: nn.Module) -> list[nn.Module]:
    """The layers whose output at a pixel reads other pixels: convolutions larger than 1 x 1, pooling, and
    the sparse-invariant convolutions (their validity mask is dilated too; their own conv is inside)."""
    inner = {id(m.conv) for m in net.modules() if isinstance(m, SparseInvariantConv)}
    return [m for m in net.modules() if id(m) not in inner and (
        isinstance(m, (nn.AvgPool2d, nn.MaxPool2d, SparseInvariantConv))
        or (isinstance(m, nn.Conv2d) and max(m.kernel_size) > 1))]


class ExtentMasking:
    """`with masking.active(extent): net(...)` zeros, for that forward, the inputs of the network's
    neighbour layers beyond `extent` (B, 2) int64 (height, width in input pixels), through forward
    pre-hooks that exist only inside it: the network is unchanged outside (training, variable canvases,
    the caller's model whose layers an InferenceNet shares). A tensor several layers read is masked once,
    so the exported graph holds one Mul per feature map read by them, and one mask per stride."""

    def __init__(self, net: nn.Module, probe: tuple) -> None:
        """`probe`: `net`'s inputs at PROBE_SIZE x PROBE_SIZE (batch 1), run once to measure each neighbour
        layer's stride (a fixed property of the architecture, whatever the input size later)."""
        self.layers = neighbour_layers(net)
        self.strides: dict[int, int] = {}
        self.extent: torch.Tensor | None = None
        self.masked: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
        self.masks: dict[tuple[int, int, int], torch.Tensor] = {}
        probes = [layer.register_forward_pre_hook(self._measure) for layer in self.layers]
        modes = {module: module.training for module in net.modules()}
        try:
            with torch.no_grad():
                net.eval()(*probe)  # eval: the probe must not move BatchNorm's statistics
        finally:
            for handle in probes:
                handle.remove()
            for module, training in modes.items():
                module.train(training)

    def _measure(self, layer: nn.Module, args: tuple) -> None:
        self.strides[id(layer)] = PROBE_SIZE // args[0].shape[2]

    def _mask(self, layer: nn.Module, args: tuple) -> tuple:
        return tuple(self._masked(arg, self.strides[id(layer)]) for arg in args)

    def _masked(self, x: torch.Tensor, stride: int) -> torch.Tensor:
        seen = self.masked.get(id(x))
        if seen is None or seen[0] is not x:
            key = (stride, x.shape[2], x.shape[3])  # the maps of one stride share one size, so one mask
            mask = self.masks.get(key)
            if mask is None:
                mask = extent_mask(extent_cells(self.extent, stride), x.shape[2], x.shape[3], x.dtype)
                self.masks[key] = mask
            seen = (x, x * mask)
            self.masked[id(x)] = seen  # keeps x alive, so that its id is not reused within this forward
        return seen[1]

    @contextmanager
    def active(
        self, extent: torch.Tensor, zero_beyond: tuple[torch.Tensor | None, ...] = ()
    ) -> Iterator[None]:
        """`zero_beyond`: inputs already zero beyond the extent (a fixed canvas's LiDAR and RGB images),
        left as they are: masking them again changes nothing and would cost the largest multiplies."""
        self.extent, self.masked, self.masks = extent, {}, {}
        for x in zero_beyond:
            if x is not None:
                self.masked[id(x)] = (x, x)
        handles = [layer.register_forward_pre_hook(self._mask) for layer in self.layers]
        try:
            yield
        finally:
            for handle in handles:
                handle.remove()
            self.extent, self.masked, self.masks = None, {}, {}
