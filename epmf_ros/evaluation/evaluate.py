"""Replay recorded drives through the node's own sync and FusionPipeline and score them per distance
(paper Sec. 4.4).

A source is a rosbag2 file, a SemanticKITTI-layout dataset folder or a nuScenes dataroot
(epmf_ros.evaluation.sources). Each yields Samples: a Frame, its ground truth as training ids and, for
`--predictions-topic`, the labels a live node recorded. Every predictor (an ONNX model run through
FusionPipeline, or the recorded labels) is scored on every Sample into its own MetricsAccumulator. Work
splits into Tasks (one per bag, or a slice of a dataset) that run in worker processes (epmf_ros.base.workers)
and merge by addition.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import available_cores
from epmf_ros.base.workers import run_in_processes
from epmf_ros.core.engine import Engine
from epmf_ros.core.fusion import Answer, Extent, FusionPipeline, RunOnly, as_engine, camera_coverage
from epmf_ros.core.metrics import DEFAULT_EDGES, MetricsAccumulator, confusion_matrix, mean_iou
from epmf_ros.core.model_info import ModelInfo
from epmf_ros.core.plausibility import extrinsic_warning
from epmf_ros.core.rig import Rig, load_rig
from epmf_ros.core.view_canvas import ViewCanvas
from epmf_ros.core.warmup import rig_input_shapes
from epmf_ros.evaluation.label_maps import label_lut
from epmf_ros.evaluation.prediction_files import PointPredictions, from_recorded, from_segmentation, write_npz
from epmf_ros.evaluation.settings import PROTOCOLS, Settings
from epmf_ros.evaluation.sources import NotScored, Sample, Task, open_samples, warn

STAGES = ("read", "preprocess", "inference", "metrics", "save")
@dataclass
class StageTimes:
    """Seconds spent per stage, summed over frames (and workers)."""

    seconds: dict[str, float] = field(default_factory=lambda: dict.fromkeys(STAGES, 0.0))

    def add(self, stage: str, seconds: float) -> None:
        self.seconds[stage] += seconds

    def merge(self, other: StageTimes) -> StageTimes:
        return StageTimes({stage: self.seconds[stage] + other.seconds[stage] for stage in STAGES})

    def table(self, frames: int) -> str:
        """A benchmark printout: total and per-frame time of each stage and its share of the whole."""
        total = sum(self.seconds.values()) or 1.0
        lines = [f"{'stage':<11} {'total s':>9} {'ms/frame':>9} {'share':>7}"]
        for stage in STAGES:
            s = self.seconds[stage]
            lines.append(f"{stage:<11} {s:>9.2f} {1000 * s / max(frames, 1):>9.1f} {100 * s / total:>6.1f}%")
        return "\n".join(lines)


@dataclass(frozen=True)
class FrameRow:
    """One frame's score for one predictor (`--per-frame`)."""

    name: str
    stamp_ns: int
    source: str
    points: int  # points scored (ground truth not 0)
    miou: float  # fraction, over the classes in this frame's ground truth; NaN without labelled points


@dataclass
class Partial:
    """What one Task produced; partials merge into the run's result."""

    accumulators: dict[str, MetricsAccumulator]
    times: StageTimes
    frames: int = 0
    saved: dict[str, list[Path]] = field(default_factory=dict)  # model name -> npz files, in frame order
    skipped: Counter = field(default_factory=Counter)  # frames not scored, by reason
    rows: list[FrameRow] = field(default_factory=list)  # per frame, with Settings.per_frame
    labelled: int = 0  # ground-truth points not 0 before the camera-view mask (why nothing was scored)
    not_scored: list[NotScored] = field(default_factory=list)  # the frames `skipped` counts, with their stamps

    def merge(self, other: Partial) -> Partial:
        return Partial(
            {name: acc.merge(other.accumulators[name]) for name, acc in self.accumulators.items()},
            self.times.merge(other.times),
            self.frames + other.frames,
            {name: files + other.saved.get(name, []) for name, files in self.saved.items()},
            self.skipped + other.skipped,
            self.rows + other.rows,
            self.labelled + other.labelled,
            self.not_scored + other.not_scored,
        )


def model_names(models: Iterable[str], predictions_topic: str | None) -> list[str]:
    """Report names: each model file's stem (numbered where two collide), then the recorded topic."""
    names: list[str] = []
    for path in models:
        stem = Path(path).stem
        name, n = stem, 2
        while name in names:
            name, n = f"{stem}-{n}", n + 1
        names.append(name)
    if predictions_topic:
        names.append(predictions_topic)
    return names


class TimedEngine:
    """The engine as the pipeline sees it (a complete fusion.Engine: as_engine completes one that has only
    `info` and `run`), with the time spent in its runs counted as inference."""

    def __init__(self, engine: Engine | RunOnly, times: StageTimes):
        self._engine = engine = as_engine(engine)
        self._times = times
        self.info: ModelInfo = engine.info
        self.prepares: bool = engine.prepares  # it paints the tensors (model.prepare): counted as inference
        self.needs_rgb: bool = engine.needs_rgb
        self.batched: bool = engine.batched  # equal-shaped views run as one call, as in the node

    def run_canvas(self, canvas: ViewCanvas, pixel: np.ndarray, extent: Extent | None = None) -> Answer:
        with self._timed():
            return self._engine.run_canvas(canvas, pixel, extent)

    def run_batch(self, lidar: np.ndarray, rgb: np.ndarray | None, pixels: Sequence[np.ndarray],
                  extents: Sequence[Extent | None] | None = None) -> list[Answer]:
        with self._timed():
            return self._engine.run_batch(lidar, rgb, pixels, extents)

    def run(self, lidar: np.ndarray, rgb: np.ndarray | None, pixel: np.ndarray, extent: Extent | None = None
            ) -> Answer:
        with self._timed():
            return self._engine.run(lidar, rgb, pixel, extent)

    @contextmanager
    def _timed(self) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self._times.add("inference", time.perf_counter() - start)


Predictor = Callable[[Sample], PointPredictions]


def model_predictor(pipeline: FusionPipeline, times: StageTimes) -> Predictor:
    """The node's path, FusionPipeline(frame); its time less the engine's is preprocessing."""

    def predict(sample: Sample) -> PointPredictions:
        inference_before = times.seconds["inference"]
        start = time.perf_counter()
        predictions = from_segmentation(pipeline(sample.frame))
        elapsed = time.perf_counter() - start
        times.add("preprocess", elapsed - (times.seconds["inference"] - inference_before))
        return predictions

    return predict


def recorded_predictor(sample: Sample) -> PointPredictions:
    if sample.recorded is None:
        raise InputError("no recorded prediction for a frame (the predictions topic has no cloud at its stamp)")
    return from_recorded(sample.recorded)


def load_engine(path: str, rig: Rig, threads: int | None, warmup: bool = False) -> Engine:
    """The rig's engine for `path`; `warmup` (--warmup) runs each fixed camera shape once before the first
    frame."""
    return Engine(path, providers=rig.providers, threads=rig.threads if threads is None else threads,
                  expected_classes=len(rig.classes) if rig.classes_given else None, warmup=warmup,
                  provider_options=rig.provider_options, require_providers=rig.require_providers,
                  input_shapes=rig_input_shapes(rig), prepare=rig.prepare)


def common_classes(infos: dict[str, object], rig: Rig) -> tuple[str, ...]:
    """The class set a run scores in: the models' (ModelInfo by model path; they must agree), else the rig's."""
    sets = {info.classes for info in infos.values()}
    if len(sets) > 1:
        raise InputError("the models have different class sets: "
                         + "; ".join(f"{path}: {len(info.classes)} classes" for path, info in infos.items()))
    return sets.pop() if sets else rig.classes


def build_predictors(settings: Settings, rig: Rig, times: StageTimes, infos: dict | None = None
                     ) -> dict[str, Predictor]:
    """One predictor per model (and the recorded labels); `infos` receives each model's ModelInfo by path."""
    predictors: dict[str, Predictor] = {}
    names = model_names(settings.models, settings.predictions_topic)
    for name, path in zip(names, settings.models, strict=False):
        engine = load_engine(path, rig, settings.threads, settings.warmup)
        if infos is not None:
            infos[path] = engine.info
        predictors[name] = model_predictor(FusionPipeline(rig, TimedEngine(engine, times)), times)
    if settings.predictions_topic:
        predictors[names[-1]] = recorded_predictor
    return predictors


def point_range(points: np.ndarray) -> np.ndarray:
    """Distance of each point from the LiDAR origin (m), the quantity the paper bins."""
    xyz = np.asarray(points, dtype=np.float64)[:, :3]
    return np.sqrt(np.einsum("ij,ij->i", xyz, xyz))


def in_camera_view(samples: Iterable[Sample], rig: Rig, info: object | None = None,
                   counts: Counter | None = None) -> Iterator[Sample]:
    """Score only the points some camera sees (as the model's input contract keeps them, given its
    `info`), as the paper's front-view protocol (SemanticKITTI-FV): a fusion network leaves the rest
    unlabelled by design, so their ground truth becomes 0 (ignored). `counts["labelled"]` receives the
    labelled points before that mask."""
    for k, sample in enumerate(samples):
        if counts is not None:
            counts["labelled"] += int(np.count_nonzero(sample.gt))
        if k == 0:  # a wrong extrinsic scores (almost) nothing: say so at the first frame, not in the table
            for view in sample.frame.views.values():
                if warning := extrinsic_warning(sample.frame.points, view, rig.min_depth):
                    warn(f"epmf eval: warning: {warning}")
        covered = camera_coverage(sample.frame, rig, info)
        yield replace(sample, gt=np.where(covered, sample.gt, 0).astype(sample.gt.dtype))


def score_samples(
    samples: Iterable[Sample],
    predictors: dict[str, Predictor],
    n_classes: int,
    edges: tuple[float, ...] = DEFAULT_EDGES,
    times: StageTimes | None = None,
    save: Callable[..., Path] | None = None,
    max_frames: int | None = None,
    progress: Callable[[int], None] | None = None,
    per_frame: bool = False,
) -> Partial:
    """Score every predictor on every sample; `save(frame_index, name, predictions, gt, range_m, tag)` keeps them
    (tag: the frame's source and stamp); `per_frame` keeps a FrameRow per frame and predictor."""
    times = times or StageTimes()
    partial = Partial({name: MetricsAccumulator(n_classes, edges) for name in predictors}, times,
                      saved={name: [] for name in predictors})
    iterator = iter(samples)
    while max_frames is None or partial.frames < max_frames:
        start = time.perf_counter()
        sample = next(iterator, None)
        times.add("read", time.perf_counter() - start)
        if sample is None:
            break
        n_points = len(sample.frame.points)
        if len(sample.gt) != n_points:
            raise InputError(f"ground truth has {len(sample.gt)} labels for a cloud of {n_points} points")
        start = time.perf_counter()
        range_m = point_range(sample.frame.points)
        times.add("metrics", time.perf_counter() - start)
        for name, predict in predictors.items():
            predictions = predict(sample)
            pred = predictions.scored
            if len(pred) != n_points:
                raise InputError(f"{name}: {len(pred)} predicted labels for a cloud of {n_points} points")
            start = time.perf_counter()
            partial.accumulators[name].add(pred, sample.gt, range_m)
            if per_frame:
                n_classes_frame = partial.accumulators[name].n_classes
                miou = mean_iou(confusion_matrix(pred, sample.gt, n_classes_frame))
                partial.rows.append(FrameRow(name, sample.frame.stamp_ns, sample.source,
                                             int(np.count_nonzero(sample.gt)), miou))
            times.add("metrics", time.perf_counter() - start)
            if save is not None:
                start = time.perf_counter()
                tag = f"{safe_name(sample.source) if sample.source else 'frame'}_{sample.frame.stamp_ns}"
                partial.saved[name].append(save(partial.frames, name, predictions, sample.gt, range_m, tag))
                times.add("save", time.perf_counter() - start)
        partial.frames += 1
        if progress is not None:
            progress(1)
    return partial


def _saver(directory: Path, task_index: int, several: bool):
    def save(frame: int, name: str, predictions: PointPredictions, gt: np.ndarray, range_m: np.ndarray,
             tag: str = "") -> Path:
        folder = directory / safe_name(name) if several else directory
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f".part-{task_index:04d}-{frame:06d}_{tag}.npz"
        # `epmf segment`'s npz fields, with the ground truth (training ids) and the range beside them
        return write_npz(path, predictions, gt=gt.astype(np.uint16), range_m=range_m.astype(np.float32))

    return save


def safe_name(name: str) -> str:
    """A model name as a folder name (a topic's slashes become underscores)."""
    return name.strip("/").replace("/", "_") or "predictions"


class TaskRunner:
    """A worker's side of the run: rig, label map and engines loaded once, then any number of tasks (a Ray
    actor keeps one across its tasks; a task's result does not depend on what ran before)."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.rig = protocol_rig(load_rig(settings.rig), settings.protocol)
        self.lut = label_lut(settings.label_map)
        self.times = StageTimes()  # the predictors add to it; each task starts it from zero
        infos: dict = {}
        self.predictors = build_predictors(settings, self.rig, self.times, infos)
        self.n_classes = len(common_classes(infos, self.rig))
        self.info = next(iter(infos.values()), None)  # the first model's contract says which points are in view

    def __call__(self, task: Task, task_index: int, progress: Callable[[int], None] | None = None) -> Partial:
        """Replay the task's samples and score them."""
        settings = self.settings
        self.times.seconds = dict.fromkeys(STAGES, 0.0)
        save = _saver(Path(settings.save_dir), task_index, len(self.predictors) > 1) if settings.save_dir else None
        skipped: list[NotScored] = []
        counts: Counter = Counter()
        samples = in_camera_view(open_samples(task, settings, self.rig, self.lut, skipped), self.rig, self.info,
                                 counts)
        partial = score_samples(samples, self.predictors, self.n_classes, settings.edges, self.times, save,
                                settings.max_frames, progress, settings.per_frame)
        partial.times, partial.not_scored = StageTimes(dict(self.times.seconds)), skipped
        partial.skipped = Counter(frame.reason for frame in skipped)
        partial.labelled = counts["labelled"]
        return partial


def run_task(task: Task, task_index: int, settings: Settings, progress: Callable[[int], None] | None = None) -> Partial:
    """One worker process's job: open the rig and the engines, replay the task's samples, score them."""
    return TaskRunner(settings)(task, task_index, progress)


def nothing_scored(result: Partial) -> str | None:
    """Why no predictor scored a single point (a report of empty tables would say nothing); None if some did."""
    if any(acc.overall.sum() for acc in result.accumulators.values()):
        return None
    if result.labelled == 0:
        return (f"the ground truth of the {result.frames} frames is 0 (unlabelled) everywhere "
                "(check --label-map, or --gt-topic for a bag)")
    return (f"none of the {result.frames} frames' labelled points lies in a camera's view ({result.labelled} "
            "labelled points: check the rig's T_cam_lidar and intrinsics, e.g. with `epmf overlay`)")


def protocol_rig(rig: Rig, protocol: str) -> Rig:
    """The rig the protocol fuses and scores with: all its cameras, or only the first (the front view)."""
    if protocol not in PROTOCOLS:
        raise InputError(f"--protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
    return rig if protocol == "all-cameras" else replace(rig, cameras=rig.cameras[:1])


def number_saved(partial: Partial) -> None:
    """Give the saved files their final names, NNNNNN_<source>_<stamp ns>.npz: run order (bags in
    command-line order), then the bag (or sequence, scene) and the frame's stamp."""
    for files in partial.saved.values():
        for i, path in enumerate(files):
            tag = path.stem.partition("_")[2]
            path.rename(path.with_name(f"{i:06d}_{tag}.npz" if tag else f"{i:06d}.npz"))


def evaluate(
    tasks: list[Task], settings: Settings, workers: int = 1, progress: Callable[[int], None] | None = None
) -> Partial:
    """Run every task (in worker processes when workers > 1) and merge their partials in task order."""
    if not tasks:
        raise InputError("nothing to evaluate")
    workers = max(1, min(workers, len(tasks)))
    if workers == 1:
        partials = [run_task(task, i, settings, progress) for i, task in enumerate(tasks)]
    else:
        if settings.threads is None:
            # The workers share the cores: one ONNX Runtime thread pool per process, not N full ones.
            settings = replace(settings, threads=max(1, available_cores() // workers))
        partials = run_in_processes(run_task, [(task, i, settings) for i, task in enumerate(tasks)], workers,
                                    progress)
    result = partials[0]
    for partial in partials[1:]:
        result = result.merge(partial)
    number_saved(result)
    return result
