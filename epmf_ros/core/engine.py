"""The inference engine: an ONNX Runtime session over a model file written by `epmf export`, and the
metadata that file carries (classes, palette, normalisation, input contract). No torch: the node runs this.

Confidence is the LiDAR stream's maximum softmax probability at each pixel (epmf_ros.core.model_info).
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import available_cores
from epmf_ros.core.model_info import METADATA_KEY, OUTPUT_NAMES, ModelInfo, input_names
from epmf_ros.core.rig_params import CPU_PROVIDER, default_of

DEFAULT_PROVIDERS = tuple(default_of("model.providers"))


def session_options(threads: int = 0):
    """Options measured on the 2-core development CPU: every graph optimisation (conv + BN + activation
    fusion and the blocked NCHWc layout; the extended level without the layout was slower), one intra-op
    thread per core, sequential execution (the graph is a chain: nothing to run in parallel), and no
    spin-waiting: the cores are shared with preprocessing, ROS and DDS threads; on an idle machine spinning
    gained about 1 %, on a busy one the spinning threads made the same model up to 2x slower."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.intra_op_num_threads = threads if threads > 0 else available_cores()
    options.inter_op_num_threads = 1
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    options.log_severity_level = 3  # errors only: ORT's warnings would repeat ours
    return options


def choose_providers(requested: tuple[str, ...] | list[str], available: list[str]) -> list[str]:
    """The requested providers that are installed, in order; CPU when none is. One warning if any is not."""
    chosen = [p for p in requested if p in available]
    missing = [p for p in requested if p not in available]
    if not chosen:
        chosen = [CPU_PROVIDER]
    if missing:
        warnings.warn(f"ONNX Runtime providers not installed: {', '.join(missing)}; using {', '.join(chosen)}",
                      RuntimeWarning, stacklevel=3)
    return chosen


class Engine:
    """`Engine(path).run(lidar, rgb, pixel) -> (labels, confidence)`; `engine.info` is the model's ModelInfo.

    A missing, corrupt or incompatible model raises InputError with one line naming the file and the problem.
    """

    def __init__(self, path: str | Path, providers: tuple[str, ...] | list[str] | None = None,
                 threads: int = 0, expected_classes: int | None = None, warmup: bool = True) -> None:
        import onnxruntime as ort

        path = Path(path)
        self.path = path
        if not path.is_file():
            raise InputError(f"{path}: model file not found")
        self.providers = choose_providers(tuple(providers or DEFAULT_PROVIDERS), ort.get_available_providers())
        try:
            self.session = ort.InferenceSession(str(path), session_options(threads), providers=self.providers)
        except Exception as error:  # ORT raises its own exception types for unreadable graphs
            reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            raise InputError(f"{path}: not a loadable ONNX model ({reason[:160]})") from None
        self.info = self._read_info(path, expected_classes)
        self.batched = self._has_batch_dimension()
        if not self.batched:
            logging.getLogger(__name__).info("%s: no batch dimension (model format %s): cameras run one by one; "
                                             "export or import it again to batch them", path, self.info.format)
        if warmup:
            self.warm_up()

    def _read_info(self, path: Path, expected_classes: int | None) -> ModelInfo:
        metadata = self.session.get_modelmeta().custom_metadata_map
        if METADATA_KEY not in metadata:
            raise InputError(f"{path}: no '{METADATA_KEY}' metadata (export the model with `epmf export`)")
        try:
            info = ModelInfo.from_json(metadata[METADATA_KEY])
        except (ValueError, KeyError, TypeError) as error:
            raise InputError(f"{path}: unreadable '{METADATA_KEY}' metadata ({error})") from None
        if expected_classes is not None and len(info.classes) != expected_classes:
            raise InputError(f"{path}: model has {len(info.classes)} classes but the rig expects {expected_classes}")
        graph_inputs = tuple(i.name for i in self.session.get_inputs())
        expected_inputs = input_names(info.kind)
        if graph_inputs != expected_inputs or info.input_names != expected_inputs:
            raise InputError(f"{path}: inputs {list(graph_inputs)}, expected {list(expected_inputs)} "
                             f"for a {info.kind} model")
        graph_outputs = tuple(o.name for o in self.session.get_outputs())
        if graph_outputs != OUTPUT_NAMES:
            raise InputError(f"{path}: outputs {list(graph_outputs)}, expected {list(OUTPUT_NAMES)}")
        return info

    def _has_batch_dimension(self) -> bool:
        """Whether the graph takes a batch of views: pixel (B, N) (format 4) rather than one view's (N,)."""
        pixel = next(i for i in self.session.get_inputs() if i.name == "pixel")
        return len(pixel.shape) == 2

    def run_batch(self, lidar: np.ndarray, rgb: np.ndarray | None, pixels: Sequence[np.ndarray]
                  ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Views of one shape in one call: lidar (B, 5, h, w), rgb (B, 3, h, w) or None, and each view's flat
        pixels -> per view (labels, confidence). A file without a batch dimension runs them one by one."""
        if not self.batched or len(pixels) == 1:
            return [self.run(lidar[i:i + 1], None if rgb is None else rgb[i:i + 1], pixel)
                    for i, pixel in enumerate(pixels)]
        lidar = np.ascontiguousarray(lidar, dtype=np.float32)
        batch, _, h, w = lidar.shape
        if len(pixels) != batch:
            raise InputError(f"{batch} views but {len(pixels)} pixel arrays")
        for i in range(batch):  # every view's checks, as one view's run makes them
            self._check_inputs(lidar[i:i + 1], None if rgb is None else rgb[i:i + 1], pixels[i])
        # Views label different numbers of points: pad with pixel 0 and cut the answers back.
        counts = [len(pixel) for pixel in pixels]
        padded = np.zeros((batch, max(counts)), dtype=np.int64)
        for i, pixel in enumerate(pixels):
            padded[i, :counts[i]] = pixel
        feeds = {"lidar": lidar, "pixel": padded}
        if self.needs_rgb:
            feeds["rgb"] = (np.zeros((batch, 3, h, w), dtype=np.float32) if rgb is None
                            else np.ascontiguousarray(rgb, dtype=np.float32))
        labels, confidence = self.session.run(OUTPUT_NAMES, feeds)
        return [(labels[i, :n].astype(np.uint16), confidence[i, :n]) for i, n in enumerate(counts)]

    @property
    def needs_rgb(self) -> bool:
        return "rgb" in self.info.input_names

    def warm_up(self) -> None:
        """One run at the model's size (or a small one if dynamic): ORT allocates and plans on first use."""
        h, w = self.info.fixed_size or (2 * self.info.stride, 8 * self.info.stride)
        lidar = np.zeros((1, len(self.info.lidar_channels), h, w), dtype=np.float32)
        rgb = np.zeros((1, 3, h, w), dtype=np.float32) if self.needs_rgb else None
        self.run(lidar, rgb, np.arange(h * w, dtype=np.int64))

    def run(self, lidar: np.ndarray, rgb: np.ndarray | None, pixel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """lidar (1, 5, h, w) and rgb (1, 3, h, w) float32, normalised, and pixel (N,): the flat pixels
        (row * w + col) to label -> labels (N,) uint16 and confidence (N,) float32. Without rgb a fusion
        model sees a blank (mean-colour) image; LiDAR-only models ignore it."""
        feeds = self._check_inputs(lidar, rgb, pixel)
        if self.batched:
            feeds["pixel"] = feeds["pixel"][None]
        labels, confidence = self.session.run(OUTPUT_NAMES, feeds)
        if self.batched:
            labels, confidence = labels[0], confidence[0]
        return labels.astype(np.uint16), confidence

    def _check_inputs(self, lidar: np.ndarray, rgb: np.ndarray | None, pixel: np.ndarray) -> dict[str, np.ndarray]:
        """One view's feeds, as `run` takes them; InputError on a shape, size or pixel the model cannot take."""
        lidar = np.ascontiguousarray(lidar, dtype=np.float32)
        channels = len(self.info.lidar_channels)
        if lidar.ndim != 4 or lidar.shape[:2] != (1, channels):
            raise InputError(f"LiDAR tensor must be 1 x {channels} x h x w, got {lidar.shape}")
        h, w = lidar.shape[2:]
        stride = self.info.stride
        if h % stride or w % stride or h == 0 or w == 0:
            raise InputError(f"input size {h} x {w} is not a multiple of the model's stride {stride}")
        if self.info.fixed_size is not None and (h, w) != self.info.fixed_size:
            fh, fw = self.info.fixed_size
            raise InputError(f"input size {h} x {w} but the model was exported for {fh} x {fw}")
        pixel = np.ascontiguousarray(pixel, dtype=np.int64)
        if pixel.ndim != 1:
            raise InputError(f"pixel must be a flat index array, got shape {pixel.shape}")
        if len(pixel) and (pixel.min() < 0 or pixel.max() >= h * w):
            raise InputError(f"pixel indices must lie in [0, {h * w}) for a {h} x {w} input")
        feeds = {"lidar": lidar, "pixel": pixel}
        if self.needs_rgb:
            if rgb is None:
                rgb = np.zeros((1, 3, h, w), dtype=np.float32)
            rgb = np.ascontiguousarray(rgb, dtype=np.float32)
            if rgb.shape != (1, 3, h, w):
                raise InputError(f"RGB tensor must be 1 x 3 x {h} x {w}, got {rgb.shape}")
            feeds["rgb"] = rgb
        return feeds
