"""Runs on a GPU provider through ONNX Runtime's IO binding: each input copied to the device once per run
into a buffer kept per input shape (fixed canvases reuse theirs every frame), and only the two per-point
outputs, labels and confidence, copied back (the graph reduces to them before it ends). On the CPU
provider the plain `session.run` is used: there is no copy to save."""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import numpy as np

from epmf_ros.core.model_info import OUTPUT_NAMES
from epmf_ros.core.prepare_graph import OUTPUT_NAMES as PREPARED_NAMES

KEPT_BUFFERS = 16  # device buffers kept: six cameras of two tensors with room; variable canvases evict


class BoundRunner:
    """`run(feeds)` as `session.run(OUTPUT_NAMES, feeds)`, through IO binding on `device` ("cuda", or "cpu"
    where tests run it)."""

    def __init__(self, session: Any, device: str = "cuda", device_id: int = 0) -> None:
        self.session, self.device, self.device_id = session, device, device_id
        self.buffers: OrderedDict[tuple[str, tuple[int, ...]], Any] = OrderedDict()

    def _buffer(self, name: str, array: np.ndarray) -> Any:
        import onnxruntime as ort

        key = (name, array.shape)
        value = self.buffers.pop(key, None)
        if value is None:
            value = ort.OrtValue.ortvalue_from_shape_and_type(
                array.shape, array.dtype, self.device, self.device_id)
        self.buffers[key] = value  # most recently used last
        while len(self.buffers) > KEPT_BUFFERS:
            self.buffers.popitem(last=False)
        return value

    def run(self, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        binding = self.session.io_binding()
        for name, array in feeds.items():
            if name == "pixel":  # its length changes every frame: bound where it lies, copied by ORT once
                binding.bind_cpu_input(name, array)
                continue
            value = self._buffer(name, array)
            value.update_inplace(array)  # the one host-to-device copy of this input
            binding.bind_ortvalue_input(name, value)
        return self._labels(binding)

    def run_prepared(self, preparation: Any, feeds: dict[str, np.ndarray], model_feeds: dict[str, np.ndarray],
                     rgb: bool) -> list[np.ndarray]:
        """The preparation graph's session on `feeds` (core.prepare_graph), its two tensors left on its device
        and bound as the model's inputs beside `model_feeds` (pixel, and a fixed canvas's extent): the host
        sends the image and the points, never the canvases."""
        painting = preparation.io_binding()
        for name, array in feeds.items():
            painting.bind_cpu_input(name, array)
        device = self.device if preparation.get_providers()[0] != "CPUExecutionProvider" else "cpu"
        for name in PREPARED_NAMES:
            painting.bind_output(name, device, self.device_id if device != "cpu" else 0)
        preparation.run_with_iobinding(painting)
        lidar, image = painting.get_outputs()
        binding = self.session.io_binding()
        binding.bind_ortvalue_input("lidar", lidar)
        if rgb:
            binding.bind_ortvalue_input("rgb", image)
        for name, array in model_feeds.items():
            binding.bind_cpu_input(name, array)
        return self._labels(binding)

    def _labels(self, binding: Any) -> list[np.ndarray]:
        for name in OUTPUT_NAMES:
            binding.bind_output(name, "cpu")
        self.session.run_with_iobinding(binding)
        return binding.copy_outputs_to_cpu()
