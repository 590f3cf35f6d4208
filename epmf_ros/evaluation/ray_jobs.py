"""`epmf eval --ray` and `epmf segment --ray`: the run cut into tasks (whole bags, or chunks of a bag;
dataset sequences and nuScenes scenes, in chunks of at most DEFAULT_CHUNK_FRAMES or --ray-chunk-frames),
served by Ray workers (epmf_ros.evaluation.ray_runner) that load the rig and the model once. `eval` sums the
tasks' confusion matrices in task order, as the serial run; `segment`'s workers write the same files."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from functools import partial, reduce
from pathlib import Path
from typing import NamedTuple

from epmf_ros.evaluation.evaluate import Partial, TaskRunner, number_saved
from epmf_ros.evaluation.ray_runner import DEFAULT_CHUNK_FRAMES, RayOptions, RayStats, run_on_ray
from epmf_ros.evaluation.settings import Settings
from epmf_ros.evaluation.sources import Source, Task, bag_clouds, dataset_frames


def frame_chunks(start: int, stop: int, size: int, cuts: tuple[int, ...] = ()) -> list[tuple[int, int]]:
    """[start, stop) cut where a sequence begins (`cuts`), each piece in chunks of `size` frames at most."""
    bounds = sorted({start, stop, *(c for c in cuts if start < c < stop)})
    return [(a, min(a + size, end)) for begin, end in zip(bounds, bounds[1:], strict=False)
            for a in range(begin, end, size)]


def sequence_starts(root: str, settings: Settings | None) -> tuple[int, ...]:
    """Where each sequence (or scene) begins in the dataset's frame order."""
    starts, last = [], object()
    for k, item in enumerate(dataset_frames(root, settings)):
        source = item.scene if hasattr(item, "scene") else item[0].name
        if source != last:
            starts.append(k)
            last = source
    return tuple(starts)


def bag_tasks(bag: str, clouds: int, chunk: int | None, max_frames: int | None) -> list[Task]:
    """A whole bag, or its frames in chunks of `chunk` (the last one open to the bag's end or max_frames)."""
    if chunk is None or clouds <= chunk:
        return [Task(Source.BAG, bag)]
    starts = list(range(0, clouds, chunk))
    return [Task(Source.BAG, bag, a, a + chunk if a != starts[-1] else max_frames) for a in starts]


def eval_tasks(bags: list[str] | None, dataset: str | None, options: RayOptions, max_frames: int | None,
               lidar_topic: str, settings: Settings) -> tuple[list[Task], int]:
    """The run's tasks, and the frames to expect (for the progress bar)."""
    limit = max_frames if max_frames is not None else float("inf")
    if bags:
        counts = [int(min(bag_clouds(bag, lidar_topic), limit)) for bag in bags]
        tasks = [t for bag, n in zip(bags, counts, strict=True)
                 for t in bag_tasks(str(bag), n, options.chunk_frames, max_frames)]
        return tasks, sum(counts)
    n = len(dataset_frames(dataset, settings))
    n = n if max_frames is None else min(n, max_frames)
    size = options.chunk_frames or DEFAULT_CHUNK_FRAMES
    pieces = frame_chunks(0, n, size, sequence_starts(dataset, settings))
    return [Task(Source.DATASET, str(dataset), a, b) for a, b in pieces], n


def evaluate_on_ray(tasks: list[Task], settings: Settings, options: RayOptions,
                    progress: Callable[[int], None] | None, stats: RayStats) -> Partial:
    """The tasks on Ray workers (ONNX Runtime threads from the CPUs each is given), merged in task order."""
    if settings.threads is None:
        settings = replace(settings, threads=options.threads)
    jobs = [(task, i) for i, task in enumerate(tasks)]
    partials = run_on_ray(partial(TaskRunner, settings), jobs, options, progress, stats)
    result = reduce(Partial.merge, partials)
    number_saved(result)
    return result


def write_stats(folder: Path, stats: RayStats) -> Path:
    """REPORT/ray.json: what the cluster did (the report's own files stay those of the serial run)."""
    path = folder / "ray.json"
    path.write_text(json.dumps(asdict(stats), indent=2) + "\n")
    return path


# --- epmf segment --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SegmentConfig:
    """What a segment worker rebuilds the run from."""

    rig: str
    model: str
    out: str
    format: str
    overlay: bool
    threads: int
    version: str | None = None
    scenes: tuple[str, ...] = ()
    calibration: str = "dataset"  # settings.CALIBRATIONS


class Written(NamedTuple):
    frames: int
    points: int
    labelled: int


class SegmentRunner:
    """A segment worker: rig, engine, pipeline and file writer made once, then frames of any task."""

    def __init__(self, config: SegmentConfig):
        from epmf_ros.core.fusion import FusionPipeline
        from epmf_ros.core.rig import load_rig
        from epmf_ros.evaluation.evaluate import load_engine
        from epmf_ros.evaluation.prediction_files import label_lut
        from epmf_ros.evaluation.segment_frames import FrameWriter

        self.config = config
        self.rig = load_rig(config.rig)
        engine = load_engine(config.model, self.rig, config.threads)
        self.pipeline = FusionPipeline(self.rig, engine)
        lut = label_lut(engine.info.classes) if config.format == "label" else None
        self.writer = FrameWriter(Path(config.out), config.format, config.overlay, self.rig, engine.info, lut)
        self.settings = Settings(rig=config.rig, version=config.version, scenes=config.scenes,
                                 calibration=config.calibration)

    def __call__(self, task: Task, task_index: int, progress: Callable[[int], None]) -> Written:
        from epmf_ros.evaluation.segment_frames import named_bag_frames, named_dataset_frames

        if task.kind == Source.BAG:
            frames = named_bag_frames(task.path, self.rig, task.start, task.stop)
        else:
            frames = named_dataset_frames(task, self.rig, self.settings)
        before = Written(self.writer.frames, self.writer.points, self.writer.labelled)
        for named in frames:
            self.writer.write(named, self.pipeline(named.frame))
            progress(1)
        now = Written(self.writer.frames, self.writer.points, self.writer.labelled)
        return Written(*(b - a for a, b in zip(before, now, strict=True)))


def segment_tasks(args, rig, start: int, stop: int | None) -> tuple[list[Task], int]:
    """`epmf segment`'s tasks: a bag whole or in chunks; the dataset's frames [start, stop) in chunks."""
    options_chunk = args.ray_chunk_frames
    if args.bag:
        clouds = bag_clouds(args.bag, rig.lidar_topic)
        return bag_tasks(args.bag, clouds, options_chunk, None), clouds
    settings = Settings(rig=args.rig, version=args.version, scenes=tuple(args.scene))
    size = options_chunk or DEFAULT_CHUNK_FRAMES
    pieces = frame_chunks(start, stop, size, sequence_starts(args.dataset, settings))
    return [Task(Source.DATASET, args.dataset, a, b) for a, b in pieces], stop - start


def segment_on_ray(config: SegmentConfig, tasks: list[Task], options: RayOptions,
                   progress: Callable[[int], None] | None, stats: RayStats) -> Written:
    """The tasks' frames labelled and written by Ray workers; the frames, points and labelled points."""
    jobs = [(task, i) for i, task in enumerate(tasks)]
    written = run_on_ray(partial(SegmentRunner, config), jobs, options, progress, stats)
    return Written(*(sum(column) for column in zip(*written, strict=True)))
