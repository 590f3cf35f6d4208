"""`epmf sim dataset | bag | preview`: the synthetic rig from the command line."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from epmf_ros.base.errors import InputError


def default_rig() -> Path:
    """config/synthetic.yaml of the source tree, else of the installed package's share folder."""
    here = Path(__file__).resolve()
    candidates = [here.parents[2] / "config"]  # source tree
    if len(here.parents) > 5:  # <prefix>/lib/pythonX.Y/site-packages/epmf_ros/sim/cli.py (colcon, pip)
        candidates.append(here.parents[5] / "share" / "epmf_ros" / "config")
    candidates.append(Path(sys.prefix) / "share" / "epmf_ros" / "config")
    for folder in candidates:
        if (folder / "synthetic.yaml").is_file():
            return folder / "synthetic.yaml"
    raise InputError("no --rig given and config/synthetic.yaml not found beside the package")


STATS_FRAMES = 50  # `epmf sim stats`' default set: about 20 s here, shares within a few percent


def register(subparsers) -> None:
    sim = subparsers.add_parser("sim", help="simulate a sensor rig: dataset folders, bags, previews",
                                description="Procedural street scenes seen by a ray-cast LiDAR and rendered cameras.")
    commands = sim.add_subparsers(dest="sim_command", metavar="SIM_COMMAND", required=True)
    specs = {
        "dataset": "a SemanticKITTI-layout folder (velodyne/, labels/, image_2/, calib.txt)",
        "bag": "a rosbag2 with the LiDAR, camera and ground-truth topics",
        "preview": "one PNG: each camera image above the labelled LiDAR projection",
        "stats": "class frequencies, lighting mix and LiDAR normalisation statistics of a set (LiDAR only)",
    }
    for name, text in specs.items():
        parser = commands.add_parser(name, help=text, description=text)
        parser.add_argument("--rig", type=Path, default=None, help="rig YAML (default: config/synthetic.yaml)")
        parser.add_argument("--seed", type=int, default=0, help="same seed and rig give byte-identical output")
        parser.add_argument("--lidar", default="hdl64e", help="beam model: hdl64e (64 beams) or hdl32e (32)")
        # None: the beam model's own value; the help shows each model's, which differ (hdl32e: 1084 steps, 70 m)
        parser.add_argument("--azimuth-steps", type=int, default=None,
                            help=f"returns per beam and turn (default: {beam_defaults('azimuth_steps')})")
        parser.add_argument("--max-range", type=float, default=None,
                            help=f"LiDAR range limit, m (default: {beam_defaults('max_range')})")
        parser.add_argument("--range-noise", type=float, default=None,
                            help=f"range noise, 1 sigma, m (default: {beam_defaults('range_noise')})")
        parser.add_argument("--dropout", type=float, default=None,
                            help=f"base probability a return is lost (default: {beam_defaults('dropout')})")
        parser.add_argument("--frames-per-scene", type=int, default=1 if name != "bag" else 50,
                            help="frames driven through each street before a new one (default 1; bag 50)")
        parser.add_argument("--rare", type=float, default=1.0, metavar="FACTOR",
                            help="place every rare class (riders, two-wheelers, pedestrians and their groups, "
                                 "signs, poles, fences) FACTOR times as often (default 1: the default streets)")
        parser.add_argument("--place", action="append", default=[], metavar="NAME=VALUE",
                            help="one placement setting after --rare, e.g. riders=4 (repeatable): "
                                 + ", ".join(PLACEMENT_NAMES))
        parser.add_argument("--instant-sweep", action="store_true",
                            help="cast the whole sweep from the pose at its stamp (default: a rolling "
                                 "sweep, each column from the pose at its own firing time, with a per-point "
                                 "time field)")
        if name == "preview":
            parser.add_argument("--frame", type=int, default=0, help="frame index")
            parser.add_argument("--out", type=Path, required=True, help="PNG file")
        else:
            if name == "stats":  # a look at the shares needs no decision on the set's size
                parser.add_argument("--frames", type=int, default=STATS_FRAMES, help="number of frames")
            else:
                parser.add_argument("--frames", type=int, required=True, help="number of frames")
            parser.add_argument("--start", type=int, default=0, help="index of the first frame")
            if name != "stats":
                parser.add_argument("--out", type=Path, required=True,
                                    help="dataset folder" if name == "dataset" else "bag folder (must not exist)")
            parser.add_argument("--no-progress", action="store_true", help="no progress bar")
            if name != "stats":
                parser.add_argument("--workers", type=int, default=1,
                                    help="simulating processes (output is the same for any number)")
        if name == "dataset":
            parser.add_argument("--sequence", default="00", help="sequence folder name (default 00)")
        if name == "bag":
            add_drive_arguments(parser)
        parser.set_defaults(run=run)


def add_drive_arguments(parser: argparse.ArgumentParser) -> None:
    """`epmf sim bag`'s own options: the storage and how the ego drives and its cameras expose."""
    parser.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3", help="bag storage")
    parser.add_argument("--speed", type=float, default=8.0, help="ego speed along the lane, m/s (default 8)")
    parser.add_argument("--yaw-rate", type=float, default=0.0, metavar="DEG_PER_S",
                        help="turn at this rate (degrees/s, left positive) on an arc whose chord is "
                             "the lane (default 0: straight)")
    parser.add_argument("--camera-delay-ms", type=float, default=0.0,
                        help="cameras expose this long after the sweep's stamp (its start), from the moved "
                             "ego; the bag carries ego poses on /ego_pose with a delay or a rolling sweep "
                             "(default 0)")


def beam_defaults(field: str) -> str:
    """A beam-model field's default per --lidar model, for the help: `2048 for hdl64e, 1084 for hdl32e`, or
    one value when the models agree."""
    from epmf_ros.sim.lidar import BEAM_MODELS

    values = {name: f"{getattr(model, field):g}" for name, model in BEAM_MODELS.items()}
    if len(set(values.values())) == 1:  # the same for every model: say it once
        return next(iter(values.values()))
    return ", ".join(f"{value} for {name}" for name, value in values.items())


PLACEMENT_NAMES = ("riders", "motor_share", "kerb_motor_share", "two_wheelers", "pedestrians", "group_chance",
                   "group_size_max", "signs", "poles", "fences")


def placement_from_args(rare: float, place: list[str]):
    """The scene generator's rare-class settings from --rare and --place NAME=VALUE."""
    import dataclasses

    from epmf_ros.base.assignments import field_types, parse_assignments
    from epmf_ros.sim.scene import Placement

    values = parse_assignments(place, "--place", field_types(Placement))
    try:
        return dataclasses.replace(Placement.rare(rare), **values)
    except ValueError as error:
        raise InputError(f"--rare / --place: {error}") from None


def make_simulator(args: argparse.Namespace):
    from epmf_ros.core.rig import load_rig
    from epmf_ros.sim.lidar import beam_model
    from epmf_ros.sim.simulate import Simulator

    rig_path = args.rig or default_rig()
    rig = load_rig(rig_path)
    model = beam_model(args.lidar, args.azimuth_steps, args.max_range, args.range_noise, args.dropout)
    if args.frames_per_scene < 1:
        raise InputError(f"--frames-per-scene must be at least 1, got {args.frames_per_scene}")
    speed, delay_ms = getattr(args, "speed", 8.0), getattr(args, "camera_delay_ms", 0.0)
    if speed < 0 or not 0 <= delay_ms < 100:
        raise InputError(f"--speed must be >= 0 and --camera-delay-ms in [0, 100), got {speed} and {delay_ms}")
    yaw_rate = getattr(args, "yaw_rate", 0.0)
    if not abs(yaw_rate) <= 90:
        raise InputError(f"--yaw-rate must be within [-90, 90] degrees/s, got {yaw_rate}")
    placement = placement_from_args(args.rare, args.place)
    sim = Simulator(rig, seed=args.seed, lidar=model, frames_per_scene=args.frames_per_scene, speed=speed,
                    camera_delay_ns=round(delay_ms * 1e6), placement=placement,
                    yaw_rate=math.radians(yaw_rate), instant_sweep=args.instant_sweep)
    return sim, rig_path


def check_output(args: argparse.Namespace) -> None:
    """Where the result goes is checked before anything is simulated."""
    from epmf_ros.base.outputs import output_file, output_folder

    if args.sim_command == "preview":
        if args.out.suffix.lower() != ".png":
            raise InputError(f"--out {args.out}: expected a .png file")
        output_file(args.out, "--out")
    elif args.sim_command in ("dataset", "bag"):
        output_folder(args.out, "--out", new=args.sim_command == "bag")


def run(args: argparse.Namespace) -> int:
    if args.sim_command != "preview":
        if args.frames < 1:
            raise InputError(f"--frames must be at least 1, got {args.frames}")
        if args.start < 0:
            raise InputError(f"--start must be >= 0, got {args.start}")
        if getattr(args, "workers", 1) < 1:
            raise InputError(f"--workers must be at least 1, got {args.workers}")
    check_output(args)
    sim, rig_path = make_simulator(args)
    began = time.perf_counter()
    if args.sim_command == "preview":
        from epmf_ros.base.image_files import write_image
        from epmf_ros.sim.preview import preview_image

        args.out.parent.mkdir(parents=True, exist_ok=True)
        frame = sim.frame(args.frame)
        write_image(args.out, preview_image(frame, sim.rig))
        print(f"wrote {args.out} ({frame.lighting}, {len(frame.scan.points)} returns, "
              f"{sim.frame_seconds[-1]:.3f} s to simulate)")
        return 0
    frames = range(args.start, args.start + args.frames)
    if args.sim_command == "stats":
        from epmf_ros.sim.stats import format_statistics, set_statistics

        print(format_statistics(set_statistics(sim, frames, progress=not args.no_progress)))
        return 0
    from epmf_ros.ros.interrupt import StopRequest  # Ctrl-C as a flag, asked between frames

    written: list[int] = []  # one entry per frame written
    with StopRequest() as stop:
        kwargs = dict(progress=not args.no_progress, workers=args.workers, stop=lambda: stop.requested,
                      on_written=written.append)
        if args.sim_command == "dataset":
            from epmf_ros.sim.dataset import write_dataset

            where = write_dataset(args.out, sim, frames, rig_path, args.sequence, **kwargs)
        else:
            from epmf_ros.ros.sim_bag import write_sim_bag

            where = write_sim_bag(args.out, sim, frames, args.storage, **kwargs)
    if stop.requested and len(written) < args.frames:  # a Ctrl-C after the last frame changed nothing
        print(f"epmf sim {args.sim_command}: " + interrupted_line(args.sim_command, where, len(written), args.frames),
              file=sys.stderr)
        return 130
    print(f"wrote {where}: {args.frames} frames in {time.perf_counter() - began:.1f} s; {sim.timing_line()}")
    return 0


def interrupted_line(command: str, where: Path, kept: int, asked: int) -> str:
    """What a Ctrl-C left: whole frames only, and how to go on."""
    if command == "bag":
        return (f"interrupted: {where} holds the first {kept} of {asked} frames, a whole bag with metadata.yaml "
                f"(delete it to simulate all {asked} again)")
    return (f"interrupted: kept {kept} of {asked} frames in {where}, a whole sequence (times.txt, poses.txt and "
            f"sim.json cover them; simulate into a new --out for all {asked})")
