"""The inference engine: an ONNX Runtime session over a model file written by `epmf export`, and the
metadata that file carries (classes, palette, normalisation, input contract). No torch: the node runs this.

Confidence is the LiDAR stream's maximum softmax probability at each pixel (epmf_ros.core.model_info).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.input_files import existing_file
from epmf_ros.base.system import available_cores
from epmf_ros.core.io_binding import BoundRunner
from epmf_ros.core.model_info import METADATA_KEY, OUTPUT_NAMES, ModelInfo, input_names
from epmf_ros.core.prepare_graph import OUTPUT_NAMES as PREPARED_NAMES
from epmf_ros.core.prepare_graph import preparation_feeds, preparation_model
from epmf_ros.core.providers import (
    Logger,
    check_session_providers,
    choose_providers,
    default_logger,
    model_digest,
    preload_gpu_libraries,
    with_engine_cache,
)
from epmf_ros.core.rig_params import CPU_PROVIDER, TENSORRT_PROVIDER, default_of
from epmf_ros.core.view_canvas import Normalization, ViewCanvas

DEFAULT_PROVIDERS = tuple(default_of("model.providers"))
PREPARE_CHOICES = ("auto", "cpu", "engine")


def session_options(threads: int = 0, optimize: bool = True):
    """Options measured on the 2-core development CPU: every graph optimisation (conv + BN + activation
    fusion and the blocked NCHWc layout; the extended level without the layout was slower), one intra-op
    thread per core, sequential execution (the graph is a chain: nothing to run in parallel), and no
    spin-waiting: the cores are shared with preprocessing, ROS and DDS threads; on an idle machine spinning
    gained about 1 %, on a busy one the spinning threads made the same model up to 2x slower."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    # optimize=False: a session made only to read the metadata, so nothing is spent optimising it.
    options.graph_optimization_level = (ort.GraphOptimizationLevel.ORT_ENABLE_ALL if optimize
                                        else ort.GraphOptimizationLevel.ORT_DISABLE_ALL)
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.intra_op_num_threads = threads if threads > 0 else available_cores()
    options.inter_op_num_threads = 1
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    options.log_severity_level = 3  # errors only: ORT's warnings would repeat ours
    return options


def load_session(path: Path, options, providers: list, graph: bytes | None = None):
    """An InferenceSession of the file at `path` (or of the serialised `graph`, which `path` then names); an
    unreadable graph is InputError naming it."""
    import onnxruntime as ort

    try:
        return ort.InferenceSession(str(path) if graph is None else graph, options, providers=providers)
    except Exception as error:  # ORT raises its own exception types for unreadable graphs
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise InputError(f"{path}: not a loadable ONNX model ({reason[:160]})") from None


def default_input_shapes(info: ModelInfo) -> list[tuple[int, int]]:
    """Without a rig: the model's size, or a small one if dynamic."""
    return [tuple(info.fixed_size) if info.fixed_size else (2 * info.stride, 8 * info.stride)]


class Engine:
    """`Engine(path).run(lidar, rgb, pixel) -> (labels, confidence)`; `engine.info` is the model's ModelInfo.

    A missing, corrupt or incompatible model raises InputError with one line naming the file and the problem.
    """

    def __init__(self, path: str | Path, providers: tuple[str, ...] | list[str] | None = None,
                 threads: int = 0, expected_classes: int | None = None, warmup: bool = False, *,
                 provider_options: dict[str, dict] | None = None, require_providers: bool = False,
                 logger: Logger | None = None,
                 input_shapes: Callable[[ModelInfo], list[tuple[int, int]]] | None = None,
                 prepare: str = "auto") -> None:
        """`providers` in order of preference with their `provider_options` (epmf_ros.core.providers);
        `input_shapes(info)`: every (height, width) the rig's cameras will feed, run once by `warm_up`;
        `warmup`: run them here (the node and `epmf bench engine` do: TensorRT and cuDNN then build before
        the first frame; on a CPU a warm-up is one more inference per shape, so the library does not);
        `prepare` (the rig's model.prepare): where a view's tensors are painted, "cpu" (FusionPipeline,
        exact), "engine" (core.prepare_graph, on the session's device) or "auto" (the engine's when that is
        a GPU). Warnings and the start-up line go to `logger` (the node's ROS logger; Python logging
        without)."""
        import onnxruntime as ort

        started = time.perf_counter()
        path = existing_file(path, "model file")
        self.path = path
        self.log = logger or default_logger()
        shapes_of = input_shapes or default_input_shapes
        shapes = None
        choice = choose_providers(tuple(providers or DEFAULT_PROVIDERS), ort.get_available_providers(),
                                  provider_options, require_providers, self.log)
        if TENSORRT_PROVIDER in choice.providers:
            # TensorRT's profile and engine cache depend on the cameras' shapes, which depend on the model's
            # metadata: read it first from a session that only parses the graph.
            light = load_session(path, session_options(threads, optimize=False), [CPU_PROVIDER])
            info = self._read_info(light, expected_classes)
            shapes = shapes_of(info)
            choice = with_engine_cache(choice, model_digest(path), shapes,
                                       input_names(info.kind, info.takes_extent))
        preload_gpu_libraries(choice)
        self.threads = threads
        self.session = load_session(path, session_options(threads), choice.session_providers())
        self.providers = list(self.session.get_providers())
        check_session_providers(self.providers, choice, require_providers, self.log)
        self.choice = choice.running(self.providers)
        self.info = self._read_info(self.session, expected_classes)
        self.shapes = shapes if shapes is not None else shapes_of(self.info)
        self.bound = None
        if self.choice.on_device:
            self.bound = BoundRunner(self.session, "cuda", int(self.choice.options[0].get("device_id", 0)))
        if prepare not in PREPARE_CHOICES:
            raise InputError(f"model.prepare: {prepare!r} is not one of {', '.join(PREPARE_CHOICES)}")
        self.prepares = prepare == "engine" or (prepare == "auto" and self.choice.on_device)
        self.preparations: dict[tuple, object] = {}  # preparation sessions by (resize, image mean, image std)
        where = "the engine's graph" if self.prepares else "the CPU"
        self.log.info(f"{path.name}: {self.info.kind} on {self.choice.describe()}; inputs painted on {where}")
        self.batched = self._has_batch_dimension()
        self.takes_extent = "extent" in self.info.input_names  # checked against the graph's inputs
        if not self.batched:
            self.log.info(f"{path.name}: model format {self.info.format} has no batch dimension, so cameras "
                          "run one by one; `epmf export --checkpoint` (or `epmf import`) writes a file that "
                          "batches them")
        if warmup:
            self.warm_up()
        self.start_seconds = time.perf_counter() - started  # load, engine builds (or cache loads), warm-up

    def _read_info(self, session, expected_classes: int | None) -> ModelInfo:
        path = self.path
        metadata = session.get_modelmeta().custom_metadata_map
        if METADATA_KEY not in metadata:
            raise InputError(f"{path}: no '{METADATA_KEY}' metadata (export the model with `epmf export`)")
        try:
            info = ModelInfo.from_json(metadata[METADATA_KEY])
        except (ValueError, KeyError, TypeError) as error:
            raise InputError(f"{path}: unreadable '{METADATA_KEY}' metadata ({error})") from None
        if expected_classes is not None and len(info.classes) != expected_classes:
            raise InputError(f"{path}: model has {len(info.classes)} classes "
                             f"but the rig expects {expected_classes}")
        graph_inputs = tuple(i.name for i in session.get_inputs())
        expected_inputs = input_names(info.kind, info.takes_extent)
        if graph_inputs != expected_inputs or info.input_names != expected_inputs:
            raise InputError(f"{path}: inputs {list(graph_inputs)}, expected {list(expected_inputs)} "
                             f"for a {info.kind} model")
        graph_outputs = tuple(o.name for o in session.get_outputs())
        if graph_outputs != OUTPUT_NAMES:
            raise InputError(f"{path}: outputs {list(graph_outputs)}, expected {list(OUTPUT_NAMES)}")
        return info

    def _has_batch_dimension(self) -> bool:
        """Whether the graph takes a batch of views: pixel (B, N) (format 4) rather than one view's (N,)."""
        pixel = next(i for i in self.session.get_inputs() if i.name == "pixel")
        return len(pixel.shape) == 2

    def run_batch(
        self,
        lidar: np.ndarray,
        rgb: np.ndarray | None,
        pixels: Sequence[np.ndarray],
        extents: Sequence[tuple[int, int] | None] | None = None,
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Views of one shape in one call: lidar (B, 5, h, w), rgb (B, 3, h, w) or None, and each view's flat
        pixels (and `extents`, as run's) -> per view (labels, confidence). A file without a batch dimension
        runs them one by one."""
        extents = extents if extents is not None else [None] * len(pixels)
        if not self.batched or len(pixels) == 1:
            return [self.run(lidar[i:i + 1], None if rgb is None else rgb[i:i + 1], pixel, extents[i])
                    for i, pixel in enumerate(pixels)]
        lidar = np.ascontiguousarray(lidar, dtype=np.float32)
        batch, _, h, w = lidar.shape
        if len(pixels) != batch:
            raise InputError(f"{batch} views but {len(pixels)} pixel arrays")
        checked = [  # every view's checks, as one view's run makes them
            self._check_inputs(lidar[i:i + 1], None if rgb is None else rgb[i:i + 1], pixels[i], extents[i])
            for i in range(batch)]
        # Views label different numbers of points: pad with pixel 0 and cut the answers back.
        counts = [len(pixel) for pixel in pixels]
        padded = np.zeros((batch, max(counts)), dtype=np.int64)
        for i, pixel in enumerate(pixels):
            padded[i, :counts[i]] = pixel
        feeds = {"lidar": lidar, "pixel": padded}
        if self.needs_rgb:
            feeds["rgb"] = (np.zeros((batch, 3, h, w), dtype=np.float32) if rgb is None
                            else np.ascontiguousarray(rgb, dtype=np.float32))
        if self.takes_extent:
            feeds["extent"] = np.concatenate([view["extent"] for view in checked])
        labels, confidence = self._session_run(feeds)
        return [(labels[i, :n].astype(np.uint16), confidence[i, :n]) for i, n in enumerate(counts)]

    def run_canvas(self, canvas: ViewCanvas, pixel: np.ndarray, extent: tuple[int, int] | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
        """As `run`, the two tensors painted by the preparation graph from the view's ViewCanvas first."""
        resize, feeds = preparation_feeds(canvas)
        session = self._preparation(resize, canvas.normalization)
        if self.bound is None:
            lidar, rgb = session.run(PREPARED_NAMES, feeds)
            return self.run(lidar, rgb, pixel, extent)
        h, w = canvas.window.height, canvas.window.width
        checked = self._check_inputs(
            np.empty((1, len(self.info.lidar_channels), h, w), np.float32),
            None,
            pixel,
            extent,
        )
        pixel = checked["pixel"]
        model_feeds = {"pixel": pixel[None] if self.batched else pixel}
        if "extent" in checked:
            model_feeds["extent"] = checked["extent"]
        labels, confidence = self.bound.run_prepared(session, feeds, model_feeds, self.needs_rgb)
        if self.batched:
            labels, confidence = labels[0], confidence[0]
        return labels.astype(np.uint16), confidence

    def _preparation(self, resize: bool, normalization: Normalization):
        """The preparation session of that kind, made on first use with the engine's providers less
        TensorRT: it would build an engine for every image and point count, for a few gathers and sums."""
        key = (resize, normalization.key)
        session = self.preparations.get(key)
        if session is None:
            graph = preparation_model(resize, normalization)
            providers = [p for p in self.choice.session_providers() if p[0] != TENSORRT_PROVIDER]
            session = load_session(
                Path("<preparation graph>"),
                session_options(self.threads),
                providers,
                graph,
            )
            self.preparations[key] = session
        return session

    @property
    def needs_rgb(self) -> bool:
        return "rgb" in self.info.input_names

    def warm_up(self) -> None:
        """One run at each camera's input shape: ONNX Runtime allocates and plans on first use, cuDNN
        measures its algorithms and TensorRT builds (or loads) its engines, before the first frame."""
        for h, w in dict.fromkeys(self.shapes):
            lidar = np.zeros((1, len(self.info.lidar_channels), h, w), dtype=np.float32)
            rgb = np.zeros((1, 3, h, w), dtype=np.float32) if self.needs_rgb else None
            self.run(lidar, rgb, np.arange(h * w, dtype=np.int64))

    def run(self, lidar: np.ndarray, rgb: np.ndarray | None, pixel: np.ndarray,
            extent: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """lidar (1, 5, h, w) and rgb (1, 3, h, w) float32, normalised, and pixel (N,): the flat pixels
        (row * w + col) to label -> labels (N,) uint16 and confidence (N,) float32. Without rgb a fusion
        model sees a blank (mean-colour) image; LiDAR-only models ignore it. `extent`: the (height, width) of
        the view's own canvas at the top left of a fixed one (ModelInputs.extent; lidar and rgb zero beyond
        it), for a graph that takes it (format 5); None, and for other graphs, the whole input."""
        feeds = self._check_inputs(lidar, rgb, pixel, extent)
        if self.batched:
            feeds["pixel"] = feeds["pixel"][None]
        labels, confidence = self._session_run(feeds)
        if self.batched:
            labels, confidence = labels[0], confidence[0]
        return labels.astype(np.uint16), confidence

    def _check_inputs(self, lidar: np.ndarray, rgb: np.ndarray | None, pixel: np.ndarray,
                      extent: tuple[int, int] | None = None) -> dict[str, np.ndarray]:
        """One view's feeds, as `run` takes them; InputError on a shape, size or pixel the model cannot
        take."""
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
        if self.takes_extent:
            extent = (h, w) if extent is None else tuple(int(v) for v in extent)
            if not (0 < extent[0] <= h and 0 < extent[1] <= w):
                raise InputError(f"extent {extent[0]} x {extent[1]} does not lie inside the {h} x {w} input")
            feeds["extent"] = np.array([extent], dtype=np.int64)
        return feeds

    def _session_run(self, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        """labels and confidence for `feeds`: through IO binding on a GPU provider, else a plain run."""
        if self.bound is not None:
            return self.bound.run(feeds)
        return self.session.run(OUTPUT_NAMES, feeds)
