"""`epmf rig from-bag BAG --out RIG.yaml`: the rig YAML of the vehicle that recorded a bag.

    epmf rig from-bag drive/ --out config/mycar.yaml [--lidar-topic /points]
        [--camera front=/front/image_raw --camera left=/left/image_raw] [--feature-frame camera]
        [--max-clouds 200] [--no-progress]

From the bag alone: the LiDAR topic and frame (the clouds' header.frame_id), every camera's image topic and
CameraInfo (intrinsics K, P, R, distortion model and coefficients, size; rectified unless the image topic is
raw and the CameraInfo has lens distortion), each camera's extrinsic T_cam_lidar from the TF tree the bag
recorded on /tf_static (and /tf), composed through whatever frames lie between (lidar -> base_link ->
camera_mount -> camera_optical), the ego poses (nav_msgs/Odometry) with the LiDAR's mounting on the vehicle
frame where TF has it, and lidar.normalization measured from the bag's clouds: the mean and standard deviation
of (range, x, y, z, intensity) of the returns inside the cameras' images. The YAML is what `epmf overlay`,
`epmf eval`, `epmf segment` and the node read, commented with where each value came from.

What it could not find (a camera without CameraInfo, two frames TF does not connect) it says in one line each,
and leaves that camera out; with no usable camera it stops (exit 2).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from epmf_ros.base.errors import InputError
from epmf_ros.base.outputs import output_file

DEFAULT_MIN_DEPTH = 0.1


def register(subparsers: argparse._SubParsersAction) -> None:
    """The `epmf rig` command and its `from-bag` subcommand."""
    rig = subparsers.add_parser("rig", help="rig YAML files: write one from a recorded bag",
                                description="Rig YAML files (see README, 'Rig files').")
    commands = rig.add_subparsers(dest="rig_command", metavar="COMMAND", required=True)
    parser = commands.add_parser("from-bag", help="a rig YAML from a bag's topics, CameraInfo and TF tree",
                                 description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bag", metavar="BAG", help="rosbag2 folder (sqlite3 or mcap)")
    parser.add_argument("--out", required=True, metavar="RIG.yaml", help="the rig file to write")
    parser.add_argument("--lidar-topic", metavar="TOPIC",
                        help="the LiDAR's PointCloud2 topic, when the bag has several")
    parser.add_argument("--camera", action="append", default=[], metavar="NAME=TOPIC",
                        help="a camera and its image topic, repeatable, in the rig's order (default: every "
                             "image topic, named after its CameraInfo's frame)")
    parser.add_argument("--feature-frame", choices=("lidar", "camera"),
                        help="frame of the x, y, z features and their statistics (default: camera "
                             "with several cameras, as the nuScenes rig, else lidar)")
    parser.add_argument("--max-clouds", type=int, metavar="N",
                        help="measure the statistics on the first N clouds")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)


def parse_cameras(items: list[str]) -> dict[str, str] | None:
    """--camera NAME=TOPIC items as {name: topic}, in order; None when none is given."""
    cameras: dict[str, str] = {}
    for item in items:
        name, sep, topic = item.partition("=")
        if not sep or not name or not topic.startswith("/"):
            raise InputError(f"--camera {item!r}: expected NAME=/image/topic")
        if name in cameras:
            raise InputError(f"--camera {name}: given twice")
        cameras[name] = topic
    return cameras or None


def usable_cameras(found: Any, say: Any) -> list[tuple[Any, np.ndarray]]:
    """(camera survey, T_cam_lidar) of every camera with CameraInfo and a TF path to the LiDAR; the others are
    said in one line each."""
    from epmf_ros.core.tf_tree import TransformMissing

    usable = []
    for camera in found.cameras:
        if camera.intrinsics is None:
            say(f"camera {camera.name}: no CameraInfo on {camera.info_topic} (left out)")
            continue
        if camera.frame is None:
            say(f"camera {camera.name}: its CameraInfo names no frame (header.frame_id), so TF cannot "
                "place it (left out)")
            continue
        try:
            T = found.tree.lookup(camera.frame, found.lidar_frame, found.first_cloud_ns)
        except TransformMissing as missing:
            say(f"camera {camera.name}: no transform between frames {camera.frame!r} and "
                f"{found.lidar_frame!r} in TF ({missing.reason}) (left out)")
            continue
        usable.append((camera, T))
    return usable


def rectified(camera: Any) -> bool:
    """A rectified image is projected with P . R; a raw one with lens distortion through K and D. A topic
    named image_rect* is rectified; so is one whose CameraInfo has no distortion (P and R are then its
    geometry, as in KITTI's image_raw topics of rectified images)."""
    return "image_rect" in camera.image_topic or not np.any(camera.intrinsics.D)


def flat(matrix: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(matrix).reshape(-1)]


def camera_entry(camera: Any, T: np.ndarray) -> dict[str, Any]:
    i = camera.intrinsics
    intrinsics = {"width": i.width, "height": i.height, "K": flat(i.K), "D": flat(i.D),
                  "distortion_model": i.distortion_model, "R": flat(i.R), "P": flat(i.P)}
    if not len(i.D):
        del intrinsics["D"]  # rcl cannot type an empty list; left out, it reads back as no coefficients
    return {"image_topic": camera.image_topic, "info_topic": camera.info_topic,
            "compressed": camera.compressed, "rectified": rectified(camera), "T_cam_lidar": flat(T),
            "intrinsics": intrinsics}


def measure(found: Any, cameras: list[tuple[Any, np.ndarray]], camera_frame: bool, args: argparse.Namespace,
            say: Any) -> tuple[np.ndarray, np.ndarray, int] | None:
    """lidar.normalization from the bag's clouds, with a progress bar; None when no return is in view."""
    from tqdm import tqdm

    from epmf_ros.ros.bag_survey import lidar_moments

    views = [(T, camera.intrinsics, rectified(camera)) for camera, T in cameras]
    total = found.clouds if args.max_clouds is None else min(found.clouds, args.max_clouds)
    with tqdm(total=total, desc="rig from-bag", unit="cloud", disable=args.no_progress,
              file=sys.stderr) as bar:
        moments = lidar_moments(found.path, found.lidar_topic, views, camera_frame, DEFAULT_MIN_DEPTH,
                                args.max_clouds, lambda: bar.update(1))
    if moments.count == 0:
        say("lidar.normalization: no LiDAR return inside any camera's image (the defaults stand)")
        return None
    mean, std = moments.mean_std()
    return mean, std, moments.count


def ego_params(found: Any, say: Any) -> dict[str, Any] | None:
    """ego_motion.topic and T_ego_lidar where the bag has Odometry and TF places the LiDAR on its frame."""
    if not found.ego_topic:
        return None
    T = found.tree.find(found.ego_frame, found.lidar_frame, found.first_cloud_ns)
    if T is None:
        say(f"ego_motion: no transform between the odometry's frame {found.ego_frame!r} and "
            f"{found.lidar_frame!r} in TF (ego motion left off)")
        return None
    return {"topic": found.ego_topic, "T_ego_lidar": flat(T)}


def rig_params(found: Any, cameras: list[tuple[Any, np.ndarray]], feature_frame: str,
               normalization: tuple | None, ego: dict | None) -> dict[str, Any]:
    lidar: dict[str, Any] = {"topic": found.lidar_topic, "frame_id": found.lidar_frame,
                             "feature_frame": feature_frame}
    if normalization is not None:
        lidar["normalization"] = {"mean": flat(np.round(normalization[0], 4)),
                                  "std": flat(np.round(normalization[1], 4))}
    params: dict[str, Any] = {"lidar": lidar, "cameras": [c.name for c, _ in cameras],
                              "camera": {c.name: camera_entry(c, T) for c, T in cameras}}
    if ego is not None:
        params["ego_motion"] = ego
    return params


def document(found: Any, params: dict[str, Any], cameras: list, normalization: tuple | None) -> str:
    """The params-file YAML with a comment saying where each part came from."""
    from epmf_ros.core.rig import NODE_NAME

    head = [f"Rig of the vehicle that recorded {Path(found.path).resolve()}, written by `epmf rig from-bag`.",
            f"LiDAR: {found.lidar_topic}, frame {found.lidar_frame} (the clouds' header.frame_id).",
            "Each camera: its CameraInfo as recorded (K, D, R, P, size, distortion model) and T_cam_lidar,",
            "which takes LiDAR points into the camera frame, composed from the bag's TF tree (/tf_static,",
            "/tf):"]
    for camera, _ in cameras:
        chain = " <- ".join(_chain(found.tree, camera.frame, found.lidar_frame))
        head.append(f"  {camera.name}: {camera.image_topic}, {camera.info_topic}; TF {chain}")
    if normalization is not None:
        head.append(f"lidar.normalization: (range, x, y, z, intensity) of {normalization[2]} returns inside "
                    f"the cameras' images, {params['lidar']['feature_frame']} frame x, y, z.")
    head.append("Add model.path (and a model trained for this LiDAR) before running the node.")
    text = yaml.safe_dump({NODE_NAME: {"ros__parameters": params}}, sort_keys=False, width=200,
                          default_flow_style=None)
    return "".join(f"# {line}\n" for line in head) + text


def _chain(tree: Any, target: str, source: str) -> list[str]:
    """The frames between camera and LiDAR, for the comment: camera, ..., common ancestor, ..., LiDAR."""
    up_target, up_source = tree.chain(target), tree.chain(source)
    common = next(f for f in up_target if f in up_source)
    return up_target[:up_target.index(common) + 1] + list(reversed(up_source[:up_source.index(common)]))


def run(args: argparse.Namespace) -> int:
    """Survey the bag, say what is missing, write the rig; 2 (InputError) when no camera is usable."""
    from epmf_ros.core.rig import load_rig
    from epmf_ros.ros.bag_survey import survey

    out = output_file(args.out, "--out")
    if args.max_clouds is not None and args.max_clouds < 1:
        raise InputError(f"--max-clouds must be at least 1, got {args.max_clouds}")
    found = survey(Path(args.bag), args.lidar_topic, parse_cameras(args.camera))
    if not found.lidar_frame:
        raise InputError(f"{args.bag}: no message on {found.lidar_topic}")

    def say(line: str) -> None:
        print(f"epmf rig from-bag: {line}", file=sys.stderr)

    cameras = usable_cameras(found, say)
    if not cameras:
        raise InputError(f"{args.bag}: no usable camera (each needs CameraInfo and a TF path to "
                         f"{found.lidar_frame!r})")
    feature_frame = args.feature_frame or ("camera" if len(cameras) > 1 else "lidar")
    normalization = measure(found, cameras, feature_frame == "camera", args, say)
    params = rig_params(found, cameras, feature_frame, normalization, ego_params(found, say))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(document(found, params, cameras, normalization))
    load_rig(out)  # what it wrote reads back as a rig, or this is a bug to see here, not in the node
    print(f"{len(cameras)} camera(s), LiDAR {found.lidar_topic}: {out}")
    return 0
