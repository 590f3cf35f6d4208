"""`epmf eval`: replay bags or a dataset folder through the pipeline and write the per-distance report."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

from epmf_ros.base.errors import InputError
from epmf_ros.base.outputs import output_folder
from epmf_ros.core.metrics import DEFAULT_EDGES, SCORES, validate_edges
from epmf_ros.evaluation.settings import CALIBRATIONS

DESCRIPTION = """\
Replay rosbag2 files (sqlite3 or mcap), a SemanticKITTI-layout dataset folder or a nuScenes dataroot
(lidarseg, with --label-map nuscenes) through the node's
synchroniser and FusionPipeline, and score per-point labels against ground truth, overall and per distance
from the LiDAR (paper Sec. 4.4), on the points inside at least one camera's view (the paper's front-view
protocol). Ground truth in a bag is a PointCloud2 with a `label` field (raw ids,
index-aligned with the LiDAR cloud, matched by stamp). Writes REPORT/report.json, report.md,
per_distance.png and confusion.png; IoU and mIoU are in percent, and mIoU averages the classes present in
the ground truth of the run (or of the bin). Prints the per-distance table at the end."""


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "eval", help="evaluate models (or recorded labels) on bags or a dataset folder, per distance",
        description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--bag", action="append", metavar="BAG", help="a rosbag2 (folder or file); repeatable")
    source.add_argument("--dataset", metavar="DIR",
                        help="a SemanticKITTI-layout dataset folder, or a nuScenes dataroot "
                             "(v1.0-*/ tables, lidarseg/)")
    parser.add_argument("--rig", required=True, metavar="RIG", help="the rig YAML (topics, cameras, crop)")
    parser.add_argument("--model", action="append", default=[], metavar="MODEL",
                        help="an ONNX model from `epmf export`; repeatable, one report entry each (its file stem)")
    parser.add_argument("--predictions-topic", metavar="T",
                        help="also (or only) score the labels a live node recorded on this PointCloud2 topic "
                             "(its `label` field, training ids), without running a model")
    parser.add_argument("--gt-topic", metavar="T",
                        help="ground-truth PointCloud2 topic with a `label` field (default: the simulator's, "
                             "<LiDAR topic>/ground_truth)")
    parser.add_argument("--label-map", metavar="MAP",
                        help="raw-to-training id map: `semantickitti`, `nuscenes` (lidarseg's 32 raw ids to its 16 "
                             "classes), a semantic-kitti.yaml (its learning_map) or a plain YAML mapping, or "
                             "`identity` when the ground truth already is training ids (default: semantickitti)")
    parser.add_argument("--report", required=True, metavar="DIR", help="folder for the report")
    parser.add_argument("--score", choices=SCORES, default="ours",
                        help="ours (default): a prediction of 0 is a miss, mIoU over the classes in the ground "
                             "truth; authors: the EPMF authors' metric, predictions of 0 dropped too, mIoU over "
                             "every class 1..C-1 (absent ones count 0); the report says which")
    parser.add_argument("--save-predictions", metavar="DIR",
                        help="write NNNNNN_<bag or sequence>_<stamp ns>.npz per frame, index-aligned: the fields of "
                             "`epmf segment --format npz` (label int32, -1 where no camera sees the point; "
                             "confidence; camera, row, col) and beside them gt (training ids) and range_m; "
                             "with several models, one subfolder per model")
    parser.add_argument("--version", metavar="V", help="nuScenes table version (default: the only one there)")
    parser.add_argument("--calibration", choices=CALIBRATIONS, default="dataset",
                        help="with --dataset: the dataset's calibration (calib.txt; default), or the rig's")
    parser.add_argument("--scene", action="append", default=[], metavar="NAME",
                        help="a nuScenes scene to evaluate; repeatable (default: every scene of the version)")
    parser.add_argument("--protocol", choices=("all-cameras", "front-view"), default="all-cameras",
                        help="fuse and score the points of every rig camera (default), or of its first (front) "
                             "camera only, the paper's front-view protocol")
    parser.add_argument("--per-frame", action="store_true",
                        help="add a per-frame table (stamp, source, points, mIoU) and the five worst frames to "
                             "report.md, and per_frame.csv")
    parser.add_argument("--max-frames", type=int, metavar="N", help="at most N frames of each bag (or the dataset)")
    parser.add_argument("--workers", type=int, default=1, metavar="N",
                        help="worker processes; bags (or slices of the dataset) are split between them")
    parser.add_argument("--bins", type=float, nargs="+", default=list(DEFAULT_EDGES), metavar="M",
                        help="lower edges of the distance bins in metres, from 0; the last bin is open "
                             "(default: 0 10 20 30 40 50 60)")
    parser.add_argument("--profile", action="store_true",
                        help="print the time per stage: read (bag decoding, sync, frame assembly, label mapping), "
                             "preprocess (projection, CAC, feature images, merge), inference "
                             "(ONNX Runtime), metrics, save")
    parser.add_argument("--warmup", action="store_true",
                        help="run the model once at each fixed camera shape before the first frame (as the "
                             "node does; it pays on a GPU or TensorRT, on a CPU it is one more inference "
                             "per shape)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    from epmf_ros.evaluation.ray_runner import add_arguments

    add_arguments(parser)
    parser.set_defaults(run=run)


def _check(args) -> None:
    if args.dataset and args.predictions_topic:
        raise InputError("--predictions-topic reads bags; a dataset folder has no recorded predictions")
    if args.max_frames is not None and args.max_frames < 1:
        raise InputError(f"--max-frames must be at least 1, got {args.max_frames}")
    if args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    if args.workers != 1 and args.ray is not None:
        raise InputError("--workers starts local processes; with --ray, give --ray-workers N")
    if args.save_predictions and any(Path(args.save_predictions).glob("*.npz")):
        raise InputError(f"--save-predictions {args.save_predictions}: holds .npz files already; choose a new folder")
    for path in [*(args.bag or []), *([args.dataset] if args.dataset else []), *args.model, args.rig]:
        if not Path(path).exists():
            raise InputError(f"{path}: no such file or folder")
    output_folder(args.report, "--report")  # before the evaluation, not after it
    if args.save_predictions:
        output_folder(args.save_predictions, "--save-predictions")


def run(args) -> int:
    from epmf_ros.core.rig import load_rig
    from epmf_ros.evaluation.evaluate import common_classes, label_lut, load_engine, nothing_scored
    from epmf_ros.evaluation.ray_runner import RayStats, options_from
    from epmf_ros.evaluation.report import distance_table, write_per_frame, write_report
    from epmf_ros.evaluation.rig_fit import check_sources, rig_model
    from epmf_ros.evaluation.settings import Settings

    _check(args)
    ray, stats = options_from(args), RayStats()
    rig = load_rig(args.rig)
    models = args.model or ([] if args.predictions_topic else [rig_model(rig)])  # as segment: the rig's model
    check_sources(args.bag, args.dataset, rig)  # a rig that fits no camera would score nothing
    label_lut(args.label_map)  # a bad map fails here, once, not in every worker
    settings = Settings(
        rig=args.rig, models=tuple(models), predictions_topic=args.predictions_topic, gt_topic=args.gt_topic,
        label_map=args.label_map, edges=validate_edges(args.bins), max_frames=args.max_frames,
        save_dir=args.save_predictions, protocol=args.protocol, per_frame=args.per_frame, version=args.version,
        scenes=tuple(args.scene), calibration=args.calibration, warmup=args.warmup,
    )
    infos = {path: load_engine(path, rig, 1, warmup=False).info for path in models}  # read, not run
    classes = common_classes(infos, rig)  # the models' class set: names in the report
    start = time.perf_counter()
    tasks, result = run_tasks(args, settings, rig.lidar_topic, ray, stats,
                              lambda: announce(args, rig, settings, infos))
    wall = time.perf_counter() - start
    if result.frames == 0:
        raise InputError("no frame to evaluate: no cloud with ground truth in " + ", ".join(t.path for t in tasks))
    if why := nothing_scored(result):
        print(f"{args.prog}: error: no point scored, so no report: {why}", file=sys.stderr)
        return 1
    sources = [task.path for task in tasks if task.start == 0]
    report = write_report(Path(args.report), result.accumulators, classes, sources, args.score,
                          result.not_scored)
    if args.per_frame:
        write_per_frame(Path(args.report), result.rows)
    print(distance_table(report))
    if result.skipped:
        print("frames not scored: " + ", ".join(f"{n} {why}" for why, n in sorted(result.skipped.items())))
    if ray is not None:
        from epmf_ros.evaluation.ray_jobs import write_stats

        write_stats(Path(args.report), stats)
        print(stats.line())
    if args.profile:
        workers = stats.workers if ray is not None else min(args.workers, len(tasks))
        print(f"\n{result.frames} frames in {wall:.2f} s wall, {workers} worker(s); stage times summed over workers:")
        print(result.times.table(result.frames))
    print(f"report: {report_path(args.report)}")
    return 0


def announce(args, rig, settings, infos: dict) -> None:
    """What the run says before its first frame, once its sources are known good: whose calibration a dataset
    uses, and each model that was made for another rig (as segment, overlay --model and the node say)."""
    from epmf_ros.core.plausibility import model_rig_warnings
    from epmf_ros.evaluation.sources import warn

    if args.dataset:
        from epmf_ros.evaluation.calibration import calibration_lines

        for line in calibration_lines(args.dataset, rig, settings):
            warn(f"epmf eval: {line}")
    for path, info in infos.items():
        for line in model_rig_warnings(rig, info):
            warn(f"epmf eval: warning: {Path(path).name}: {line}")


def run_tasks(args, settings, lidar_topic: str, ray, stats, announce: Callable[[], None]) -> tuple[list, object]:
    """The run's tasks, and their merged Partial: serial, in --workers processes, or on Ray (`ray`: RayOptions);
    `announce` speaks once the tasks are made (a missing scene or bag is the one line before it)."""
    from tqdm import tqdm

    from epmf_ros.evaluation.evaluate import evaluate
    from epmf_ros.evaluation.sources import make_tasks

    if ray is None:
        tasks, total = make_tasks(args.bag, args.dataset, args.workers, args.max_frames, lidar_topic, settings)
    else:
        from epmf_ros.evaluation.ray_jobs import eval_tasks

        tasks, total = eval_tasks(args.bag, args.dataset, ray, args.max_frames, lidar_topic, settings)
    announce()
    with tqdm(total=total, unit="frame", desc="eval", disable=args.no_progress, file=sys.stderr) as bar:
        if ray is None:
            return tasks, evaluate(tasks, settings, args.workers, bar.update)
        from epmf_ros.evaluation.ray_jobs import evaluate_on_ray

        return tasks, evaluate_on_ray(tasks, settings, ray, bar.update, stats)


def report_path(folder: str) -> str:
    """REPORT/report.md as the user would type it: no double slash after a folder given with a trailing one."""
    return str(Path(folder) / "report.md")
