"""What the pipeline needs of an inference engine, written out as one Protocol, and the views run through
one: painted where the engine takes them painted, batched where its model file allows."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from epmf_ros.core.fusion.view_inputs import ModelInputs
from epmf_ros.core.model_info import ModelInfo
from epmf_ros.core.view_canvas import ViewCanvas, lidar_tensor, rgb_tensor

Extent = tuple[int, int]  # (height, width) of a view's own canvas at the top left of a fixed one
Answer = tuple[np.ndarray, np.ndarray]  # per point: labels (uint16) and confidence (float32)


@runtime_checkable
class Engine(Protocol):
    """What the pipeline needs of an inference engine; epmf_ros.core.engine.Engine is the real one, and
    as_engine completes one that has only `info` and `run`."""

    info: ModelInfo  # normalisation, stride and input contract, from the model file's metadata
    prepares: bool  # it paints each view's tensors from its ViewCanvas (run_canvas; core.prepare_graph)
    needs_rgb: bool  # the graph takes the camera tensor (LiDAR-only models do not)
    batched: bool  # views of one shape run as one call (run_batch): the model file has a batch dimension

    def run(self, lidar: np.ndarray, rgb: np.ndarray | None, pixel: np.ndarray,
            extent: Extent | None = None) -> Answer:
        """lidar (1, 5, h, w), rgb (1, 3, h, w) or None, the flat pixels to label (N,) -> their answer."""

    def run_batch(self, lidar: np.ndarray, rgb: np.ndarray | None, pixels: Sequence[np.ndarray],
                  extents: Sequence[Extent | None] | None = None) -> list[Answer]:
        """Views of one shape, (B, 5, h, w) and (B, 3, h, w), and each view's pixels -> each view's answer."""

    def run_canvas(self, canvas: ViewCanvas, pixel: np.ndarray, extent: Extent | None = None) -> Answer:
        """As run, the two tensors painted from the view's ViewCanvas first."""


class RunOnly(Protocol):
    """The least an engine can be: the model's metadata and one view's run (a test double; or, for a
    pipeline that only prepares, only `info`)."""

    info: ModelInfo

    def run(self, lidar: np.ndarray, rgb: np.ndarray | None, pixel: np.ndarray) -> Answer: ...


class OneViewAtATime:
    """A complete Engine around one that has only `info` and `run`: the tensors painted on the CPU, the
    camera tensor always given, one view per call, and no extent passed where there is none."""

    prepares = False
    needs_rgb = True
    batched = False

    def __init__(self, engine: RunOnly) -> None:
        self.engine = engine

    @property
    def info(self) -> ModelInfo:
        return self.engine.info

    def run(self, lidar: np.ndarray, rgb: np.ndarray | None, pixel: np.ndarray,
            extent: Extent | None = None) -> Answer:
        """The wrapped engine's run (given `extent` only where there is one)."""
        if extent is None:
            return self.engine.run(lidar, rgb, pixel)
        return self.engine.run(lidar, rgb, pixel, extent=extent)

    def run_batch(self, lidar: np.ndarray, rgb: np.ndarray | None, pixels: Sequence[np.ndarray],
                  extents: Sequence[Extent | None] | None = None) -> list[Answer]:
        """One run per view."""
        extents = [None] * len(pixels) if extents is None else extents
        return [self.run(lidar[i:i + 1], None if rgb is None else rgb[i:i + 1], pixel, extents[i])
                for i, pixel in enumerate(pixels)]

    def run_canvas(self, canvas: ViewCanvas, pixel: np.ndarray, extent: Extent | None = None) -> Answer:
        """The tensors painted on the CPU (view_canvas), then run."""
        return self.run(lidar_tensor(canvas), rgb_tensor(canvas), pixel, extent)


def as_engine(engine: Engine | RunOnly) -> Engine:
    """`engine` itself where it is a complete Engine, else OneViewAtATime around it: the one place where
    what an engine lacks is decided."""
    return engine if isinstance(engine, Engine) else OneViewAtATime(engine)


class ViewLabels(NamedTuple):
    """What one camera's pass labels."""

    index: np.ndarray  # the points of the cloud this view labels
    labels: np.ndarray  # one training id per index
    confidence: np.ndarray  # float32, the LiDAR stream's maximum softmax probability per index


def paint(engine: Engine, views: Sequence[ModelInputs]) -> None:
    """Paint the views' tensors now where the engine takes them painted (the CPU route), so that a caller
    timing its stages counts the painting as preparation, not inference."""
    if engine.prepares:
        return
    for view in views:
        view.lidar  # noqa: B018 (cached on the view)
        if engine.needs_rgb:
            view.rgb  # noqa: B018


def infer_view(engine: Engine, inputs: ModelInputs, fixed_canvas: bool) -> Answer:
    """One view's labels and confidence in one engine call; under a fixed canvas (`fixed_canvas`) the
    engine is told the view's own extent."""
    extent = inputs.extent if fixed_canvas else None
    if engine.prepares:
        return engine.run_canvas(inputs.canvas, inputs.pixel, extent)
    return engine.run(inputs.lidar, inputs.rgb if engine.needs_rgb else None, inputs.pixel, extent)


def infer_views(engine: Engine, views: Sequence[ModelInputs], fixed_canvas: bool) -> list[ViewLabels]:
    """Each view's labels, in the views' order. Views of one shape run as one batch in one engine call
    where the engine is batched (a model file with a batch dimension, format 4); otherwise one call per
    view."""
    if not engine.batched or engine.prepares:
        # The engine's preparation graph paints one view at a time (batching those is not built yet).
        return [ViewLabels(v.index, *infer_view(engine, v, fixed_canvas)) for v in views]
    groups: dict[tuple[int, int], list[int]] = {}
    for i, view in enumerate(views):
        groups.setdefault(view.lidar.shape[2:], []).append(i)
    out: list[ViewLabels | None] = [None] * len(views)
    for members in groups.values():
        lidar = np.concatenate([views[i].lidar for i in members])
        rgb = np.concatenate([views[i].rgb for i in members]) if engine.needs_rgb else None
        pixels = [views[i].pixel for i in members]
        extents = [views[i].extent for i in members] if fixed_canvas else None
        answers = engine.run_batch(lidar, rgb, pixels, extents)
        for i, (labels, confidence) in zip(members, answers, strict=True):
            out[i] = ViewLabels(views[i].index, labels, confidence)
    return out
