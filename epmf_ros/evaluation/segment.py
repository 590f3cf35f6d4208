"""`epmf segment`: label scans without ground truth and write the labels to disk, per frame and index-aligned
with the input cloud, through the node's FusionPipeline. The inputs are `epmf eval`'s readers
(epmf_ros.evaluation.sources: a point file and images, a SemanticKITTI-layout folder or nuScenes dataroot, a
bag through epmf_ros.ros.bags); the files are epmf_ros.evaluation.prediction_files'."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from epmf_ros.base.errors import InputError
from epmf_ros.base.input_files import existing_file
from epmf_ros.base.outputs import output_folder
from epmf_ros.evaluation.rig_fit import rig_model
from epmf_ros.evaluation.segment_frames import FrameWriter, NamedFrame, named_bag_frames, named_dataset_frames
from epmf_ros.evaluation.settings import CALIBRATIONS

if TYPE_CHECKING:
    from epmf_ros.core.rig import Rig

FORMAT_CHOICES = ("npz", "label", "pcd", "ply")  # epmf_ros.evaluation.prediction_files.FORMATS, unimported

DESCRIPTION = """\
Label LiDAR scans with a model through the node's FusionPipeline and write, per frame and index-aligned with
the input cloud (same points, same order):
  --format npz (default)  label (int32 training id, -1 where no camera sees the point), confidence (float32,
                          0 there), camera (int16 index into the rig's cameras of the view that gave the label,
                          -1), row and col (int32 pixel of the point in that camera's image, -1)
  --format label          SemanticKITTI .label files: uint32 raw ids through the inverse learning map, 0 where
                          unpredicted (SemanticKITTI-class models only), read by the SemanticKITTI tools
  --format pcd | ply      x, y, z, intensity, label, confidence and colour, for CloudCompare, Open3D, Foxglove
  --overlay               also, per camera, a PNG of the labels on the image with a class legend
Inputs: one scan (--points FILE and --image CAMERA=FILE per camera), a dataset (--dataset DIR: a
SemanticKITTI-layout folder, or a nuScenes dataroot with --scene), or a rosbag2 (--bag BAG).
Files: OUT/<points file stem>.<ext>; OUT/sequences/<seq>/predictions/<frame id>.<ext> (the layout the
SemanticKITTI API evaluates); OUT/<scene>/<LiDAR sample_data token>.<ext>; OUT/<bag>/<NNNNNN>_<stamp ns>.<ext>.
Overlays sit beside each frame's file as <name>_<camera>.png."""


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "segment", help="label scans (a point file and images, a dataset folder or a bag) into files",
        description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--points", metavar="FILE", help="a flat float32 point file (x, y, z, intensity, ...)")
    source.add_argument("--dataset", metavar="DIR",
                        help="a SemanticKITTI-layout folder (sequences/NN/ or one sequence) or a nuScenes dataroot")
    source.add_argument("--bag", metavar="BAG", help="a rosbag2 (folder or file) with the rig's topics")
    parser.add_argument("--rig", required=True, metavar="RIG", help="the rig YAML (topics, cameras, calibration)")
    parser.add_argument("--model", metavar="MODEL",
                        help="an ONNX model from `epmf export` or `epmf import` (default: the rig's model.path)")
    parser.add_argument("--out", required=True, metavar="DIR", help="a new (or empty) folder for the files")
    parser.add_argument("--format", choices=FORMAT_CHOICES, default="npz", help="what to write per frame")
    parser.add_argument("--overlay", action="store_true", help="also write a PNG per frame and camera")
    parser.add_argument("--point-columns", type=int, default=4, metavar="K",
                        help="float32 values per point of --points")
    parser.add_argument("--image", action="append", default=[], metavar="CAMERA=FILE",
                        help="with --points: the image of one rig camera (repeatable); cameras without one label "
                             "nothing")
    parser.add_argument("--frames", metavar="A:B", help="with --dataset: frames A to B-1 in dataset order "
                        "(sequences or scenes in name order; either end may be left out)")
    parser.add_argument("--scene", action="append", default=[], metavar="NAME",
                        help="with a nuScenes dataroot: a scene to label; repeatable (default: every scene)")
    parser.add_argument("--version", metavar="V", help="nuScenes table version (default: the only one there)")
    parser.add_argument("--calibration", choices=CALIBRATIONS, default="dataset",
                        help="with --dataset: the dataset's calibration (calib.txt; default), or the rig's")
    parser.add_argument("--warmup", action="store_true",
                        help="run the model once at each fixed camera shape before the first frame (as the "
                             "node does; it pays on a GPU or TensorRT, on a CPU it is one more inference "
                             "per shape)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    from epmf_ros.evaluation.ray_runner import add_arguments

    add_arguments(parser)
    parser.set_defaults(run=run)


def parse_frames(text: str | None) -> tuple[int, int | None]:
    """--frames A:B as (start, stop); None: all."""
    if text is None:
        return 0, None
    start, sep, stop = text.partition(":")
    try:
        a = int(start) if start.strip() else 0
        b = int(stop) if stop.strip() else None
    except ValueError:
        raise InputError(f"--frames {text!r}: expected A:B, whole numbers (e.g. 0:100, 50:)") from None
    if not sep or a < 0 or (b is not None and b <= a):
        raise InputError(f"--frames {text!r}: expected A:B with 0 <= A < B (e.g. 0:100, 50:)")
    return a, b


def check_arguments(args) -> Path:
    """Everything that can be refused before a model is loaded; the output folder, checked."""
    if args.image and not args.points:
        raise InputError("--image goes with --points (datasets and bags carry their images)")
    if args.points and not args.image:
        raise InputError("--points needs at least one --image CAMERA=FILE (a fusion model labels what cameras see)")
    if args.frames and not args.dataset:
        raise InputError("--frames goes with --dataset")
    if (args.scene or args.version) and not args.dataset:
        raise InputError("--scene and --version go with a nuScenes --dataset")
    existing_file(args.rig, "rig file")
    if args.points:
        existing_file(args.points, "points file")
    elif not Path(args.dataset or args.bag).exists():
        raise InputError(f"{args.dataset or args.bag}: no such folder")
    if args.model:
        existing_file(args.model, "model file")
    for item in args.image:
        file = item.partition("=")[2]
        if file:
            existing_file(file, "image file")
    parse_frames(args.frames)
    return output_folder(args.out, "--out", empty=True)


def model_path(args, rig: Rig) -> str:
    return args.model or rig_model(rig)


def scan_frame(args, rig: Rig) -> NamedFrame:
    """--points and --image: one frame; rig cameras without an image are left out (they label nothing)."""
    from epmf_ros.core.frame import Frame
    from epmf_ros.evaluation.sources import read_camera_images, read_point_file, warn

    points = read_point_file(Path(args.points), args.point_columns)
    images = read_camera_images(rig, args.image)
    views = {}
    for camera in rig.cameras:
        if camera.name not in images:
            continue
        if camera.intrinsics is None:
            raise InputError(f"{rig.source}: camera {camera.name} has no intrinsics for offline use")
        image = images[camera.name]
        if image.shape[:2] != (camera.intrinsics.height, camera.intrinsics.width):
            raise InputError(f"--image {camera.name}: the image is {image.shape[1]} x {image.shape[0]}, the rig "
                             f"{rig.source} says {camera.intrinsics.width} x {camera.intrinsics.height}")
        views[camera.name] = camera.view(image)
    if missing := [name for name in rig.camera_names if name not in views]:
        warn(f"epmf segment: warning: no --image for {', '.join(missing)}: their points stay unlabelled")
    return NamedFrame(Frame(points, views), Path(args.points).stem)


def dataset_frames(args, rig: Rig) -> tuple[Iterator[NamedFrame], int]:
    """The dataset's frames through epmf eval's reader (evaluation.sources), ground truth or not."""
    from epmf_ros.evaluation.rig_fit import check_sources
    from epmf_ros.evaluation.settings import Settings
    from epmf_ros.evaluation.sources import Source, Task, dataset_length

    check_sources(None, args.dataset, rig)  # a rig that fits no camera of the folders would label nothing
    from epmf_ros.evaluation.calibration import calibration_lines

    settings = Settings(rig=args.rig, version=args.version, scenes=tuple(args.scene), calibration=args.calibration)
    start, stop = parse_frames(args.frames)
    n = dataset_length(args.dataset, settings)
    stop = n if stop is None else min(stop, n)
    if start >= n:
        raise InputError(f"--frames {args.frames}: the dataset has {n} frames")
    for line in calibration_lines(args.dataset, rig, settings):  # once the frames are known to be there
        print(f"epmf segment: {line}", file=sys.stderr)
    return named_dataset_frames(Task(Source.DATASET, args.dataset, start, stop), rig, settings), stop - start


def bag_frames(args, rig: Rig) -> tuple[Iterator[NamedFrame], int]:
    """The bag's frames through the node's sync and frame assembly (epmf_ros.ros.bags)."""
    from epmf_ros.evaluation.rig_fit import check_sources
    from epmf_ros.evaluation.sources import bag_clouds

    check_sources([args.bag], None, rig)
    return named_bag_frames(args.bag, rig), bag_clouds(args.bag, rig.lidar_topic)


def run(args) -> int:
    from tqdm import tqdm

    from epmf_ros.core.fusion import FusionPipeline
    from epmf_ros.core.plausibility import model_rig_warnings
    from epmf_ros.core.rig import load_rig
    from epmf_ros.evaluation.evaluate import load_engine
    from epmf_ros.evaluation.prediction_files import label_lut
    from epmf_ros.evaluation.ray_runner import options_from
    from epmf_ros.evaluation.sources import warn

    out = check_arguments(args)
    ray = options_from(args)
    if ray is not None and args.points:
        raise InputError("--ray labels a --dataset or a --bag (one scan is one frame)")
    rig = load_rig(args.rig)
    scan = scan_frame(args, rig) if args.points else None  # a bad file or image is refused before the model
    engine = load_engine(model_path(args, rig), rig, None, args.warmup and ray is None)  # Ray: the workers
    pipeline = FusionPipeline(rig, engine)  # refuses a rig whose cameras the model's contract does not name
    for line in model_rig_warnings(rig, engine.info):
        warn(f"epmf segment: warning: {line}")
    if ray is not None:
        return run_on_ray(args, rig, out, ray)
    lut = label_lut(engine.info.classes) if args.format == "label" else None
    if scan is not None:
        frames, total = iter([scan]), 1
    elif args.dataset:
        frames, total = dataset_frames(args, rig)
    else:
        frames, total = bag_frames(args, rig)
    writer = FrameWriter(out, args.format, args.overlay, rig, engine.info, lut)
    try:
        with tqdm(total=total, unit="frame", desc="segment", file=sys.stderr,
                  disable=args.no_progress or args.points is not None) as bar:
            for named in frames:
                writer.write(named, pipeline(named.frame))
                bar.update(1)
    except KeyboardInterrupt:  # as play and record: say what is there, and exit 130
        print(f"epmf segment: interrupted: {writer.frames} of {total} frame(s) written to {out} (each file whole)",
              file=sys.stderr)
        return 130
    return wrote(args, out, writer.frames, writer.points, writer.labelled)


def wrote(args, out: Path, frames: int, points: int, labelled: int) -> int:
    """The closing line (or the error of a run that labelled no frame)."""
    if frames == 0:
        raise InputError(f"no frame to label in {args.points or args.dataset or args.bag}")
    print(f"wrote {frames} frame(s) as {args.format}{' with overlays' if args.overlay else ''} to {out}: "
          f"{labelled} of {points} points labelled")
    return 0


def run_on_ray(args, rig: Rig, out: Path, ray) -> int:
    """The dataset's or the bag's frames labelled by Ray workers, each writing its tasks' files under --out."""
    from tqdm import tqdm

    from epmf_ros.evaluation.ray_jobs import SegmentConfig, segment_on_ray, segment_tasks
    from epmf_ros.evaluation.ray_runner import RayStats
    from epmf_ros.evaluation.rig_fit import check_sources
    from epmf_ros.evaluation.settings import Settings
    from epmf_ros.evaluation.sources import dataset_length

    check_sources([args.bag] if args.bag else None, args.dataset, rig)
    start, stop = (0, None) if args.bag else parse_frames(args.frames)
    if args.dataset:
        from epmf_ros.evaluation.calibration import calibration_lines

        settings = Settings(rig=args.rig, version=args.version, scenes=tuple(args.scene),
                            calibration=args.calibration)
        n = dataset_length(args.dataset, settings)
        stop = n if stop is None else min(stop, n)
        if start >= n:
            raise InputError(f"--frames {args.frames}: the dataset has {n} frames")
        for line in calibration_lines(args.dataset, rig, settings):
            print(f"epmf segment: {line}", file=sys.stderr)
    tasks, total = segment_tasks(args, rig, start, stop)
    config = SegmentConfig(args.rig, model_path(args, rig), str(out.resolve()), args.format, args.overlay,
                           ray.threads, args.version, tuple(args.scene), args.calibration)
    stats = RayStats()
    with tqdm(total=total, unit="frame", desc="segment", file=sys.stderr, disable=args.no_progress) as bar:
        written = segment_on_ray(config, tasks, ray, bar.update, stats)
    code = wrote(args, out, *written)
    print(stats.line())
    return code
